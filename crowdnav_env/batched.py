"""The batched vector env: B crowds of the Gymnasium env stepped together in one call.

:class:`BatchedCrowdEnv` is a ``gymnasium.vector.VectorEnv`` whose sub-env ``i`` is, bit for bit,
``gym.make(env_id, **kwargs)``: the same observations, rewards, terminations, truncations and
``info`` over whole episodes, autoresets included. What is batched is the Python work around the
humans' ORCA: one NumPy expression over the (B, ...) state arrays for the robot's kinematics,
closest-approach collisions, the goal test, the reward and the observation, where B single envs
would each pay NumPy's and Python's cost per call.

ORCA stays one RVO2 simulation per crowd (the simulation the crowd's own :class:`CrowdSim` builds
on reset): RVO2 stores positions in single precision, so one shared simulation with the crowds
offset apart would round every position differently from the single env (float32 keeps about 7
digits, and an offset large enough to keep crowds out of each other's 10 m neighbourhoods moves the
rounding point), and the trajectories would diverge. Per step each crowd's simulation gets its
humans' positions and preferred velocities (and a velocity only where the simulation does not hold
it already: see :func:`~crowdnav_env.humans.orca_step_crowds`).

Resets run the crowd's own :meth:`CrowdSim.reset <crowdnav_env.sim.CrowdSim.reset>` with the
crowd's own generator (``gymnasium.utils.seeding.np_random`` of its seed), so sub-env ``i`` of
``reset(seed=s)`` is the single env's ``reset(seed=s + i)``, and its later autoresets draw what the
single env's consecutive ``reset()`` calls would.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .actions import validate_actions
from .config import CrowdNavConfig
from .geometry import min_boundary_distance
from .gym_env import make_action_space, reset_options
from .humans import CentralizedORCA, cap_speed, orca_step_crowds, preferred_velocity
from .kinematics import action_table, action_to_velocity
from .observation import observation_dtype, observation_slots, observation_space
from .reward import EVENT_COLLISION, EVENT_NONE, EVENT_SUCCESS, EVENT_TIMEOUT, RewardFunction
from .scenarios import respawn_human
from .sim import CrowdSim
from .state import HUMAN_STATE_DIM, ROBOT_STATE_DIM, AgentArrays

__all__ = ["BatchedCrowdEnv"]

#: event codes of the step arrays, indices into this tuple
_EVENTS = np.array([EVENT_NONE, EVENT_SUCCESS, EVENT_COLLISION, EVENT_TIMEOUT], dtype=object)
_NONE, _SUCCESS, _COLLISION, _TIMEOUT = range(4)
_TERM_NAMES = ("success", "collision", "discomfort")


class BatchedCrowdEnv(VectorEnv):
    """``num_envs`` crowds of the single-robot env stepped together (Gymnasium ``VectorEnv``).

    ``gym.make_vec("CrowdCircle-v0", num_envs=64, vectorization_mode="vector_entry_point", **kwargs)``
    builds one; ``kwargs`` are the single env's (every :class:`CrowdNavConfig` field but
    ``robot_num``) plus ``autoreset_mode`` (``AutoresetMode.NEXT_STEP``, Gymnasium's default, or
    ``SAME_STEP``; also as its string value).

    Spaces: ``single_observation_space`` and ``single_action_space`` are the single env's;
    ``observation_space`` and ``action_space`` their ``batch_space`` (Dict of (B, ...) boxes;
    ``MultiDiscrete([81] * B)`` or ``Box(-1, 1, (B, 2))``).

    Equivalence: sub-env ``i`` of ``reset(seed=s)`` is ``gym.make(...).reset(seed=s + i)`` (a list
    of B seeds or None seeds each sub-env on its own), later autoresets continue each sub-env's own
    generator, and every step is bit for bit the single env's (tests/crowdnav_env/test_batched_env.py
    compares whole episodes against ``SyncVectorEnv`` over single envs, ``info`` included).
    ``reset(options={"scenario": s})`` starts every sub-env from the scenario ``s``.

    Info layout (exactly ``SyncVectorEnv``'s over the single env): every key of the single env's
    ``info`` as a (B,) array with a boolean mask ``"_<key>"`` saying which sub-envs reported it:
    ``is_success`` (bool), ``event`` (object: "success", "collision", "timeout", "none"),
    ``reward_terms`` (a dict of (B,) float arrays ``success``, ``collision``, ``discomfort``, each with
    its mask, and ``"_reward_terms"``), ``min_dist`` (m), ``time`` (s), ``step`` (int).
    NEXT_STEP: a sub-env whose episode ended on the previous step is reset instead of stepped
    (its action is ignored; reward 0, not terminated or truncated) and reports only the reset's
    ``time`` = 0.0 and ``step`` = 0. SAME_STEP: a sub-env whose episode ends is reset in the same
    call; its returned observation is the new episode's, its step's observation is in
    ``info["final_obs"][i]`` (an object array of single observations, mask ``"_final_obs"``), its
    step's info in ``info["final_info"]`` (the layout above, mask ``"_final_info"``), and the main
    keys hold its reset's ``time`` and ``step``. Episode statistics (``info["episode"]``) come from
    ``gymnasium.wrappers.vector.RecordEpisodeStatistics``.

    Not batched: worlds with static obstacles (``CrowdCorridor-v0``, ``CrowdDoorway-v0``,
    ``CrowdObstacles-v0``) raise ValueError; rendering (``render_mode``) too.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self, num_envs: int, *, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None, **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if "robot_num" in kwargs:
            raise TypeError("robot_num is not a setting of the single-robot env; use crowdnav_env.parallel_env")
        if render_mode is not None:
            raise ValueError(
                f"BatchedCrowdEnv does not render (render_mode={render_mode!r}); use "
                "gym.make_vec(..., vectorization_mode='sync', render_mode=...) to render"
            )
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.config = cfg = CrowdNavConfig.from_kwargs(**kwargs)
        self.num_envs = b = int(num_envs)
        self.render_mode = None
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": round(1.0 / cfg.time_step)}
        self._crowds = [CrowdSim(cfg) for _ in range(b)]
        if self._crowds[0].obstacle_slots:
            raise ValueError(
                f"BatchedCrowdEnv does not batch worlds with static obstacles (scenario={cfg.scenario!r}); use "
                "gym.make_vec(..., vectorization_mode='sync') for them"
            )
        self._centralized = isinstance(self._crowds[0].human_policy, CentralizedORCA)
        self._policies = [crowd.human_policy for crowd in self._crowds]  # one object per crowd for good
        self.single_action_space = make_action_space(cfg)
        self._slots = observation_slots(cfg.human_num, 1)
        self._dtype = observation_dtype(cfg)
        self.single_observation_space = observation_space(cfg, self._slots)
        self.action_space = batch_space(self.single_action_space, b)
        self.observation_space = batch_space(self.single_observation_space, b)
        self._table = action_table(cfg.kinematics, cfg.robot_v_pref)
        self._ones = np.ones((b, self._slots), dtype=self._dtype)  # the observation's mask with humans
        self._terms_of = self._crowds[0].reward_fn.terms

        n = cfg.human_num
        #: robot states (B, 9): px, py, vx, vy, radius, gx, gy, v_pref, theta (the observation's order)
        self._robot = np.zeros((b, ROBOT_STATE_DIM))
        #: human states (B, N, 5): px, py, vx, vy, radius (the observation's order)
        self._human = np.zeros((b, n, HUMAN_STATE_DIM))
        self._human_goal = np.zeros((b, n, 2))
        self._human_v_pref = np.zeros((b, n))
        self._human_theta = np.zeros((b, n))
        self._step_count = np.zeros(b, dtype=np.int64)
        #: (B, N) the crowd's RVO2 simulation does not hold this human's velocity (written next step)
        self._stale = np.ones((b, n), dtype=bool)
        # per-crowd AgentArrays views of the state rows (what resets and re-spawns write through)
        r, h = self._robot, self._human
        self._robot_views = [AgentArrays(r[i:i + 1, 0:2], r[i:i + 1, 2:4], r[i:i + 1, 5:7], r[i:i + 1, 4],
                                         r[i:i + 1, 7], r[i:i + 1, 8]) for i in range(b)]
        self._human_views = [AgentArrays(h[i, :, 0:2], h[i, :, 2:4], self._human_goal[i], h[i, :, 4],
                                         self._human_v_pref[i], self._human_theta[i]) for i in range(b)]
        self._rngs: list[np.random.Generator | None] = [None] * b
        self._autoreset = np.zeros(b, dtype=bool)
        self._started = False

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env: ``seed`` an int s (sub-env i gets s + i), a list of B ints or Nones,
        or None. ``options``: the single env's (``{"scenario": Scenario}``, for every sub-env)."""
        b = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [None] * b if seed is None else [int(seed) + i for i in range(b)]
        elif isinstance(seed, (list, tuple)) and len(seed) == b:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of {b} ints or Nones, got {seed!r}")
        scenario = reset_options(options)  # this reset only: autoresets draw their episodes
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(s)[0]
            self._reset_crowd(i, scenario)
        self._autoreset[:] = False
        self._started = True
        return self._observation(), {"time": np.zeros(b), "_time": np.ones(b, dtype=bool),
                                     "step": np.zeros(b, dtype=np.int64), "_step": np.ones(b, dtype=bool)}

    def step(self, actions: Any):
        """Step every sub-env (NEXT_STEP: those whose episode ended last step are reset instead)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        cfg, b = self.config, self.num_envs
        physical = validate_actions(actions, self.single_action_space, self._table, cfg.kinematics,
                                    cfg.robot_v_pref, b)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and np.count_nonzero(self._autoreset):
            stepped = ~self._autoreset
            for i in np.flatnonzero(self._autoreset).tolist():
                self._reset_crowd(i, None)
        else:
            stepped = None  # every sub-env steps
        reward, event, terms, min_dist, terminated, truncated = self._advance(physical, stepped)
        done = terminated | truncated
        time, step = self._step_count * cfg.time_step, self._step_count.copy()
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            mask = np.ones(b, dtype=bool) if stepped is None else stepped
            info = self._step_info(mask, event, terms, min_dist, time, step)
            if stepped is not None:
                reward[~stepped] = 0.0
                terminated[~stepped] = truncated[~stepped] = False
                done = terminated | truncated
            self._autoreset = done
            return self._observation(), reward, terminated, truncated, info
        obs = self._observation()
        not_done = ~done
        info = self._step_info(not_done, event, terms, min_dist, time, step)
        if np.count_nonzero(done):
            ended = np.flatnonzero(done).tolist()
            final_obs = np.full(b, None, dtype=object)
            for i in ended:
                final_obs[i] = {key: value[i].copy() for key, value in obs.items()}
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"] = self._step_info(done, event, terms, min_dist, time, step, clock_mask=done)
            info["_final_info"] = done.copy()
            for i in ended:
                self._reset_crowd(i, None)
            obs = self._observation()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ internals
    def _reset_crowd(self, i: int, scenario) -> None:
        """A new episode of sub-env i: ``scenario`` (a Scenario) or one drawn from the sub-env's own
        generator (the crowd's CrowdSim draws and builds it)."""
        crowd = self._crowds[i]
        crowd.reset(self._rngs[i], scenario)
        self._robot[i] = crowd.robots.full_state()[0]
        humans, h = crowd.humans, self._human[i]
        h[:, 0:2], h[:, 2:4], h[:, 4] = humans.position, humans.velocity, humans.radius
        self._human_goal[i], self._human_v_pref[i], self._human_theta[i] = humans.goal, humans.v_pref, humans.theta
        self._step_count[i] = 0
        self._stale[i] = True

    def _advance(self, physical: np.ndarray, stepped: np.ndarray | None):
        """One step of docs/env.md ("One step") for every crowd (rows outside ``stepped`` are computed
        and then left as they were). Returns (reward, event codes, terms, min_dist, terminated, truncated)."""
        cfg, dt = self.config, self.config.time_step
        robot, human = self._robot, self._human
        index = np.arange(self.num_envs) if stepped is None else np.flatnonzero(stepped)
        rows = slice(None) if stepped is None else index  # a slice keeps the writes below views, not copies
        pos, vel, rad = human[:, :, 0:2], human[:, :, 2:4], human[:, :, 4]
        human_vel = self._human_velocities(index)  # 1.
        robot_vel, robot_theta = action_to_velocity(cfg.kinematics, physical, robot[:, 8], robot[:, 7])  # 2.
        # 3. closest approach over the step; the originals tested with the humans' previous velocities
        seen = vel if cfg.legacy.previous_velocity_collision else human_vel
        rpos = robot[:, 0:2]
        if cfg.human_num:
            gaps = min_boundary_distance(rpos[:, None, :], robot_vel[:, None, :], robot[:, None, 4], pos, seen, rad, dt)
            min_dist = gaps.min(axis=1)
        else:
            min_dist = np.full(self.num_envs, math.inf)
        end = rpos + robot_vel * dt  # 4.
        goal = robot[:, 5:7]
        reached = _within(end - goal, robot[:, 4])
        if stepped is None:  # 5.
            count = self._step_count + 1
        else:
            count = self._step_count.copy()
            count[rows] += 1
        truncated = count >= cfg.max_steps
        if cfg.legacy.early_time_limit:  # the originals checked their time limit before collision and success
            min_dist_reward = np.where(truncated, math.inf, min_dist)
            reached = reached & ~truncated
        else:
            min_dist_reward = min_dist
        terms = self._terms_of(min_dist_reward, reached)  # 6.
        reward = RewardFunction.total(terms)
        collided = min_dist_reward < 0.0
        event = np.where(collided, _COLLISION, np.where(reached, _SUCCESS, np.where(truncated, _TIMEOUT, _NONE)))
        terminated = collided | reached
        # 7. everyone moves (rows of crowds that were reset instead keep their new episode's state)
        robot[rows, 0:2], robot[rows, 2:4], robot[rows, 8] = end[rows], robot_vel[rows], robot_theta[rows]
        human[rows, :, 0:2] = pos[rows] + human_vel[rows] * dt
        human[rows, :, 2:4] = human_vel[rows]
        self._step_count[rows] = count[rows]
        if cfg.nonstop_human and cfg.human_num:
            self._respawn(index)
        return reward, event, terms, min_dist, terminated, truncated & ~terminated

    def _human_velocities(self, rows: np.ndarray) -> np.ndarray:
        """(B, N, 2) ORCA velocities in m/s of the crowds in ``rows`` (zeros elsewhere), capped as the single env's."""
        cfg, b, n = self.config, self.num_envs, self.config.human_num
        if n == 0 or rows.size == 0:
            return np.zeros((b, n, 2))
        human, crowds = self._human, self._crowds
        sel = rows.tolist()
        all_rows = rows.size == b
        if not self._centralized:
            out = np.zeros((b, n, 2))  # one RVO2 simulation per human: the crowd's own policy, crowd by crowd
            for i in sel:
                hv = self._human_views[i]
                v = crowds[i].human_policy.velocity_rows(
                    hv, self._robot_views[i], np.ones(1, dtype=bool), hv.position.tolist(), hv.velocity.tolist(),
                    hv.goal.tolist(), hv.v_pref.tolist(),
                )
                out[i] = v
            return out
        pos = human[:, :, 0:2] if all_rows else human[rows, :, 0:2]
        goal = self._human_goal if all_rows else self._human_goal[rows]
        v_pref = self._human_v_pref if all_rows else self._human_v_pref[rows]
        pref = preferred_velocity(pos.reshape(-1, 2), goal.reshape(-1, 2), v_pref.reshape(-1)).reshape(-1, n, 2)
        fixes: dict[int, list] = {}
        stale = self._stale if all_rows else self._stale[rows]
        if np.count_nonzero(stale):
            vel = human[:, :, 2:4] if all_rows else human[rows, :, 2:4]
            for c, j in zip(*np.nonzero(stale)):
                fixes.setdefault(int(c), []).append((int(j), tuple(vel[c, j].tolist())))
        robots = None
        if cfg.robot_visible:
            r = self._robot if all_rows else self._robot[rows]
            robots = list(zip(r[:, 0:2].tolist(), r[:, 2:4].tolist()))
        policies = self._policies if all_rows else [self._policies[i] for i in sel]
        v = orca_step_crowds(policies, pos, pref, fixes, robots)
        if not cfg.legacy.uncapped_human_speed:
            capped = cap_speed(v.reshape(-1, 2).copy(), v_pref.reshape(-1)).reshape(-1, n, 2)
            self._stale[rows] = np.logical_or.reduce(capped != v, axis=2)
            v = capped
        else:
            self._stale[rows] = False
        if all_rows:
            return v
        out = np.zeros((b, n, 2))
        out[rows] = v
        return out

    def _respawn(self, rows: np.ndarray) -> None:
        """Nonstop humans at their goal get a new start and goal from their crowd's generator."""
        h = self._human[rows]
        gap = h[:, :, 0:2] - self._human_goal[rows]
        at_goal = np.hypot(gap[:, :, 0], gap[:, :, 1]) < h[:, :, 4]
        for c, j in zip(*np.nonzero(at_goal)):
            i = int(rows[c])
            crowd = self._crowds[i]
            respawn_human(self.config, self._rngs[i], int(j), self._human_views[i], self._robot_views[i],
                          crowd.spawn_rules)
            self._stale[i, j] = True

    def _observation(self) -> dict[str, np.ndarray]:
        """The (B, ...) observation, new arrays: casts of the state rows."""
        dtype, b = self._dtype, self.num_envs
        if self.config.human_num:
            humans = self._human.astype(dtype)
            mask = self._ones.copy()
        else:
            humans = np.zeros((b, 1, HUMAN_STATE_DIM), dtype=dtype)
            mask = np.zeros((b, 1), dtype=dtype)
        return {"robot": self._robot.astype(dtype), "humans": humans, "mask": mask}

    def _step_info(self, mask: np.ndarray, event: np.ndarray, terms: dict, min_dist: np.ndarray,
                   time: np.ndarray, step: np.ndarray, clock_mask: np.ndarray | None = None) -> dict[str, Any]:
        """The step part of ``info`` as SyncVectorEnv lays it out, for the sub-envs in ``mask`` (entries
        elsewhere are 0 / None / False, as SyncVectorEnv leaves them). ``time`` and ``step`` are 0 outside
        ``mask``; their masks are ``clock_mask`` (default: every sub-env, whose reset reports them too)."""
        b = self.num_envs
        clock = np.ones(b, dtype=bool) if clock_mask is None else clock_mask
        count = int(np.count_nonzero(mask))
        info: dict[str, Any] = {}
        if count:
            # every sub-env stepped (the common case): the step's arrays are new, no masking needed
            kept = (lambda x: x) if count == b else (lambda x: np.where(mask, x, 0))
            events = _EVENTS[event]
            if count < b:
                events[~mask] = None
            terms_info: dict[str, Any] = {}
            for name in _TERM_NAMES:
                terms_info[name] = kept(terms[name])
                terms_info[f"_{name}"] = mask.copy()
            info.update({
                "is_success": mask & (event == _SUCCESS), "_is_success": mask.copy(),
                "event": events, "_event": mask.copy(),
                "reward_terms": terms_info, "_reward_terms": mask.copy(),
                "min_dist": kept(min_dist), "_min_dist": mask.copy(),
            })
        if count == b:
            info.update({"time": time, "_time": clock.copy(), "step": step, "_step": clock.copy()})
        else:
            info.update({"time": np.where(mask, time, 0.0), "_time": clock.copy(), "step": np.where(mask, step, 0),
                         "_step": clock.copy()})
        return info


def _within(offset: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(B,) bools: |offset| < radius for offsets (B, 2) and radii (B,) in m, decided by ``math.hypot`` as
    the single env's step decides its goal test. ``np.hypot`` may differ from it in the last bit, which
    can only matter within a few ulp of the radius, so ``math.hypot`` re-decides just those rows."""
    dist = np.hypot(offset[:, 0], offset[:, 1])
    inside = dist < radius
    close = np.abs(dist - radius) <= 1e-12 * radius
    if np.count_nonzero(close):
        for i in np.flatnonzero(close).tolist():
            inside[i] = math.hypot(offset[i, 0], offset[i, 1]) < radius[i]
    return inside


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    valid = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
    try:
        m = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        m = None
    if m not in valid:
        raise ValueError(f"autoreset_mode must be one of {[v.value for v in valid]}, got {mode!r}")
    return m
