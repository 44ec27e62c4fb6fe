"""Rejection sampling of one agent's start and goal against the points placed before it.

Candidates come in rounds: 16, then twice as many each round up to ``max_batch``, until
``max_attempts`` have been drawn; the first candidate (in drawing order) whose start and goal
keep their clearance from the placed points, and from the static obstacles, is taken, and the
rest of its round is drawn and dropped. A point is too close to a placed point of an agent of
radius r when dx * dx + dy * dy < (radius + r + discomfort_dist) ** 2 (``radius``: the agent
placed), evaluated in that order of operations both in Python (:func:`first_clear`) and on
arrays (:func:`too_close`), so the two agree bit for bit and either may check any candidate.

Where the rounds come from is the caller's: drawn from the Generator one at a time
(:func:`rng_rounds`, for any draw function) or cut from blocks of candidates made ahead from a
:class:`~crowdnav_env.uniform_stream.UniformStream` (:class:`StreamRounds`, for draws made of
``rng.random`` rows); both give the same candidates and leave the Generator in the same state.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .obstacle_geometry import points_clearance
from .uniform_stream import UniformStream

__all__ = ["FIRST_BATCH", "PlacedPoints", "RoundsFn", "StreamRounds", "first_clear", "first_fit", "rng_rounds",
           "too_close"]

FIRST_BATCH = 16  # candidates drawn in an agent's first rejection-sampling round
MAX_BATCH = 4096  # each failed round doubles the batch, up to this
#: at the head of an agent's first round, at most this many (candidate x placed point) tests are
#: made one candidate at a time in Python (a sparse crowd takes its first candidate: no array
#: work); the rest of the rounds are checked as arrays, whose cost per call is about this many
#: Python tests
SCALAR_TESTS = 160
ARRAY_CHUNK = 128  # candidates checked as arrays at a time
MAX_AHEAD = 1 << 16  # candidates made at most in one block of StreamRounds

#: rounds(v_pref, n) -> the next round's n candidate (start, goal) pairs for one agent, each (n, 2) in m
RoundsFn = Callable[[float, int], tuple[np.ndarray, np.ndarray]]
Refs = list[tuple[float, float, float]]  # (x, y, squared clearance) of each placed point
RefArrays = tuple[np.ndarray, np.ndarray, np.ndarray]  # x, y, squared clearance, each (1, M)


def rng_rounds(config, rng: np.random.Generator, draw) -> RoundsFn:
    """Rounds drawn from ``rng`` by ``draw(config, rng, v_pref, n)`` one at a time, when asked."""
    return lambda v_pref, n: draw(config, rng, v_pref, n)


class StreamRounds:
    """Rounds cut from candidates that a row-wise draw makes in blocks from a :class:`UniformStream`.

    ``draw`` has ``width`` and ``from_uniforms(config, u, v_pref)``, and ``draw(config, rng,
    v_pref, n)`` is ``from_uniforms(config, rng.random((n, width)), v_pref)``, row by row (see
    :class:`crowdnav_env.scenarios.UniformCandidates`); then each round's candidates, and the
    doubles it takes, are those that ``draw`` would give and draw at that point. A block holds the
    candidates of every double drawn ahead: the first ``expected`` of them (16 per agent to
    place: what a sparse crowd takes), and a block that runs out is followed by one of at least
    half the candidates drawn so far (a crowd that rejects many candidates draws few blocks). A
    new v_pref (robots, then humans) makes a new block from the next double on.
    """

    def __init__(self, config, draw, stream: UniformStream, expected: int) -> None:
        self._config, self._draw, self._stream, self._width = config, draw, stream, draw.width
        self._ahead = min(max(expected, FIRST_BATCH), MAX_AHEAD)  # candidates of the next block
        self._start = self._goal = np.zeros((0, 2))  # the block's candidates, (B, 2) each
        self._next = 0  # the block's row of the next candidate
        self._v_pref: float | None = None

    def __call__(self, v_pref: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``n`` candidates (start, goal), (n, 2) views each; their doubles are taken."""
        i = self._next
        if i + n > self._start.shape[0] or v_pref != self._v_pref:
            self._new_block(v_pref, n)
            i = 0
        self._next = i + n
        self._stream.take(n * self._width)
        return self._start[i:i + n], self._goal[i:i + n]

    def _new_block(self, v_pref: float, n: int) -> None:
        """A block from the next candidate on, of at least ``n`` rows: the rows made for this v_pref
        stay, the doubles after them become new rows."""
        i, width = self._next, self._width
        kept = self._start.shape[0] - i if v_pref == self._v_pref else 0
        u = self._stream.window(n * width, self._ahead * width)
        u = u[kept * width:u.shape[0] - u.shape[0] % width].reshape(-1, width)
        start, goal = self._draw.from_uniforms(self._config, u, v_pref)
        if kept:
            start, goal = np.concatenate([self._start[i:], start]), np.concatenate([self._goal[i:], goal])
        self._start, self._goal, self._v_pref, self._next = start, goal, v_pref, 0
        self._ahead = min(max(self._ahead, self._stream.drawn // (2 * width)), MAX_AHEAD)


class _RefSet:
    """Placed points (x, y, radius of their agent), with their squared clearances to an agent of a
    given radius as a Python list and as arrays, both extended as points are added."""

    def __init__(self, separation: float) -> None:
        self._sep = separation
        self.points: list[tuple[float, float, float]] = []
        self._tables: dict[float, tuple[Refs, list]] = {}  # radius -> (refs, [(3, capacity) array, rows filled])

    def __len__(self) -> int:
        return len(self.points)

    def add(self, x: float, y: float, r: float) -> None:
        self.points.append((x, y, r))

    def refs(self, radius: float) -> Refs:
        """(x, y, (radius + r + separation) ** 2) of every point (in this order of operations)."""
        table = self._tables.get(radius)
        if table is None:
            table = self._tables[radius] = ([], [np.empty((3, 0)), 0])
        refs, sep = table[0], self._sep
        for x, y, r in self.points[len(refs):]:
            c = radius + r + sep
            refs.append((x, y, c * c))
        return refs

    def arrays(self, radius: float) -> RefArrays | None:
        """:meth:`refs` as (1, M) arrays of x, y and squared clearance (None: no points)."""
        refs = self.refs(radius)
        m = len(refs)
        if not m:
            return None
        cache = self._tables[radius][1]
        columns, filled = cache
        if filled < m:  # copy the new refs in (the same floats), growing the array as needed
            if m > columns.shape[1]:
                grown = np.empty((3, max(2 * columns.shape[1], m, 16)))
                grown[:, :filled] = columns[:, :filled]
                cache[0] = columns = grown
            columns[:, filled:m] = np.array(refs[filled:m], dtype=np.float64).T
            cache[1] = m
        return columns[0:1, :m], columns[1:2, :m], columns[2:3, :m]


class PlacedPoints:
    """The starts and goals placed so far, as the points that a candidate's start and its goal keep
    clearance from: pairwise_all, both from every start and goal (mirrored: the starts only, the
    set being symmetric about the origin, see :class:`~crowdnav_env.scenarios.SpawnRules`); else
    starts from starts and goals from goals."""

    def __init__(self, pairwise_all: bool, mirrored: bool, separation: float) -> None:
        self.separation = separation
        self.pairwise_all = pairwise_all
        self.start_refs = _RefSet(separation)
        if pairwise_all:
            self.goal_refs = None if mirrored else self.start_refs
        else:
            self.goal_refs = _RefSet(separation)
        self.agents = 0
        #: an agent placed so far found no fit among the candidates checked in Python (a crowd only
        #: gets denser as agents are added: the next agents go straight to the array checks)
        self.crowded = False

    def add(self, start: tuple[float, float], goal: tuple[float, float], radius: float) -> None:
        """Add an agent of ``radius`` m with this start and goal (m)."""
        self.start_refs.add(start[0], start[1], radius)
        (self.start_refs if self.pairwise_all else self.goal_refs).add(goal[0], goal[1], radius)
        self.agents += 1

    def tests(self) -> int:
        """Point tests that checking one candidate takes."""
        return len(self.start_refs) + (0 if self.goal_refs is None else len(self.goal_refs))


def first_clear(starts: list, goals: list, start_refs: Refs, goal_refs: Refs, blocked: list | None) -> int:
    """Index of the first candidate whose start keeps its clearance from every start ref and whose
    goal from every goal ref (``blocked``: candidates already rejected), or -1. A point is too
    close to a ref when dx * dx + dy * dy < clearance * clearance (in this order of operations,
    as :func:`too_close` does it on arrays)."""
    for m, ((sx, sy), (gx, gy)) in enumerate(zip(starts, goals)):
        if blocked is not None and blocked[m]:
            continue
        for rx, ry, c2 in start_refs:
            dx, dy = sx - rx, sy - ry
            if dx * dx + dy * dy < c2:
                break
        else:
            for rx, ry, c2 in goal_refs:
                dx, dy = gx - rx, gy - ry
                if dx * dx + dy * dy < c2:
                    break
            else:
                return m
    return -1


def too_close(points: np.ndarray, refs: RefArrays | None) -> np.ndarray:
    """(B,) True where a candidate point (B, 2) is too close to any ref; refs as (1, M) arrays of x,
    y and squared clearance (None: no refs)."""
    if refs is None:
        return np.zeros(points.shape[0], dtype=bool)
    rx, ry, c2 = refs
    dx = points[:, 0:1] - rx
    dx *= dx
    dy = points[:, 1:2] - ry
    dy *= dy
    dx += dy
    return (dx < c2).any(axis=1)


def first_fit(
    rounds: RoundsFn, radius: float, v_pref: float, placed: PlacedPoints, max_attempts: int,
    edges: np.ndarray, polygons: tuple[np.ndarray, ...] = (),
) -> tuple[list[float], list[float]] | None:
    """The start and goal ([x, y] each, m) of the first candidate from ``rounds`` that keeps clearance
    from ``placed`` and is ``radius + separation`` m clear of the obstacle ``edges`` (M, 4) and
    ``polygons``; None when none of ``max_attempts`` candidates does (all of them drawn)."""
    # keep each round's (candidates x placed agents) distance matrix to about 1e6 entries
    max_batch = max(FIRST_BATCH, min(MAX_BATCH, 1_000_000 // max(1, 2 * placed.agents)))
    head = 0 if placed.crowded else SCALAR_TESTS // max(placed.tests(), 1)  # checked in Python, ahead of round 1
    ref_arrays = None  # made on the first round checked as arrays
    obstacle_clear = radius + placed.separation
    tried, batch = 0, FIRST_BATCH
    while tried < max_attempts:
        n = min(batch, max_attempts - tried)
        tried += n
        batch = min(2 * batch, max_batch)
        start, goal = rounds(v_pref, n)
        blocked = None
        if edges.shape[0]:
            blocked = points_clearance(start, edges, list(polygons)) < obstacle_clear
            blocked |= points_clearance(goal, edges, list(polygons)) < obstacle_clear
        checked = 0
        if head:
            checked, head = min(head, n), 0
            rejected = None if blocked is None else blocked[:checked].tolist()
            head_start, head_goal = start[:checked].tolist(), goal[:checked].tolist()
            goal_refs = [] if placed.goal_refs is None else placed.goal_refs.refs(radius)
            m = first_clear(head_start, head_goal, placed.start_refs.refs(radius), goal_refs, rejected)
            if m >= 0:
                return head_start[m], head_goal[m]
            placed.crowded = True
        if checked < n:
            if ref_arrays is None:
                ref_arrays = placed.start_refs.arrays(radius), (
                    None if placed.goal_refs is None else placed.goal_refs.arrays(radius))
            # in chunks, stopping at the first fit: a dense crowd takes one of the first few
            # candidates of its last (largest) round, whose other candidates need no test
            for lo in range(checked, n, ARRAY_CHUNK):
                hi = min(lo + ARRAY_CHUNK, n)
                part_start, part_goal = start[lo:hi], goal[lo:hi]
                bad = too_close(part_start, ref_arrays[0])
                if ref_arrays[1] is not None:
                    bad |= too_close(part_goal, ref_arrays[1])
                if blocked is not None:
                    bad |= blocked[lo:hi]
                m = int(bad.argmin())  # the first False, if any
                if not bad[m]:
                    return part_start[m].tolist(), part_goal[m].tolist()
    return None
