"""geometry_msgs Pose/PoseStamped/PoseArray and nav_msgs/Odometry <-> numpy.

Poses are (4, 4) float64 homogeneous matrices ``T_parent_child`` (map points from the child
frame to the parent frame); arrays of poses are (N, 4, 4). Quaternions are (x, y, z, w) as in
geometry_msgs. Quaternions read from messages are normalised (any finite non-zero
quaternion is accepted); quaternions produced here are unit with ``w >= 0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseArray,
    PoseStamped,
    Quaternion,
    Twist,
    Vector3,
)
from nav_msgs.msg import Odometry

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header

Array = npt.NDArray[np.float64]

ORTHONORMAL_TOL = 1e-6
"""Largest accepted ``max|R^T R - I|`` for a rotation block."""

LAST_ROW_TOL = 1e-9
"""Largest accepted deviation of a matrix's last row from [0, 0, 0, 1]."""

_QUAT_MIN_NORM = 1e-9


class BodyState(NamedTuple):
    """Rigid-body state of the vehicle (``base_link`` in ``map``)."""

    position: Array
    """(3,) metres, in the world frame."""
    quaternion: Array
    """(4,) unit (x, y, z, w), world-from-body rotation."""
    linear_velocity: Array
    """(3,) m/s, in the world frame."""
    angular_velocity: Array
    """(3,) rad/s, in the body frame."""


# ---------------------------------------------------------------- quaternions and rotations


def _label(field: str, i: int, indexed: bool) -> str:
    return f"{field}[{i}]" if indexed else field


def quaternions_to_matrices(
    q: npt.ArrayLike, field: str = "quaternion", *, indexed: bool = True
) -> Array:
    """Convert (N, 4) quaternions (x, y, z, w) to (N, 3, 3) rotation matrices.

    Args:
        q: (N, 4) quaternions; each is normalised first.
        field: name used in error messages.
        indexed: name the offending row (``field[i]``) in error messages.

    Raises:
        MsgError: wrong shape, a non-finite or a zero quaternion.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise fail(field, "shape (N, 4) (x, y, z, w)", q.shape)
    if not np.isfinite(q).all():
        bad = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
        raise fail(_label(field, bad, indexed), "finite (x, y, z, w)", q[bad].tolist())
    # Scale each row by its largest |component| first: the norm of (1e300, 0, 0, 1) would
    # overflow to inf and the quaternion would read as the identity.
    scale = np.abs(q).max(axis=1)
    q = q / np.where(scale > 1.0, scale, 1.0)[:, None]
    norm = np.linalg.norm(q, axis=1)
    if (norm < _QUAT_MIN_NORM).any():
        bad = int(np.flatnonzero(norm < _QUAT_MIN_NORM)[0])
        raise fail(_label(field, bad, indexed), "a non-zero quaternion", q[bad].tolist())
    x, y, z, w = (q / norm[:, None]).T
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def _check_rotations(r: Array, field: str, indexed: bool) -> None:
    if not np.isfinite(r).all():
        bad = int(np.flatnonzero(~np.isfinite(r).reshape(len(r), -1).all(axis=1))[0])
        raise fail(_label(field, bad, indexed), "a finite rotation matrix", r[bad].tolist())
    err = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2)) if len(r) else r
    if len(r) and (err > ORTHONORMAL_TOL).any():
        bad = int(np.flatnonzero(err > ORTHONORMAL_TOL)[0])
        raise fail(
            _label(field, bad, indexed),
            f"an orthonormal rotation (max|R^T R - I| <= {ORTHONORMAL_TOL:g})",
            f"max|R^T R - I| = {err[bad]:.3g} for {np.round(r[bad], 6).tolist()}",
            quote=False,
        )
    if len(r) and (np.linalg.det(r) < 0).any():
        bad = int(np.flatnonzero(np.linalg.det(r) < 0)[0])
        raise fail(
            _label(field, bad, indexed),
            "a proper rotation (det +1)",
            "a reflection (det -1)",
            quote=False,
        )


def matrices_to_quaternions(
    r: npt.ArrayLike, field: str = "rotation", *, indexed: bool = True
) -> Array:
    """Convert (N, 3, 3) rotation matrices to (N, 4) unit quaternions (x, y, z, w), w >= 0.

    Raises:
        MsgError: wrong shape, non-finite, non-orthonormal or reflecting matrices.
    """
    r = np.asarray(r, dtype=np.float64)
    if r.ndim != 3 or r.shape[1:] != (3, 3):
        raise fail(field, "shape (N, 3, 3)", r.shape)
    _check_rotations(r, field, indexed)
    q = np.empty((len(r), 4))
    tr = np.trace(r, axis1=1, axis2=2)
    diag = np.diagonal(r, axis1=1, axis2=2)
    # Shepperd: pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 for a stable square root.
    choice = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    for i in range(len(r)):
        m = r[i]
        c = choice[i]
        if c == 0:
            s = 2.0 * np.sqrt(1.0 + tr[i])
            q[i] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                    (m[1, 0] - m[0, 1]) / s, 0.25 * s]  # fmt: skip
        elif c == 1:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q[i] = [0.25 * s, (m[0, 1] + m[1, 0]) / s,
                    (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]  # fmt: skip
        elif c == 2:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q[i] = [(m[0, 1] + m[1, 0]) / s, 0.25 * s,
                    (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]  # fmt: skip
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q[i] = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s,
                    0.25 * s, (m[1, 0] - m[0, 1]) / s]  # fmt: skip
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q


def quaternion_to_matrix(q: npt.ArrayLike) -> Array:
    """Return the (3, 3) rotation of a (4,) quaternion (x, y, z, w) (normalised first).

    Raises:
        MsgError: wrong shape, non-finite or zero quaternion.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        raise fail("quaternion", "shape (4,) (x, y, z, w)", q.shape)
    return quaternions_to_matrices(q[None], indexed=False)[0]


def matrix_to_quaternion(m: npt.ArrayLike) -> Array:
    """Return the (4,) unit quaternion (x, y, z, w), w >= 0, of a (3, 3) or (4, 4) matrix.

    Raises:
        MsgError: wrong shape, non-finite, non-orthonormal or reflecting rotation.
    """
    m = np.asarray(m, dtype=np.float64)
    if m.shape not in ((3, 3), (4, 4)):
        raise fail("rotation matrix", "shape (3, 3) or (4, 4)", m.shape)
    return matrices_to_quaternions(m[None, :3, :3], indexed=False)[0]


def yaw_to_quaternion(yaw: float | npt.ArrayLike) -> Array:
    """Return the quaternion (x, y, z, w) of a rotation by ``yaw`` radians about +z.

    Args:
        yaw: scalar or (N,) radians.

    Returns:
        (4,) for a scalar, (N, 4) for an array.
    """
    y = np.asarray(yaw, dtype=np.float64)
    half = 0.5 * y
    q = np.stack([np.zeros_like(y), np.zeros_like(y), np.sin(half), np.cos(half)], axis=-1)
    q[q[..., 3] < 0] *= -1.0
    return q


def quaternion_to_yaw(q: npt.ArrayLike) -> float | Array:
    """Return the yaw (rotation about +z of the body x axis), radians in (-pi, pi].

    Args:
        q: (4,) or (N, 4) quaternions (x, y, z, w); need not be yaw-only.

    Returns:
        A float for (4,), an (N,) array for (N, 4).

    Raises:
        MsgError: wrong shape, non-finite or zero quaternion.
    """
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    r = quaternions_to_matrices(q[None] if single else q, indexed=not single)
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return float(yaw[0]) if single else yaw


# ---------------------------------------------------------------- poses


def _check_transforms(t: Array, field: str, indexed: bool) -> None:
    """Validate (N, 4, 4) homogeneous matrices (rotation blocks are checked later)."""
    if not np.isfinite(t[:, :3, 3]).all():
        bad = int(np.flatnonzero(~np.isfinite(t[:, :3, 3]).all(axis=1))[0])
        raise fail(f"{_label(field, bad, indexed)} translation", "finite", t[bad, :3, 3].tolist())
    if len(t):
        last = np.abs(t[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
        if (last > LAST_ROW_TOL).any():
            bad = int(np.flatnonzero(last > LAST_ROW_TOL)[0])
            raise fail(
                f"{_label(field, bad, indexed)} last row", "[0, 0, 0, 1]", t[bad, 3].tolist()
            )


def matrices_to_poses(
    ts: npt.ArrayLike, field: str = "pose matrices", indexed: bool = True
) -> list[Pose]:
    """Convert (N, 4, 4) homogeneous matrices to a list of N geometry_msgs/Pose.

    Args:
        ts: (N, 4, 4) matrices.
        field: name used in error messages.
        indexed: name the offending matrix (``field[i]``) in error messages.

    Raises:
        MsgError: wrong shape, non-finite values, last row not [0, 0, 0, 1], or a rotation
            block that is not orthonormal with determinant +1.
    """
    t = np.asarray(ts, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise fail(field, "shape (N, 4, 4)", t.shape)
    _check_transforms(t, field, indexed)
    q = matrices_to_quaternions(t[:, :3, :3], f"{field} rotation", indexed=indexed)
    poses = []
    for i in range(len(t)):
        p, qi = t[i, :3, 3], q[i]
        poses.append(
            Pose(
                position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(
                    x=float(qi[0]), y=float(qi[1]), z=float(qi[2]), w=float(qi[3])
                ),
            )
        )
    return poses


def poses_to_matrices(poses: Sequence[Pose], field: str = "poses", indexed: bool = True) -> Array:
    """Convert a sequence of N geometry_msgs/Pose to (N, 4, 4) float64 matrices.

    Args:
        poses: the poses; quaternions are normalised.
        field: name used in error messages.
        indexed: name the offending pose (``field[i]``) in error messages.

    Raises:
        MsgError: a non-finite position, a NaN or zero quaternion.
    """
    n = len(poses)
    pos = np.array([(p.position.x, p.position.y, p.position.z) for p in poses]).reshape(n, 3)
    quat = np.array(
        [(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) for p in poses]
    ).reshape(n, 4)
    if not np.isfinite(pos).all():
        bad = int(np.flatnonzero(~np.isfinite(pos).all(axis=1))[0])
        raise fail(f"{_label(field, bad, indexed)}.position", "finite x, y, z", pos[bad].tolist())
    t = np.zeros((n, 4, 4))
    t[:, :3, :3] = quaternions_to_matrices(quat, f"{field} orientation", indexed=indexed)
    t[:, :3, 3] = pos
    t[:, 3, 3] = 1.0
    return t


def _as_matrix(m: npt.ArrayLike, field: str) -> Array:
    t = np.asarray(m, dtype=np.float64)
    if t.shape != (4, 4):
        raise fail(field, "shape (4, 4)", t.shape)
    return t


def pose_to_matrix(pose: Pose) -> Array:
    """Return a geometry_msgs/Pose as a (4, 4) float64 homogeneous matrix.

    Raises:
        MsgError: non-finite position, NaN or zero quaternion.
    """
    return poses_to_matrices([pose], "Pose", indexed=False)[0]


def matrix_to_pose(m: npt.ArrayLike) -> Pose:
    """Return a (4, 4) homogeneous matrix as a geometry_msgs/Pose.

    Raises:
        MsgError: wrong shape, non-finite values, last row not [0, 0, 0, 1], or a rotation
            block that is not orthonormal with determinant +1.
    """
    return matrices_to_poses(_as_matrix(m, "pose matrix")[None], "pose matrix", indexed=False)[0]


def pose_stamped_to_matrix(msg: PoseStamped) -> Array:
    """Return the pose of a PoseStamped as a (4, 4) matrix (header not included)."""
    return poses_to_matrices([msg.pose], "PoseStamped.pose", indexed=False)[0]


def matrix_to_pose_stamped(m: npt.ArrayLike, stamp: StampLike, frame_id: str) -> PoseStamped:
    """Return a (4, 4) matrix as a PoseStamped in ``frame_id`` at ``stamp``."""
    pose = matrices_to_poses(_as_matrix(m, "pose matrix")[None], "pose matrix", indexed=False)[0]
    return PoseStamped(header=make_header(stamp, frame_id), pose=pose)


def pose_array_to_matrices(msg: PoseArray) -> Array:
    """Return the poses of a PoseArray as (N, 4, 4) float64 matrices (N may be 0)."""
    return poses_to_matrices(list(msg.poses), "PoseArray.poses")


def matrices_to_pose_array(ts: npt.ArrayLike, stamp: StampLike, frame_id: str) -> PoseArray:
    """Return (N, 4, 4) matrices as a PoseArray in ``frame_id`` at ``stamp``.

    Raises:
        MsgError: wrong shape or an invalid matrix (see :func:`matrix_to_pose`).
    """
    return PoseArray(header=make_header(stamp, frame_id), poses=matrices_to_poses(ts))


# ---------------------------------------------------------------- odometry


def _vec3(v: npt.ArrayLike, field: str) -> Array:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,):
        raise fail(field, "shape (3,)", a.shape)
    if not np.isfinite(a).all():
        raise fail(field, "finite values", a.tolist())
    return a


def odometry_to_state(msg: Odometry) -> BodyState:
    """Return the body state of a nav_msgs/Odometry.

    The message's twist is in the child (body) frame, as nav_msgs specifies; the linear
    velocity is rotated into the world frame, the angular velocity stays in the body frame.

    Raises:
        MsgError: non-finite values, NaN or zero quaternion.
    """
    t = poses_to_matrices([msg.pose.pose], "Odometry.pose.pose", indexed=False)[0]
    o = msg.pose.pose.orientation
    q = np.array([o.x, o.y, o.z, o.w])
    q /= np.linalg.norm(q)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    v_body = _vec3((lin.x, lin.y, lin.z), "Odometry.twist.twist.linear")
    w_body = _vec3((ang.x, ang.y, ang.z), "Odometry.twist.twist.angular")
    return BodyState(
        position=t[:3, 3].copy(),
        quaternion=q,
        linear_velocity=t[:3, :3] @ v_body,
        angular_velocity=w_body,
    )


def state_to_odometry(
    state: BodyState, stamp: StampLike, frame_id: str = "map", child_frame_id: str = "base_link"
) -> Odometry:
    """Return a BodyState as a nav_msgs/Odometry (twist in the child frame; zero covariances).

    Raises:
        MsgError: wrong shapes, non-finite values, NaN or zero quaternion.
    """
    p = _vec3(state.position, "BodyState.position")
    q = np.asarray(state.quaternion, dtype=np.float64)
    if q.shape != (4,):
        raise fail("BodyState.quaternion", "shape (4,) (x, y, z, w)", q.shape)
    r = quaternions_to_matrices(q[None], "BodyState.quaternion", indexed=False)[0]
    q = q / np.linalg.norm(q)
    v_body = r.T @ _vec3(state.linear_velocity, "BodyState.linear_velocity")
    w_body = _vec3(state.angular_velocity, "BodyState.angular_velocity")
    if not isinstance(child_frame_id, str):
        raise fail("Odometry.child_frame_id", "a str", type(child_frame_id).__name__)
    msg = Odometry(header=make_header(stamp, frame_id), child_frame_id=child_frame_id)
    msg.pose.pose = Pose(
        position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )
    msg.twist.twist = Twist(
        linear=Vector3(x=float(v_body[0]), y=float(v_body[1]), z=float(v_body[2])),
        angular=Vector3(x=float(w_body[0]), y=float(w_body[1]), z=float(w_body[2])),
    )
    return msg


__all__ = [
    "LAST_ROW_TOL",
    "ORTHONORMAL_TOL",
    "BodyState",
    "matrices_to_pose_array",
    "matrices_to_poses",
    "matrices_to_quaternions",
    "matrix_to_pose",
    "matrix_to_pose_stamped",
    "matrix_to_quaternion",
    "odometry_to_state",
    "pose_array_to_matrices",
    "poses_to_matrices",
    "pose_stamped_to_matrix",
    "pose_to_matrix",
    "quaternion_to_matrix",
    "quaternion_to_yaw",
    "quaternions_to_matrices",
    "state_to_odometry",
    "yaw_to_quaternion",
]
