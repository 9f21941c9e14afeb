"""Ballerina yaw: a full turn along the path, another in place at the goal (He et al.).

Along the path the yaw waypoints advance in proportion to the time at which the body reaches
each waypoint, so the yaw rate is roughly constant while the body flies; at the goal the spin
is split into equal-angle yaw-only segments (the position holds still).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .config import TimingConfig, YawConfig
from .timing import spin_times

__all__ = ["YawPlan", "ballerina_yaw"]


class YawPlan(NamedTuple):
    """Yaw waypoints and segment times for the path and for the goal spin."""

    waypoints: npt.NDArray[np.float64]
    """(K + n_spin,) unwrapped yaw at the K path waypoints, then at the end of each spin
    segment, rad."""
    times: npt.NDArray[np.float64]
    """(K - 1 + n_spin,) durations: the position segments' times, then the spin's, s."""
    n_spin: int
    """Number of yaw-only segments at the goal (0 when there is no spin)."""


def ballerina_yaw(
    path_times: npt.ArrayLike,
    yaw0: float,
    config: YawConfig | None = None,
    timing: TimingConfig | None = None,
) -> YawPlan:
    """Yaw waypoints for a path flown with segment durations ``path_times``.

    Args:
        path_times: (K - 1,) position segment durations, s (may be empty: spin in place).
        yaw0: yaw at the start, rad.
        config: turns along the path and at the goal, direction, spin segments.
        timing: yaw rate and yaw acceleration of the spin.

    Returns:
        The yaw plan (its first K - 1 segment times equal ``path_times``).
    """
    config = config or YawConfig()
    timing = timing or TimingConfig()
    path_times = np.asarray(path_times, dtype=np.float64).reshape(-1)
    sign = float(config.direction)
    if len(path_times):
        frac = np.concatenate([[0.0], np.cumsum(path_times)]) / path_times.sum()
        path_yaw = yaw0 + sign * 2.0 * math.pi * config.turns_along_path * frac
    else:
        path_yaw = np.array([float(yaw0)])
    spin = 2.0 * math.pi * config.turns_at_goal
    n_spin = int(config.spin_segments) if spin > 0 else 0
    if n_spin:
        spin_yaw = path_yaw[-1] + sign * spin * np.arange(1, n_spin + 1) / n_spin
        spin_t = spin_times(spin, n_spin, timing)
    else:
        spin_yaw = np.empty(0)
        spin_t = np.empty(0)
    return YawPlan(
        np.concatenate([path_yaw, spin_yaw]), np.concatenate([path_times, spin_t]), n_spin
    )
