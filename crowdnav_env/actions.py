"""The action check of the Gymnasium and PettingZoo envs, with a fast path for valid actions.

:class:`ActionCheck` turns one action of the env's action space into the physical action (a pair
of Python floats, see :mod:`crowdnav_env.kinematics`) that the simulator steps with. The two
common cases cost a few comparisons: a Python or NumPy integer inside ``Discrete(81)``, and a
float32 or float64 array of shape (2,) inside the continuous ``Box``. Everything else goes through
:func:`validate_action`, which either maps it the same way or raises the
ValueError that names the fault, so the fast path only decides sooner, never differently.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from .kinematics import UNICYCLE_MAX_TURN, normalized_to_action

__all__ = ["ActionCheck", "validate_action", "validate_actions"]

#: Slack of the continuous Box for float32 rounding (the same as validate_action's).
BOX_TOLERANCE = 1e-6


def validate_action(
    action: Any, action_space: spaces.Space, table: np.ndarray, kinematics: str, v_pref: float
) -> np.ndarray:
    """Turn one action of ``action_space`` into a physical (2,) float64 action, or raise.

    Discrete: an integer (Python or NumPy, shape () or (1,)) in [0, 81), looked up in ``table``.
    Continuous: a finite (2,) normalised command inside the Box (tolerance 1e-6 for float32
    rounding), mapped by :func:`~crowdnav_env.kinematics.normalized_to_action`.
    """
    if isinstance(action_space, spaces.Discrete):
        if type(action) is int and 0 <= action < action_space.n:  # the common case, fast
            return table[action]
        a = _as_array(action, None, f"an integer in [0, {action_space.n})")
        if a.shape not in ((), (1,)) or not (np.issubdtype(a.dtype, np.integer) or _is_integral_float(a)):
            raise ValueError(f"action must be an integer in [0, {action_space.n}), got {action!r}")
        index = int(a.reshape(()))
        if not 0 <= index < action_space.n:
            raise ValueError(f"action must be an integer in [0, {action_space.n}), got {index}")
        return table[index]
    a = _as_array(action, np.float64, f"a finite array of real numbers of shape {action_space.shape}")
    if a.shape != action_space.shape:
        raise ValueError(f"action must have shape {action_space.shape}, got shape {a.shape}: {action!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    low, high = action_space.low, action_space.high
    if np.any(a < low - BOX_TOLERANCE) or np.any(a > high + BOX_TOLERANCE):
        raise ValueError(f"action {a.tolist()} is outside the action space [{low.tolist()}, {high.tolist()}]")
    a = np.minimum(np.maximum(a, low), high)  # the 1e-6 tolerance must not exceed the speed limits
    return normalized_to_action(kinematics, a, v_pref)


def validate_actions(
    actions: Any, action_space: spaces.Space, table: np.ndarray, kinematics: str, v_pref: float, num_envs: int
) -> np.ndarray:
    """:func:`validate_action` of a batch: ``num_envs`` actions of the single ``action_space`` (an integer
    array of shape (num_envs,) for ``Discrete``, a real array of shape (num_envs, 2) for the Box) as
    (num_envs, 2) float64 physical actions, the same numbers row by row, or a ValueError naming the
    first bad sub-env and its action."""
    if isinstance(action_space, spaces.Discrete):
        n = int(action_space.n)
        a = actions
        if not (type(a) is np.ndarray and a.dtype.kind in "iu"):  # the common case skips the conversion
            a = _as_array(actions, None, f"an integer array of shape ({num_envs},) with values in [0, {n})")
        integral = a.dtype.kind in "iu" or (a.size and _is_integral_float(a))
        if a.shape != (num_envs,) or not integral:
            raise ValueError(
                f"actions must be an integer array of shape ({num_envs},) with values in [0, {n}), got shape "
                f"{a.shape} of {a.dtype}"
            )
        if np.minimum.reduce(a) < 0 or np.maximum.reduce(a) >= n:
            i = int(np.flatnonzero((a < 0) | (a >= n))[0])
            raise ValueError(f"action of sub-env {i} must be an integer in [0, {n}), got {a[i].item()!r}")
        return table[a.astype(np.intp)]
    shape = (num_envs, *action_space.shape)
    if type(actions) is np.ndarray and actions.dtype.char in "fd":  # the common case skips the conversion check
        a = actions.astype(np.float64)
    else:
        a = _as_array(actions, np.float64, f"a finite array of real numbers of shape {shape}")
    if a.shape != shape:
        raise ValueError(f"actions must have shape {shape}, got shape {a.shape}")
    low, high = action_space.low, action_space.high
    # one comparison per bound: NaN fails both, so the loop below runs only for bad input
    inside = (a >= low - BOX_TOLERANCE) & (a <= high + BOX_TOLERANCE)
    if np.count_nonzero(inside) != inside.size:
        for i, row in enumerate(a.tolist()):
            if not all(map(math.isfinite, row)):
                raise ValueError(f"action of sub-env {i} must be finite, got {row}")
            if not inside[i].all():
                raise ValueError(
                    f"action of sub-env {i} {row} is outside the action space [{low.tolist()}, {high.tolist()}]"
                )
    a = np.minimum(np.maximum(a, low), high)  # the 1e-6 tolerance must not exceed the speed limits
    return normalized_to_action(kinematics, a, v_pref)


def _as_array(action: Any, dtype: Any, expected: str) -> np.ndarray:
    """``np.asarray(action, dtype)``, with a ValueError naming the action for anything that is not
    real numbers (ragged lists, dicts, strings, complex numbers) instead of NumPy's TypeError."""
    try:
        a = np.asarray(action)
        if dtype is not None and a.dtype.kind in "cSUV":
            raise TypeError(f"{a.dtype} values")
        return a if dtype is None else np.asarray(a, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action must be {expected}, got {action!r} ({e})") from e


def _is_integral_float(a: np.ndarray) -> bool:
    return np.issubdtype(a.dtype, np.floating) and bool(np.all(np.isfinite(a))) and bool(np.all(a == np.round(a)))


class ActionCheck:
    """Validate one action of ``action_space`` and map it to the physical (a0, a1) pair.

    action_space: ``Discrete(n)`` or the normalised ``Box(-1, 1, (2,))``. table: (n, 2) physical
    actions of the discrete indices. kinematics: "holonomic" or "unicycle". v_pref: the robot's
    preferred speed in m/s. The bounds are read once, here: the space must not change afterwards.
    """

    def __init__(self, action_space: spaces.Space, table: np.ndarray, kinematics: str, v_pref: float) -> None:
        self.action_space, self.table, self.kinematics, self.v_pref = action_space, table, kinematics, v_pref
        self._discrete = isinstance(action_space, spaces.Discrete)
        self._rows = [tuple(row) for row in table.tolist()]
        if self._discrete:
            self._n = int(action_space.n)
            return
        if action_space.shape != (2,):
            raise ValueError(f"a continuous action space must have shape (2,), got {action_space.shape}")
        # evaluated as validate_action does (float32 bounds minus a Python float stay float32)
        self._low_tol = (action_space.low - BOX_TOLERANCE).tolist()
        self._high_tol = (action_space.high + BOX_TOLERANCE).tolist()
        self._low, self._high = action_space.low.tolist(), action_space.high.tolist()
        self._holonomic = kinematics == "holonomic"

    def __call__(self, action: Any) -> tuple[float, float]:
        """The physical action of ``action``; ValueError (naming the action) for anything outside the space."""
        if self._discrete:
            if (type(action) is int or isinstance(action, np.integer)) and 0 <= action < self._n:
                return self._rows[action]
        elif type(action) is np.ndarray and action.shape == (2,) and action.dtype.char in "fd":
            a0, a1 = action.tolist()
            (l0, l1), (h0, h1) = self._low_tol, self._high_tol
            if l0 <= a0 <= h0 and l1 <= a1 <= h1:  # False for NaN: the slow path names it
                (l0, l1), (h0, h1) = self._low, self._high
                # np.minimum(np.maximum(a, low), high): the tolerance must not exceed the speed limits
                a0 = a0 if a0 >= l0 else l0
                a0 = a0 if a0 <= h0 else h0
                a1 = a1 if a1 >= l1 else l1
                a1 = a1 if a1 <= h1 else h1
                v = self.v_pref
                if self._holonomic:
                    return (a0 * v, a1 * v)
                return ((a0 + 1.0) * 0.5 * v, a1 * UNICYCLE_MAX_TURN)
        a0, a1 = validate_action(action, self.action_space, self.table, self.kinematics, self.v_pref).tolist()
        return (a0, a1)
