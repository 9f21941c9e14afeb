"""The TF tree of the quadrotor, and ``tf2_msgs/msg/TFMessage`` as CDR bytes (no rclpy).

Frames (REP 103 / REP 105)::

    map                       z-up world, metres (every map, path, cloud and marker is in it)
     └─ base_link             the body: x forward, y left, z up (pose of /sim/odometry)
         └─ camera_link       the camera mount: x along the optical axis, z up; with the
             │                gimbal (default) it is levelled, so base_link -> camera_link
             │                undoes the body's roll and pitch (yaw only in map)
             └─ camera_optical_frame   z forward, x right, y down (REP 103 optical
                                       convention); frame_id of the images and CameraInfo

``camera_link -> camera_optical_frame`` is the fixed rotation :data:`R_LINK_OPTICAL`.
``map -> camera_optical_frame`` is the pose published on ``/camera/pose``.

``tf2_msgs`` is not among the PyPI ROS wheels, so no node publishes ``/tf`` on the graph.
Instead the transforms are derived from ``/sim/odometry`` and ``/camera/pose`` by whoever
needs them: the recorder writes ``/tf`` into the bag and the Foxglove bridge offers a ``/tf``
channel, both as ``tf2_msgs/msg/TFMessage`` serialized here with the rosbags typestore
(which knows the type). :class:`TfFromPoses` does that derivation from raw CDR bytes.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from ap_msgs_py.errors import MsgError, fail
from ap_msgs_py.geometry import matrix_to_quaternion, quaternion_to_matrix

__all__ = [
    "BASE_FRAME",
    "CAMERA_LINK_FRAME",
    "CAMERA_OPTICAL_FRAME",
    "MAP_FRAME",
    "R_LINK_OPTICAL",
    "TF_TOPIC",
    "TF_TYPE",
    "FrameTransform",
    "TfFromPoses",
    "camera_frame_transforms",
    "pose_from_cdr",
    "tf_message_from_cdr",
    "tf_message_to_cdr",
]

MAP_FRAME = "map"
"""The world frame: z up, metres."""
BASE_FRAME = "base_link"
"""The body frame (x forward, y left, z up); child frame of /sim/odometry."""
CAMERA_LINK_FRAME = "camera_link"
"""The camera mount frame (x along the optical axis, z up)."""
CAMERA_OPTICAL_FRAME = "camera_optical_frame"
"""The optical frame (z forward, x right, y down); frame_id of images and CameraInfo."""
TF_TOPIC = "/tf"
"""Topic of the derived transforms (in the bag and on the Foxglove bridge)."""
TF_TYPE = "tf2_msgs/msg/TFMessage"
"""Message type on :data:`TF_TOPIC`."""

R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""(3, 3) rotation optical -> camera_link: the optical z axis is camera_link's x axis."""

_ODOMETRY = "nav_msgs/msg/Odometry"
_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


class FrameTransform(NamedTuple):
    """One edge of the TF tree: the pose of ``child`` in ``parent`` at ``stamp_ns``."""

    parent: str
    """Parent frame id."""
    child: str
    """Child frame id."""
    stamp_ns: int
    """Time of validity, nanoseconds (the stamp of the pose it came from)."""
    matrix: npt.NDArray[np.float64]
    """(4, 4) T_parent_child (maps child coordinates into the parent)."""


def _check_transform(m: npt.ArrayLike, field: str) -> npt.NDArray[np.float64]:
    t = np.asarray(m, dtype=np.float64)
    if t.shape != (4, 4):
        raise fail(field, "a (4, 4) rigid transform", t.shape)
    if not np.all(np.isfinite(t)):
        raise fail(field, "finite values", "NaN or inf", quote=False)
    return t


def camera_frame_transforms(
    T_map_base: npt.ArrayLike, T_map_optical: npt.ArrayLike, stamp_ns: int
) -> list[FrameTransform]:
    """The three edges ``map -> base_link -> camera_link -> camera_optical_frame``.

    Args:
        T_map_base: (4, 4) body pose in map (from /sim/odometry).
        T_map_optical: (4, 4) optical-frame pose in map (from /camera/pose).
        stamp_ns: stamp of the transforms, nanoseconds.

    Returns:
        ``[map->base_link, base_link->camera_link, camera_link->camera_optical_frame]``.

    Raises:
        MsgError: a pose is not a finite (4, 4) matrix.
    """
    base = _check_transform(T_map_base, "T_map_base")
    optical = _check_transform(T_map_optical, "T_map_optical")
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = R_LINK_OPTICAL
    T_map_link = optical @ np.linalg.inv(T_link_optical)
    T_base_link = np.linalg.inv(base) @ T_map_link
    s = int(stamp_ns)
    return [
        FrameTransform(MAP_FRAME, BASE_FRAME, s, base),
        FrameTransform(BASE_FRAME, CAMERA_LINK_FRAME, s, T_base_link),
        FrameTransform(CAMERA_LINK_FRAME, CAMERA_OPTICAL_FRAME, s, T_link_optical),
    ]


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _stamp(ns: int) -> Any:
    t = _typestore().types["builtin_interfaces/msg/Time"]
    return t(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def tf_message_to_cdr(transforms: list[FrameTransform]) -> bytes:
    """Serialize transforms as one ``tf2_msgs/msg/TFMessage`` (CDR, little endian).

    Raises:
        MsgError: a transform's matrix is not a finite rigid (4, 4) transform.
    """
    ts = _typestore()
    T = ts.types
    items = []
    for i, tr in enumerate(transforms):
        m = _check_transform(tr.matrix, f"transforms[{i}].matrix")
        q = matrix_to_quaternion(m)
        x, y, z = (float(v) for v in m[:3, 3])
        items.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](stamp=_stamp(tr.stamp_ns), frame_id=tr.parent),
                child_frame_id=tr.child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                    rotation=T["geometry_msgs/msg/Quaternion"](
                        x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
                    ),
                ),
            )
        )
    return bytes(ts.serialize_cdr(T[TF_TYPE](transforms=items), TF_TYPE))


def _deserialize(data: bytes, msgtype: str) -> Any:
    try:
        return _typestore().deserialize_cdr(bytes(data), msgtype)
    except Exception as err:  # rosbags raises several types on truncated/garbage input
        raise MsgError(f"{msgtype}: cannot decode {len(data)} CDR bytes: {err}") from err


def _matrix(position: Any, orientation: Any, field: str) -> npt.NDArray[np.float64]:
    q = np.array([orientation.x, orientation.y, orientation.z, orientation.w], dtype=np.float64)
    p = np.array([position.x, position.y, position.z], dtype=np.float64)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise fail(field, "a finite pose", "NaN or inf", quote=False)
    m = np.eye(4)
    m[:3, :3] = quaternion_to_matrix(q)
    m[:3, 3] = p
    return m


def tf_message_from_cdr(data: bytes) -> list[FrameTransform]:
    """Decode a CDR ``tf2_msgs/msg/TFMessage`` into transforms (the pair of the above).

    Raises:
        MsgError: the bytes are not a TFMessage, or a transform is not finite.
    """
    msg = _deserialize(data, TF_TYPE)
    out = []
    for i, t in enumerate(msg.transforms):
        tr = t.transform
        out.append(
            FrameTransform(
                t.header.frame_id,
                t.child_frame_id,
                int(t.header.stamp.sec) * 1_000_000_000 + int(t.header.stamp.nanosec),
                _matrix(tr.translation, tr.rotation, f"TFMessage.transforms[{i}]"),
            )
        )
    return out


def pose_from_cdr(data: bytes, msgtype: str) -> tuple[int, str, npt.NDArray[np.float64]]:
    """Stamp, frame id and (4, 4) pose of a CDR ``Odometry`` or ``PoseStamped``.

    Returns:
        ``(stamp_ns, frame_id, T_frame_child)``.

    Raises:
        MsgError: another type, undecodable bytes, or a non-finite / zero-norm pose.
    """
    if msgtype not in (_ODOMETRY, _POSE_STAMPED):
        raise fail("msgtype", f"{_ODOMETRY!r} or {_POSE_STAMPED!r}", msgtype)
    msg = _deserialize(data, msgtype)
    pose = msg.pose.pose if msgtype == _ODOMETRY else msg.pose
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return stamp, msg.header.frame_id, _matrix(pose.position, pose.orientation, msgtype)


class TfFromPoses:
    """Derives the TF tree from the raw ``/sim/odometry`` and ``/camera/pose`` streams.

    Feed every message with :meth:`feed`. The sim publishes, per frame, a camera pose and an
    odometry message with the same stamp (and odometry alone on idle ticks); subscribers may
    see the two in either order. Every odometry message yields ``map -> base_link``; the two
    camera edges are added only for a matching pair (same stamp), whichever arrives second,
    so a TF message never mixes the body of one frame with the camera of another. Bad
    messages raise :class:`MsgError` and leave the state unchanged; the caller counts and
    drops them.
    """

    def __init__(self, odometry_topic: str = "/sim/odometry",
                 camera_pose_topic: str = "/camera/pose") -> None:
        """Track the given topics (the graph's names by default)."""
        self.topics = {odometry_topic: _ODOMETRY, camera_pose_topic: _POSE_STAMPED}
        """Topic -> message type of the inputs."""
        self._odometry_topic = odometry_topic
        self._odometry: tuple[int, npt.NDArray[np.float64]] | None = None
        self._camera: tuple[int, npt.NDArray[np.float64]] | None = None

    def feed(self, topic: str, data: bytes) -> bytes | None:
        """Take one raw message; return a serialized TFMessage to publish, or None.

        Raises:
            MsgError: the message cannot be decoded, is not in ``map``, or is not finite.
        """
        msgtype = self.topics.get(topic)
        if msgtype is None:
            raise fail("topic", f"one of {sorted(self.topics)}", topic)
        stamp, frame, T = pose_from_cdr(data, msgtype)
        if frame not in (MAP_FRAME, ""):
            raise fail(f"{topic} header.frame_id", repr(MAP_FRAME), frame)
        if topic == self._odometry_topic:
            self._odometry = (stamp, T)
            if self._camera is None or self._camera[0] != stamp:
                return tf_message_to_cdr([FrameTransform(MAP_FRAME, BASE_FRAME, stamp, T)])
        else:
            self._camera = (stamp, T)
            if self._odometry is None or self._odometry[0] != stamp:
                return None
        return tf_message_to_cdr(
            camera_frame_transforms(self._odometry[1], self._camera[1], stamp))
