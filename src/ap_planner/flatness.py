"""Attitude, thrust and body rates of a quadrotor from its flat outputs (differential flatness).

For flat outputs position ``p(t)`` and yaw ``psi(t)`` (world z up, gravity -z), the thrust
direction is ``z_B = (a + g e3) / |a + g e3|``; with ``x_C = (cos psi, sin psi, 0)`` and
``y_C = (-sin psi, cos psi, 0)`` the body axes are ``x_B = y_C x z_B / |y_C x z_B|`` and
``y_B = z_B x x_B``. The body rates and angular accelerations follow from the jerk and snap
(as in Faessler, Franchi and Scaramuzza 2018 without rotor drag; the angular accelerations
are the time derivatives of these, derived in the code):

    w_x = -y_B . j / c,      w_y = x_B . j / c,
    w_z = (psi' x_C . x_B + w_y y_C . z_B) / |y_C x z_B|,

with ``c = |a + g e3|`` the mass-normalised thrust. Defaults are rotorpy's Crazyflie 2.0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .config import QuadrotorParams, TimingConfig
from .errors import PlannerError
from .minsnap import FlatState, Trajectory

__all__ = ["AttitudeStates", "FeasibilityReport", "check_feasibility", "flat_to_attitude"]


class AttitudeStates(NamedTuple):
    """Full state and inputs along a trajectory, N samples."""

    rotation: npt.NDArray[np.float64]
    """(N, 3, 3) R_world_body (columns x_B, y_B, z_B)."""
    quaternion: npt.NDArray[np.float64]
    """(N, 4) the same rotation as (x, y, z, w)."""
    thrust: npt.NDArray[np.float64]
    """(N,) collective thrust, N."""
    body_rates: npt.NDArray[np.float64]
    """(N, 3) angular velocity in the body frame, rad/s."""
    angular_acceleration: npt.NDArray[np.float64]
    """(N, 3) body frame, rad/s^2."""
    torque: npt.NDArray[np.float64]
    """(N, 3) body torque J w' + w x J w, N m."""


def _rotation_to_quaternion(R: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(N, 3, 3) -> (N, 4) (x, y, z, w), w >= 0."""
    m = R
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack(
        [
            1 + 2 * m[:, 0, 0] - tr,
            1 + 2 * m[:, 1, 1] - tr,
            1 + 2 * m[:, 2, 2] - tr,
            1 + tr,
        ],
        axis=-1,
    )
    k = np.argmax(cand, axis=-1)
    q = np.empty((len(R), 4))
    for i in range(len(R)):
        r = m[i]
        if k[i] == 3:
            w = 0.5 * np.sqrt(cand[i, 3])
            q[i] = [
                (r[2, 1] - r[1, 2]) / (4 * w),
                (r[0, 2] - r[2, 0]) / (4 * w),
                (r[1, 0] - r[0, 1]) / (4 * w),
                w,
            ]
        elif k[i] == 0:
            x = 0.5 * np.sqrt(cand[i, 0])
            q[i] = [
                x,
                (r[0, 1] + r[1, 0]) / (4 * x),
                (r[0, 2] + r[2, 0]) / (4 * x),
                (r[2, 1] - r[1, 2]) / (4 * x),
            ]
        elif k[i] == 1:
            y = 0.5 * np.sqrt(cand[i, 1])
            q[i] = [
                (r[0, 1] + r[1, 0]) / (4 * y),
                y,
                (r[1, 2] + r[2, 1]) / (4 * y),
                (r[0, 2] - r[2, 0]) / (4 * y),
            ]
        else:
            z = 0.5 * np.sqrt(cand[i, 2])
            q[i] = [
                (r[0, 2] + r[2, 0]) / (4 * z),
                (r[1, 2] + r[2, 1]) / (4 * z),
                z,
                (r[1, 0] - r[0, 1]) / (4 * z),
            ]
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q


def flat_to_attitude(state: FlatState, params: QuadrotorParams | None = None) -> AttitudeStates:
    """Attitude, thrust, body rates and torques along sampled flat outputs.

    Raises:
        PlannerError: the commanded acceleration is free fall (zero thrust direction) or
            the thrust points along the heading (yaw undefined).
    """
    params = params or QuadrotorParams()
    g = np.array([0.0, 0.0, params.gravity])
    t_vec = state.acceleration + g
    c = np.linalg.norm(t_vec, axis=1)
    if np.any(c < 1e-9):
        raise PlannerError("acceleration equals -g somewhere: thrust direction undefined")
    z_b = t_vec / c[:, None]
    psi = state.yaw
    x_c = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=-1)
    y_c = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=-1)
    cross = np.cross(y_c, z_b)
    n = np.linalg.norm(cross, axis=1)
    if np.any(n < 1e-9):
        raise PlannerError("thrust direction is horizontal along the heading: yaw undefined")
    x_b = cross / n[:, None]
    y_b = np.cross(z_b, x_b)
    R = np.stack([x_b, y_b, z_b], axis=-1)
    j = state.jerk
    s = state.snap
    dot = lambda u, v: np.einsum("ni,ni->n", u, v)  # noqa: E731
    wx = -dot(y_b, j) / c
    wy = dot(x_b, j) / c
    wz = (state.yaw_rate * dot(x_c, x_b) + wy * dot(y_c, z_b)) / n
    c_dot = dot(z_b, j)
    ax = (-dot(y_b, s) - 2.0 * c_dot * wx + c * wy * wz) / c
    ay = (dot(x_b, s) - 2.0 * c_dot * wy - c * wx * wz) / c
    psi_d = state.yaw_rate
    # d/dt of  n w_z = psi' x_C.x_B + w_y y_C.z_B  (n = y_C.y_B = |y_C x z_B|).
    az = (
        state.yaw_acceleration * dot(x_c, x_b)
        + 2.0 * psi_d * wz * dot(x_c, y_b)
        - 2.0 * psi_d * wy * dot(x_c, z_b)
        + ay * dot(y_c, z_b)
        - wx * wy * n
        - wx * wz * dot(y_c, z_b)
    ) / n
    w = np.stack([wx, wy, wz], axis=-1)
    alpha = np.stack([ax, ay, az], axis=-1)
    J = np.array([params.ixx, params.iyy, params.izz])
    torque = alpha * J + np.cross(w, w * J)
    return AttitudeStates(R, _rotation_to_quaternion(R), params.mass * c, w, alpha, torque)


class FeasibilityReport(NamedTuple):
    """Peaks along a trajectory against the limits."""

    feasible: bool
    """All limits kept."""
    peak_speed: float
    """m/s."""
    peak_acceleration: float
    """m/s^2."""
    peak_thrust: float
    """N."""
    min_thrust: float
    """N."""
    peak_body_rate: float
    """rad/s (norm)."""
    peak_yaw_rate: float
    """rad/s."""
    violations: tuple[str, ...]
    """One line per violated limit."""


def check_feasibility(
    trajectory: Trajectory,
    timing: TimingConfig | None = None,
    params: QuadrotorParams | None = None,
    *,
    rate_hz: float = 200.0,
    tolerance: float = 1e-3,
) -> FeasibilityReport:
    """Sample the trajectory densely; compare peak speed, acceleration and thrust to limits.

    Args:
        trajectory: the trajectory.
        timing: speed and acceleration limits (acceleration limit = the larger ramp).
        params: quadrotor parameters (thrust limits).
        rate_hz: sampling rate of the check, Hz.
        tolerance: relative slack on each limit.
    """
    timing = timing or TimingConfig()
    params = params or QuadrotorParams()
    st = trajectory.sample(trajectory.times(rate_hz))
    att = flat_to_attitude(st, params)
    speed = float(np.linalg.norm(st.velocity, axis=1).max())
    acc = float(np.linalg.norm(st.acceleration, axis=1).max())
    a_lim = max(timing.acceleration, timing.deceleration)
    violations = []
    if speed > timing.cruise_speed * (1 + tolerance):
        violations.append(f"peak speed {speed:.3f} m/s > {timing.cruise_speed} m/s")
    if acc > a_lim * (1 + tolerance):
        violations.append(f"peak acceleration {acc:.3f} m/s^2 > {a_lim} m/s^2")
    f_max, f_min = float(att.thrust.max()), float(att.thrust.min())
    if f_max > params.max_thrust * (1 + tolerance):
        violations.append(f"peak thrust {f_max:.4f} N > {params.max_thrust} N")
    if f_min < params.min_thrust * (1 - tolerance):
        violations.append(f"min thrust {f_min:.4f} N < {params.min_thrust} N")
    return FeasibilityReport(
        not violations,
        speed,
        acc,
        f_max,
        f_min,
        float(np.linalg.norm(att.body_rates, axis=1).max()),
        float(np.abs(st.yaw_rate).max()),
        tuple(violations),
    )
