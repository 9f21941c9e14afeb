"""trajectory_msgs/MultiDOFJointTrajectory <-> SampledStates; nav_msgs/Path <-> (N, 4, 4).

A trajectory message has one joint, ``base_link``, and one point per sample: the transform
holds the position and a yaw-only rotation, ``velocities[0]`` the linear velocity (world
frame, m/s) and ``angular.z`` = yaw rate (rad/s), ``accelerations[0].linear`` the linear
acceleration (m/s^2), ``time_from_start`` the sample time (rounded to the nanosecond).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Quaternion, Transform, Twist, Vector3
from nav_msgs.msg import Path
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ap_msgs_py.errors import fail
from ap_msgs_py.geometry import (
    matrices_to_poses,
    poses_to_matrices,
    quaternion_to_yaw,
    yaw_to_quaternion,
)
from ap_msgs_py.stamps import (
    NS_PER_S,
    StampLike,
    make_header,
    seconds_to_duration,
    stamp_to_ns,
)

JOINT_NAME = "base_link"
"""The single joint of a trajectory message."""

Array = npt.NDArray[np.float64]


def _readonly(a: Array) -> Array:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class SampledStates:
    """Flat-output states of the vehicle sampled along a trajectory (arrays are read-only)."""

    t: Array
    """(N,) seconds from the trajectory start, >= 0 and strictly increasing."""
    position: Array
    """(N, 3) metres, world frame."""
    velocity: Array
    """(N, 3) m/s, world frame."""
    acceleration: Array
    """(N, 3) m/s^2, world frame."""
    yaw: Array
    """(N,) radians about +z; continuous (unwrapped) when read from a message."""
    yaw_rate: Array
    """(N,) rad/s."""

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64)
        if t.ndim != 1:
            raise fail("SampledStates.t", "shape (N,)", t.shape)
        n = len(t)
        shapes = {
            "position": (n, 3),
            "velocity": (n, 3),
            "acceleration": (n, 3),
            "yaw": (n,),
            "yaw_rate": (n,),
        }
        arrays = {"t": t}
        for name, shape in shapes.items():
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise fail(
                    f"SampledStates.{name}", f"shape {shape} (N = {n} samples of t)", a.shape
                )
            arrays[name] = a
        for name, a in arrays.items():
            if not np.isfinite(a).all():
                bad = int(np.flatnonzero(~np.isfinite(a.reshape(n, -1)).all(axis=1))[0])
                raise fail(f"SampledStates.{name}[{bad}]", "finite values", a[bad].tolist())
        if n and t[0] < 0:
            raise fail("SampledStates.t[0]", "seconds from start >= 0", float(t[0]))
        if n > 1 and (np.diff(t) <= 0).any():
            bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise fail(
                f"SampledStates.t[{bad}]",
                f"strictly increasing times (> t[{bad - 1}] = {t[bad - 1]!r})",
                float(t[bad]),
            )
        for name, a in arrays.items():
            object.__setattr__(self, name, _readonly(a))

    def __len__(self) -> int:
        """Number of samples N."""
        return len(self.t)

    @property
    def quaternion(self) -> Array:
        """(N, 4) yaw-only quaternions (x, y, z, w)."""
        return yaw_to_quaternion(self.yaw).reshape(len(self.t), 4)

    @property
    def duration(self) -> float:
        """Time of the last sample, seconds (0 for an empty trajectory)."""
        return float(self.t[-1]) if len(self.t) else 0.0


def _vector(v: npt.NDArray) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def states_to_trajectory(
    states: SampledStates, stamp: StampLike, frame_id: str = "map"
) -> MultiDOFJointTrajectory:
    """Return sampled states as a MultiDOFJointTrajectory with one joint ``base_link``.

    Args:
        states: the samples.
        stamp: header stamp; it is the trajectory's id (see :func:`trajectory_id`).
        frame_id: frame of positions and velocities.
    """
    if not isinstance(states, SampledStates):
        raise fail("states", "a SampledStates", type(states).__name__)
    msg = MultiDOFJointTrajectory(header=make_header(stamp, frame_id), joint_names=[JOINT_NAME])
    q = states.quaternion
    points = []
    for i in range(len(states)):
        p = states.position[i]
        qi = q[i]
        points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=[
                    Transform(
                        translation=_vector(p),
                        rotation=Quaternion(
                            x=float(qi[0]), y=float(qi[1]), z=float(qi[2]), w=float(qi[3])
                        ),
                    )
                ],
                velocities=[
                    Twist(
                        linear=_vector(states.velocity[i]),
                        angular=Vector3(z=float(states.yaw_rate[i])),
                    )
                ],
                accelerations=[Twist(linear=_vector(states.acceleration[i]))],
                time_from_start=seconds_to_duration(states.t[i]),
            )
        )
    msg.points = points
    return msg


def trajectory_to_states(msg: MultiDOFJointTrajectory) -> SampledStates:
    """Return the samples of a one-joint MultiDOFJointTrajectory.

    Points without ``velocities`` or ``accelerations`` read as zeros there. Yaw is taken from
    each transform's rotation (roll and pitch, if any, are ignored) and unwrapped along the
    trajectory so it is continuous.

    Raises:
        MsgError: not exactly one joint, a point without exactly one transform, more than one
            velocity/acceleration, NaN or zero quaternions, non-increasing times.
    """
    if len(msg.joint_names) != 1:
        raise fail(
            "MultiDOFJointTrajectory.joint_names",
            f"exactly one joint ([{JOINT_NAME!r}])",
            list(msg.joint_names),
        )
    n = len(msg.points)
    t = np.empty(n)
    pos, vel, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    quat, yaw_rate = np.empty((n, 4)), np.zeros(n)
    for i, pt in enumerate(msg.points):
        field = f"MultiDOFJointTrajectory.points[{i}]"
        if len(pt.transforms) != 1:
            raise fail(f"{field}.transforms", "exactly 1 transform", len(pt.transforms))
        for name in ("velocities", "accelerations"):
            if len(getattr(pt, name)) > 1:
                raise fail(f"{field}.{name}", "0 or 1 entries", len(getattr(pt, name)))
        tr = pt.transforms[0]
        pos[i] = (tr.translation.x, tr.translation.y, tr.translation.z)
        quat[i] = (tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w)
        if pt.velocities:
            v = pt.velocities[0]
            vel[i] = (v.linear.x, v.linear.y, v.linear.z)
            yaw_rate[i] = v.angular.z
        if pt.accelerations:
            a = pt.accelerations[0].linear
            acc[i] = (a.x, a.y, a.z)
        d = pt.time_from_start
        t[i] = (int(d.sec) * NS_PER_S + int(d.nanosec)) / NS_PER_S
    if n > 1 and (np.diff(t) <= 0).any():
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise fail(
            f"MultiDOFJointTrajectory.points[{bad}].time_from_start",
            f"strictly increasing times (> {t[bad - 1]!r} s of the point before)",
            f"{t[bad]!r} s",
            quote=False,
        )
    yaw = np.unwrap(quaternion_to_yaw(quat.reshape(n, 4))) if n else np.empty(0)
    return SampledStates(
        t=t, position=pos, velocity=vel, acceleration=acc, yaw=yaw, yaw_rate=yaw_rate
    )


def trajectory_id(msg: MultiDOFJointTrajectory) -> int:
    """Return a trajectory's id: its ``header.stamp`` in integer nanoseconds."""
    stamp: Time = msg.header.stamp
    return stamp_to_ns(stamp)


def matrices_to_path(ts: npt.ArrayLike, stamp: StampLike, frame_id: str) -> Path:
    """Return (N, 4, 4) poses as a nav_msgs/Path; every pose carries the path's header.

    Raises:
        MsgError: wrong shape or an invalid matrix (see ``geometry.matrix_to_pose``).
    """
    header = make_header(stamp, frame_id)
    poses = matrices_to_poses(ts, "path matrices")
    return Path(
        header=header,
        poses=[PoseStamped(header=make_header(header.stamp, frame_id), pose=p) for p in poses],
    )


def path_to_matrices(msg: Path) -> Array:
    """Return the poses of a nav_msgs/Path as (N, 4, 4) float64 matrices."""
    return poses_to_matrices([p.pose for p in msg.poses], "Path.poses")


__all__ = [
    "JOINT_NAME",
    "SampledStates",
    "matrices_to_path",
    "path_to_matrices",
    "states_to_trajectory",
    "trajectory_id",
    "trajectory_to_states",
]
