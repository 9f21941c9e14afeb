"""Time allocation: a trapezoidal speed profile along the whole path, cut at the waypoints.

The body starts and ends at rest; it speeds up at ``acceleration`` to ``cruise_speed``,
cruises, and slows down at ``deceleration`` (a triangle when the path is too short to reach
cruise speed). Each segment gets the time the profile takes between its two waypoints'
arc lengths. The same profile over the yaw angle times the goal spin.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .config import TimingConfig
from .errors import PlannerError

__all__ = ["SpeedProfile", "segment_times", "spin_times", "trapezoid"]


class SpeedProfile(NamedTuple):
    """A rest-to-rest trapezoidal (or triangular) speed profile over a distance."""

    length: float
    """Distance covered (m, or rad for yaw)."""
    accel: float
    """Speed-up rate (m/s^2)."""
    decel: float
    """Slow-down rate, positive (m/s^2)."""
    peak_speed: float
    """Highest speed reached (m/s); the cruise speed unless the profile is a triangle."""
    t_accel: float
    """Duration of the speed-up phase, s."""
    t_cruise: float
    """Duration of the cruise phase, s."""
    t_decel: float
    """Duration of the slow-down phase, s."""

    @property
    def duration(self) -> float:
        """Total time, s."""
        return self.t_accel + self.t_cruise + self.t_decel

    def speed(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Speed at times ``t`` (s), clamped to rest outside [0, duration]."""
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        t1 = self.t_accel
        t2 = t1 + self.t_cruise
        return np.where(
            t < t1,
            self.accel * t,
            np.where(t < t2, self.peak_speed, self.peak_speed - self.decel * (t - t2)),
        ).clip(min=0.0)

    def distance(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Distance covered by times ``t`` (s)."""
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        t1 = self.t_accel
        t2 = t1 + self.t_cruise
        s1 = 0.5 * self.accel * t1**2
        s2 = s1 + self.peak_speed * self.t_cruise
        return np.where(
            t < t1,
            0.5 * self.accel * t**2,
            np.where(
                t < t2,
                s1 + self.peak_speed * (t - t1),
                s2 + self.peak_speed * (t - t2) - 0.5 * self.decel * (t - t2) ** 2,
            ),
        )

    def time_at(self, s: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Time (s) at which distance ``s`` is reached (the inverse of :meth:`distance`)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        s1 = 0.5 * self.accel * self.t_accel**2
        s2 = s1 + self.peak_speed * self.t_cruise
        t2 = self.t_accel + self.t_cruise
        v = self.peak_speed
        rest = np.maximum(v**2 - 2.0 * self.decel * (s - s2), 0.0)
        return np.where(
            s < s1,
            np.sqrt(2.0 * s / self.accel),
            np.where(
                s < s2,
                self.t_accel + (s - s1) / max(v, 1e-300),
                t2 + (v - np.sqrt(rest)) / self.decel,
            ),
        )


def trapezoid(length: float, cruise: float, accel: float, decel: float) -> SpeedProfile:
    """Rest-to-rest speed profile over ``length`` with the given limits.

    Raises:
        PlannerError: a negative length or non-positive limit.
    """
    if not (math.isfinite(length) and length >= 0):
        raise PlannerError(f"profile length must be finite and >= 0, got {length}")
    if not (cruise > 0 and accel > 0 and decel > 0):
        raise PlannerError(
            f"speed limits must be > 0, got cruise {cruise}, accel {accel}, decel {decel}"
        )
    # Distance needed to reach cruise speed and stop again.
    ramp = 0.5 * cruise**2 * (1.0 / accel + 1.0 / decel)
    if length >= ramp:
        peak = cruise
        t_cruise = (length - ramp) / cruise
    else:
        peak = math.sqrt(2.0 * length / (1.0 / accel + 1.0 / decel))
        t_cruise = 0.0
    return SpeedProfile(length, accel, decel, peak, peak / accel, t_cruise, peak / decel)


def segment_times(
    waypoints: npt.ArrayLike, config: TimingConfig | None = None
) -> npt.NDArray[np.float64]:
    """Durations of the segments between consecutive waypoints.

    Args:
        waypoints: (K, D) positions, m (K >= 2).
        config: limits.

    Returns:
        (K - 1,) segment durations, s, each at least ``config.min_segment_time``.
    """
    config = config or TimingConfig()
    wp = np.asarray(waypoints, dtype=np.float64)
    if wp.ndim != 2 or len(wp) < 2:
        raise PlannerError(f"need (K >= 2, D) waypoints, got shape {wp.shape}")
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    profile = trapezoid(
        float(arc[-1]), config.cruise_speed, config.acceleration, config.deceleration
    )
    times = np.diff(profile.time_at(arc))
    return np.maximum(times, config.min_segment_time)


def spin_times(angle: float, n_segments: int, config: TimingConfig | None = None):
    """Durations of ``n_segments`` equal-angle pieces of a rest-to-rest yaw spin.

    Args:
        angle: total yaw change (its magnitude is used), rad.
        n_segments: number of pieces.
        config: yaw rate and yaw acceleration limits.

    Returns:
        (n_segments,) durations, s.
    """
    config = config or TimingConfig()
    angle = abs(float(angle))
    profile = trapezoid(angle, config.yaw_rate, config.yaw_acceleration, config.yaw_acceleration)
    marks = np.linspace(0.0, angle, n_segments + 1)
    return np.maximum(np.diff(profile.time_at(marks)), config.min_segment_time)
