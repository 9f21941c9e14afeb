"""Flying a sampled trajectory: camera poses at the camera rate, attitude, collisions.

The trajectory's samples (time, position, velocity, acceleration, yaw, yaw rate) are
interpolated with cubic Hermite splines (position with velocity, yaw with yaw rate). The
body's attitude follows from differential flatness: thrust (body z) along acceleration plus
gravity, body x the projection of the yaw heading. The camera's optical axis looks along
body x; gimbal-levelled (yaw only, the default) or rigidly mounted.

A sphere of ``collision_radius`` is swept along the path at ``collision_step`` spacing
against the exact point-to-mesh distance; a trajectory that enters an obstacle stops at
the last safe sample (within ``collision_step`` of contact) and is reported collided.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ap_msgs_py.camera import optical_poses, yaw_rotations
from ap_sim.errors import SimError
from ap_sim.scene import DEFAULT_BODY_RADIUS, MAX_BODY_RADIUS, Scene

GRAVITY = 9.81
"""Gravitational acceleration, m/s^2."""

_MAX_FINE_SAMPLES = 400_000
"""Upper bound on collision-check samples of one trajectory."""


class StatesLike(Protocol):
    """Anything with the fields of ``ap_msgs_py.trajectory.SampledStates``."""

    t: npt.ArrayLike
    position: npt.ArrayLike
    velocity: npt.ArrayLike
    acceleration: npt.ArrayLike
    yaw: npt.ArrayLike
    yaw_rate: npt.ArrayLike


@dataclass(frozen=True)
class FlightConfig:
    """How trajectories are flown and checked."""

    camera_rate_hz: float = 10.0
    """Frames per second of simulated time."""
    gimbal: bool = True
    """True: the camera is levelled (yaw only); False: rigidly mounted on the body."""
    collision_radius: float = DEFAULT_BODY_RADIUS
    """Radius of the body's collision sphere, metres."""
    collision_step: float = 0.02
    """Largest spacing of collision checks along the path, metres."""
    bounds_margin: float = 0.05
    """How far a trajectory may stray outside the scene's bounding box, metres."""
    start_tolerance: float = 0.3
    """Largest distance between a trajectory's start and the body's position, metres."""

    def __post_init__(self) -> None:
        if not self.camera_rate_hz > 0:
            raise SimError(f"camera_rate_hz must be > 0; got {self.camera_rate_hz}")
        if not 0 < self.collision_radius <= MAX_BODY_RADIUS:
            raise SimError(
                f"collision_radius must lie in (0, {MAX_BODY_RADIUS}] m; got "
                f"{self.collision_radius}"
            )
        if not 0 < self.collision_step <= 0.2:
            raise SimError(f"collision_step must lie in (0, 0.2] m; got {self.collision_step}")
        if self.bounds_margin < 0 or self.start_tolerance <= 0:
            raise SimError(
                f"bounds_margin must be >= 0 and start_tolerance > 0; got "
                f"{self.bounds_margin}, {self.start_tolerance}"
            )


class FlightPlan(NamedTuple):
    """The frames of one flown trajectory (after the collision check).

    Attributes:
        t: (N,) seconds from the trajectory's start of each frame.
        position: (N, 3) body position, metres.
        velocity: (N, 3) world-frame velocity, m/s (zero at a collision stop).
        acceleration: (N, 3) m/s^2.
        yaw: (N,) radians.
        yaw_rate: (N,) rad/s.
        R_body: (N, 3, 3) body attitude (x forward, y left, z up) in the world.
        angular_velocity: (N, 3) body-frame angular velocity, rad/s.
        T_world_cam: (N, 4, 4) optical-frame poses.
        distance: (N,) path length flown from the trajectory's start to each frame, metres.
        collided: whether the trajectory entered an obstacle (it then stops at the last frame).
        collision_t: seconds from start of the first colliding sample (nan without collision).
        collision_point: (3,) body position at that sample (nan without collision).
    """

    t: npt.NDArray[np.float64]
    position: npt.NDArray[np.float64]
    velocity: npt.NDArray[np.float64]
    acceleration: npt.NDArray[np.float64]
    yaw: npt.NDArray[np.float64]
    yaw_rate: npt.NDArray[np.float64]
    R_body: npt.NDArray[np.float64]
    angular_velocity: npt.NDArray[np.float64]
    T_world_cam: npt.NDArray[np.float64]
    distance: npt.NDArray[np.float64]
    collided: bool
    collision_t: float
    collision_point: npt.NDArray[np.float64]

    def __len__(self) -> int:  # type: ignore[override]
        """Number of frames."""
        return len(self.t)


class _Samples(NamedTuple):
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


def validate_states(
    states: StatesLike, bounds: npt.ArrayLike, margin: float = 0.05
) -> _Samples:
    """Check a sampled trajectory and return its arrays as float64.

    Args:
        states: the samples.
        bounds: (2, 3) min and max corner the positions must stay within, metres.
        margin: tolerance on the bounds, metres.

    Returns:
        The samples (t relative to the first sample).
    """
    try:
        arrs = [np.asarray(getattr(states, k), dtype=np.float64) for k in _Samples._fields]
    except AttributeError as err:
        raise SimError(
            f"trajectory must have fields {_Samples._fields}; {err}"
        ) from err
    except (TypeError, ValueError) as err:
        raise SimError(f"trajectory fields must be numeric arrays; {err}") from err
    t, pos, vel, acc, yaw, yaw_rate = arrs
    n = t.size
    if t.ndim != 1 or n == 0:
        raise SimError(f"trajectory is empty or t is not 1-D: t has shape {t.shape}")
    for name, a, shape in (
        ("position", pos, (n, 3)), ("velocity", vel, (n, 3)),
        ("acceleration", acc, (n, 3)), ("yaw", yaw, (n,)), ("yaw_rate", yaw_rate, (n,)),
    ):
        if a.shape != shape:
            raise SimError(f"trajectory {name} must have shape {shape}; got {a.shape}")
    for name, a in zip(_Samples._fields, arrs, strict=True):
        if not np.all(np.isfinite(a)):
            bad = int(np.flatnonzero(~np.isfinite(a.reshape(n, -1)).all(axis=1))[0])
            raise SimError(f"trajectory {name}[{bad}] is not finite (NaN or inf)")
    if n > 1 and np.any(np.diff(t) <= 0):
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise SimError(
            f"trajectory times must increase strictly; t[{bad}] = {t[bad]} after "
            f"t[{bad - 1}] = {t[bad - 1]}"
        )
    b = np.asarray(bounds, dtype=np.float64)
    outside = np.any((pos < b[0] - margin) | (pos > b[1] + margin), axis=1)
    if np.any(outside):
        bad = int(np.flatnonzero(outside)[0])
        raise SimError(
            f"trajectory position[{bad}] = {np.round(pos[bad], 3).tolist()} lies outside the "
            f"scene bounds {np.round(b, 3).tolist()}"
        )
    return _Samples(t - t[0], pos, vel, acc, yaw, yaw_rate)


def _hermite(t: np.ndarray, x: np.ndarray, dx: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of x (N, ...) with derivatives dx at query times tq."""
    if len(t) == 1:
        return np.repeat(x[:1], len(tq), axis=0)
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    h = t[i + 1] - t[i]
    s = np.clip((tq - t[i]) / h, 0.0, 1.0)
    shape = (-1,) + (1,) * (x.ndim - 1)
    s, h = s.reshape(shape), h.reshape(shape)
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * x[i]
        + (s3 - 2 * s2 + s) * h * dx[i]
        + (-2 * s3 + 3 * s2) * x[i + 1]
        + (s3 - s2) * h * dx[i + 1]
    )


def _linear(t: np.ndarray, x: np.ndarray, tq: np.ndarray) -> np.ndarray:
    if len(t) == 1:
        return np.repeat(x[:1], len(tq), axis=0)
    if x.ndim == 1:
        return np.interp(tq, t, x)
    return np.stack([np.interp(tq, t, x[:, k]) for k in range(x.shape[1])], axis=1)


def flat_attitude(acceleration: npt.ArrayLike, yaw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Body attitude from differential flatness.

    Args:
        acceleration: (N, 3) world-frame acceleration, m/s^2.
        yaw: (N,) heading, radians.

    Returns:
        (N, 3, 3) rotations body -> world; body z along acceleration + gravity, body x the
        heading projected onto the plane normal to body z.
    """
    a = np.asarray(acceleration, dtype=np.float64).reshape(-1, 3)
    psi = np.asarray(yaw, dtype=np.float64).reshape(-1)
    thrust = a + np.array([0.0, 0.0, GRAVITY])
    norm = np.linalg.norm(thrust, axis=1, keepdims=True)
    z_b = np.where(norm > 1e-6, thrust / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])
    x_c = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    return np.stack([x_b, y_b, z_b], axis=2)


def camera_poses(
    position: npt.ArrayLike,
    R_body: npt.ArrayLike,
    yaw: npt.ArrayLike,
    gimbal: bool = True,
) -> npt.NDArray[np.float64]:
    """Optical-frame poses of the camera at the body's origin (``ap_msgs_py.camera``).

    Args:
        position: (N, 3) body positions, metres.
        R_body: (N, 3, 3) body attitudes.
        yaw: (N,) headings, radians (used with the gimbal).
        gimbal: levelled camera (yaw only) or rigidly mounted.

    Returns:
        (N, 4, 4) T_world_cam.
    """
    R = yaw_rotations(yaw) if gimbal else R_body
    return optical_poses(position, R)


def _body_rates(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity by finite differences of the attitude (N, 3)."""
    w = np.zeros((len(t), 3))
    if len(t) < 2:
        return w
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    rv = Rotation.from_matrix(rel).as_rotvec() / np.diff(t)[:, None]
    w[:-1] = rv
    w[-1] = rv[-1]
    return w


def plan_flight(
    states: StatesLike,
    scene: Scene,
    config: FlightConfig | None = None,
    start_position: npt.ArrayLike | None = None,
) -> FlightPlan:
    """Fly a trajectory through a scene: frames at the camera rate up to the end or a crash.

    Args:
        states: the trajectory samples (``ap_msgs_py.trajectory.SampledStates`` or alike).
        scene: the scene flown through.
        config: flight settings.
        start_position: (3,) where the body is now; the trajectory must start within
            ``config.start_tolerance`` of it.

    Returns:
        The frames; ``collided`` tells whether it stopped at an obstacle.
    """
    cfg = config or FlightConfig()
    s = validate_states(states, scene.bounds, cfg.bounds_margin)
    if start_position is not None:
        gap = float(np.linalg.norm(s.position[0] - np.asarray(start_position, np.float64)))
        if gap > cfg.start_tolerance:
            raise SimError(
                f"trajectory starts {gap:.2f} m from the body (at "
                f"{np.round(np.asarray(start_position, float), 2).tolist()}); expected within "
                f"{cfg.start_tolerance} m"
            )
    duration = float(s.t[-1])
    period = 1.0 / cfg.camera_rate_hz
    if duration / period > _MAX_FINE_SAMPLES:  # refused before any array is allocated
        raise SimError(
            f"trajectory lasts {duration:.4g} s, {duration / period:.4g} camera frames at "
            f"{cfg.camera_rate_hz} Hz; at most {_MAX_FINE_SAMPLES} samples are allowed"
        )
    frame_t = np.arange(0.0, duration + 1e-9, period)
    if duration - frame_t[-1] > 1e-6:
        frame_t = np.append(frame_t, duration)
    # Dense samples for the collision sweep, with every frame time among them.
    step = np.linalg.norm(np.diff(s.position, axis=0), axis=1) if len(s.t) > 1 else [0.0]
    vmax = max(float(np.max(np.linalg.norm(s.velocity, axis=1))),
               float(np.max(np.asarray(step) / np.maximum(np.diff(s.t), 1e-9)))
               if len(s.t) > 1 else 0.0)
    # Hermite overshoot is bounded by 1.5 x the chord speed; leave a margin.
    dt_fine = min(period, cfg.collision_step / max(1.5 * vmax, 1e-6))
    # A speed whose norm overflows to inf gives dt_fine = 0: infinitely many samples.
    ratio = duration / dt_fine if dt_fine > 0 else np.inf
    if duration > 0 and ratio + 1 > _MAX_FINE_SAMPLES:
        raise SimError(
            f"trajectory needs {ratio + 1:.4g} collision samples (duration {duration:.1f} s at "
            f"up to {vmax:.2f} m/s); at most {_MAX_FINE_SAMPLES} are allowed"
        )
    n_fine = int(np.ceil(ratio)) + 1 if duration > 0 else 1
    fine_t = np.union1d(np.linspace(0.0, duration, n_fine), frame_t)
    fine_p = _hermite(s.t, s.position, s.velocity, fine_t)
    clear = scene.distance.distance(fine_p) > cfg.collision_radius
    collided = not bool(np.all(clear))
    collision_t = float("nan")
    collision_point = np.full(3, np.nan)
    if collided:
        k = int(np.argmin(clear))
        collision_t = float(fine_t[k])
        collision_point = fine_p[k].copy()
        if k == 0:
            keep_t = np.zeros(0)
        else:
            safe_t = float(fine_t[k - 1])
            keep_t = frame_t[frame_t <= safe_t + 1e-12]
            if len(keep_t) == 0 or safe_t - keep_t[-1] > 1e-9:
                keep_t = np.append(keep_t, safe_t)
        frame_t = keep_t
    seg = np.linalg.norm(np.diff(fine_p, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    distance = np.interp(frame_t, fine_t, cum)
    yaw_knots = np.unwrap(s.yaw)
    pos = _hermite(s.t, s.position, s.velocity, frame_t)
    vel = _linear(s.t, s.velocity, frame_t)
    acc = _linear(s.t, s.acceleration, frame_t)
    yaw = _hermite(s.t, yaw_knots, s.yaw_rate, frame_t)
    yaw_rate = _linear(s.t, s.yaw_rate, frame_t)
    if collided and len(frame_t):
        vel[-1] = 0.0
        acc[-1] = 0.0
        yaw_rate[-1] = 0.0
    R_body = flat_attitude(acc, yaw) if len(frame_t) else np.zeros((0, 3, 3))
    T = camera_poses(pos, R_body, yaw, cfg.gimbal) if len(frame_t) else np.zeros((0, 4, 4))
    return FlightPlan(
        t=frame_t,
        position=pos,
        velocity=vel,
        acceleration=acc,
        yaw=yaw,
        yaw_rate=yaw_rate,
        R_body=R_body,
        angular_velocity=_body_rates(R_body, frame_t),
        T_world_cam=T,
        distance=distance,
        collided=collided,
        collision_t=collision_t,
        collision_point=collision_point,
    )


def spin_states(
    position: npt.ArrayLike, yaw0: float, duration: float, rate_hz: float = 50.0
):
    """A full turn in place: yaw from ``yaw0`` to ``yaw0 + 2 pi`` with zero rate at both ends.

    Args:
        position: (3,) where to turn, metres.
        yaw0: initial heading, radians.
        duration: seconds (> 0).
        rate_hz: sample rate of the returned states.

    Returns:
        ``ap_msgs_py.trajectory.SampledStates`` (smoothstep yaw profile, zero velocity).
    """
    from ap_msgs_py.trajectory import SampledStates

    if not duration > 0:
        raise SimError(f"spin duration must be > 0 s; got {duration}")
    n = max(2, int(np.ceil(duration * rate_hz)) + 1)
    t = np.linspace(0.0, duration, n)
    tau = t / duration
    yaw = yaw0 + 2 * np.pi * (3 * tau**2 - 2 * tau**3)
    yaw_rate = 2 * np.pi * (6 * tau - 6 * tau**2) / duration
    p = np.tile(np.asarray(position, dtype=np.float64).reshape(1, 3), (n, 1))
    zeros = np.zeros((n, 3))
    return SampledStates(t=t, position=p, velocity=zeros, acceleration=zeros, yaw=yaw,
                         yaw_rate=yaw_rate)


__all__ = [
    "GRAVITY",
    "FlightConfig",
    "FlightPlan",
    "StatesLike",
    "camera_poses",
    "flat_attitude",
    "plan_flight",
    "spin_states",
    "validate_states",
]
