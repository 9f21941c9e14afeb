"""Fuzz targets: every parser of untrusted input, driven by a byte string.

Each target takes ``bytes`` and feeds a parser with what they decode to: message fields a
publisher can send (``ap_msgs_py``), scene files (PLY header and body, info_semantic.json,
OBJ, GLB), MCAP bags (``launch_scripts.bag_reader.read_bag``), trajectories flown by the
simulator, render requests to the mapper and checkpoints. The parser may succeed or raise
its package's own error (:data:`ALLOWED`); anything else propagates and is a failure.

The same targets are driven by hypothesis (``test/test_fuzz_parsers.py``, ``make test``) and
by atheris, coverage-guided (``benchmarks/bench_fuzz.py``). Targets that parse whole files
(``bag``, ``glb``, ``checkpoint``) take the file's bytes; their :func:`seed` gives a valid
file to start mutating from. The others decode their input with :class:`Draw`.
"""

from __future__ import annotations

import atexit
import functools
import io
import json
import math
import shutil
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ap_mapper.errors import MapperError
from ap_msgs_py.errors import MsgError
from ap_sim.errors import SimError

_TMP = Path(tempfile.mkdtemp(prefix="ap_fuzz_"))
atexit.register(shutil.rmtree, _TMP, True)


class Draw:
    """Reads typed values off a byte string; past its end every value reads as zero."""

    def __init__(self, data: bytes) -> None:
        self.data = bytes(data)
        self.pos = 0

    def take(self, n: int) -> bytes:
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out.ljust(n, b"\0")

    def u8(self) -> int:
        return self.take(1)[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def below(self, n: int) -> int:
        return self.u8() % n if n <= 256 else self.u32() % n

    def choice(self, seq):
        return seq[self.below(len(seq))]

    def size(self, small: int = 8, limit: int = 2**32 - 1) -> int:
        """A count or dimension: mostly small, sometimes a boundary or a huge value."""
        k = self.u8()
        if k < 200:
            return k % (small + 1)
        if k < 230:
            return min(limit, self.u32())
        return self.choice([0, 1, 2, 3, 255, 256, 65535, 2**31 - 1, 2**31, limit, limit - 1,
                            10**6, 10**9])

    def double(self) -> float:
        k = self.u8()
        if k < 120:
            return float(self.u8() - 128) / 16.0
        if k < 200:
            return struct.unpack("<d", self.take(8))[0]
        return self.choice([0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e300,
                            -1e300, 5e-324, 1e-300, 3.4e38, 1e20])

    def float32(self) -> float:
        v = self.double()
        return float(np.float32(v)) if math.isfinite(v) and abs(v) < 3.4e38 else v

    def blob(self, limit: int = 512) -> bytes:
        return self.take(self.below(limit + 1))

    def text(self, limit: int = 16, words: tuple[str, ...] = ()) -> str:
        if words and self.u8() < 160:
            return self.choice(words)
        return self.blob(limit).decode("latin-1")


# ------------------------------------------------------------------------ ap_msgs_py
def _header(d: Draw, msg) -> None:
    msg.header.stamp.sec = d.u32() - 2**31
    msg.header.stamp.nanosec = d.u32()
    msg.header.frame_id = d.text(8, ("map", ""))


def msgs_image(data: bytes) -> None:
    from sensor_msgs.msg import Image

    from ap_msgs_py.image import ENCODINGS, image_to_array

    d = Draw(data)
    msg = Image()
    _header(d, msg)
    msg.encoding = d.text(12, (*ENCODINGS, "RGB8", "rgba8", "32FC3", "8UC3"))
    msg.height, msg.width, msg.step = d.size(), d.size(), d.size(32)
    msg.is_bigendian = d.u8() % 3
    msg.data = d.blob(768)
    try:
        arr = image_to_array(msg)
    except MsgError:
        return
    enc = ENCODINGS[msg.encoding]
    want = (msg.height, msg.width) + ((3,) if enc.channels == 3 else ())
    assert arr.shape == want and arr.dtype == enc.dtype, (arr.shape, arr.dtype, want)


def msgs_camera_info(data: bytes) -> None:
    from sensor_msgs.msg import CameraInfo

    from ap_msgs_py.camera import camera_info_to_model

    d = Draw(data)
    msg = CameraInfo()
    _header(d, msg)
    msg.width, msg.height = d.size(), d.size()
    msg.k = [d.double() for _ in range(9)]
    msg.d = [d.double() if d.u8() < 128 else 0.0 for _ in range(d.below(9))]
    msg.distortion_model = d.text(12, ("plumb_bob", ""))
    try:
        model = camera_info_to_model(msg)
    except MsgError:
        return
    assert np.isfinite(model.K).all() and model.width > 0 and model.height > 0


def msgs_point_cloud(data: bytes) -> None:
    from sensor_msgs.msg import PointCloud2, PointField

    from ap_msgs_py.point_cloud import cloud_to_array

    d = Draw(data)
    msg = PointCloud2()
    _header(d, msg)
    fields = []
    for _ in range(d.below(5)):
        fields.append(PointField(
            name=d.text(6, ("x", "y", "z", "class_id", "")), offset=d.size(16),
            datatype=d.u8() % 11, count=d.size(3)))
    msg.fields = fields
    msg.height, msg.width = d.size(4), d.size(8)
    msg.point_step, msg.row_step = d.size(24), d.size(96)
    msg.is_bigendian = bool(d.u8() & 1)
    msg.is_dense = bool(d.u8() & 1)
    msg.data = d.blob(768)
    try:
        arr = cloud_to_array(msg)
    except MsgError:
        return
    assert arr.dtype.itemsize == msg.point_step
    assert arr.shape == ((msg.width,) if msg.height == 1 else (msg.height, msg.width))


def msgs_occupancy(data: bytes) -> None:
    from nav_msgs.msg import OccupancyGrid

    from ap_msgs_py.occupancy import occupancy_to_grid

    d = Draw(data)
    msg = OccupancyGrid()
    _header(d, msg)
    info = msg.info
    info.height, info.width = d.size(), d.size()
    info.resolution = d.float32()
    p, q = info.origin.position, info.origin.orientation
    p.x, p.y, p.z = d.double(), d.double(), d.double()
    q.x, q.y, q.z, q.w = (d.double() if d.u8() < 64 else v for v in (0.0, 0.0, 0.0, 1.0))
    msg.data = [v - 256 if v > 127 else v for v in d.blob(256)]
    try:
        grid = occupancy_to_grid(msg)
    except MsgError:
        return
    assert grid.shape == (info.height, info.width)
    assert np.isfinite(grid.origin).all() and grid.resolution > 0
    assert abs(abs(q.w) - 1.0) <= 1e-9, "a rotated (or NaN) grid orientation was accepted"


def _pose(d: Draw, pose) -> None:
    p, q = pose.position, pose.orientation
    p.x, p.y, p.z = d.double(), d.double(), d.double()
    q.x, q.y, q.z, q.w = d.double(), d.double(), d.double(), d.double()


def _check_rotation(t: np.ndarray) -> None:
    r = t[..., :3, :3]
    assert np.isfinite(t).all()
    assert np.allclose(np.swapaxes(r, -1, -2) @ r, np.eye(3), atol=1e-6), r


def msgs_geometry(data: bytes) -> None:
    from geometry_msgs.msg import Pose, PoseArray, PoseStamped
    from nav_msgs.msg import Odometry, Path

    from ap_msgs_py.geometry import (
        odometry_to_state,
        pose_array_to_matrices,
        pose_stamped_to_matrix,
        pose_to_matrix,
        quaternion_to_matrix,
    )
    from ap_msgs_py.trajectory import path_to_matrices

    d = Draw(data)
    kind = d.u8() % 5
    try:
        if kind == 0:
            pose = Pose()
            _pose(d, pose)
            t = pose_to_matrix(pose)
            q = pose.orientation
            qv = np.array([q.x, q.y, q.z, q.w])
            # The rotation of q is that of q / |q| (any finite non-zero q, however large).
            ref = quaternion_to_matrix(qv / np.abs(qv).max())
            assert np.allclose(t[:3, :3], ref, atol=1e-9), (qv, t[:3, :3], ref)
        elif kind == 1:
            msg = PoseStamped()
            _header(d, msg)
            _pose(d, msg.pose)
            t = pose_stamped_to_matrix(msg)
        elif kind == 2:
            msg = PoseArray(poses=[Pose() for _ in range(d.below(6))])
            for p in msg.poses:
                _pose(d, p)
            t = pose_array_to_matrices(msg)
            assert t.shape == (len(msg.poses), 4, 4)
        elif kind == 3:
            msg = Path(poses=[PoseStamped() for _ in range(d.below(6))])
            for p in msg.poses:
                _pose(d, p.pose)
            t = path_to_matrices(msg)
        else:
            msg = Odometry()
            _pose(d, msg.pose.pose)
            tw = msg.twist.twist
            for v in (tw.linear, tw.angular):
                v.x, v.y, v.z = d.double(), d.double(), d.double()
            s = odometry_to_state(msg)
            assert all(np.isfinite(a).all() for a in s), s
            return
    except MsgError:
        return
    _check_rotation(t)


def msgs_trajectory(data: bytes) -> None:
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from ap_msgs_py.trajectory import trajectory_to_states

    msg = _trajectory_msg(Draw(data), MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint,
                          Transform, Twist)
    try:
        s = trajectory_to_states(msg)
    except MsgError:
        return
    assert len(s) == len(msg.points)
    assert all(np.isfinite(getattr(s, k)).all() for k in ("t", "position", "velocity", "yaw"))


def _trajectory_msg(d: Draw, Traj, Point, Transform, Twist):
    msg = Traj()
    _header(d, msg)
    msg.joint_names = [d.text(10, ("base_link",)) for _ in range(d.choice([1, 1, 1, 0, 2]))]
    points = []
    t = 0.0
    for _ in range(d.below(12)):
        pt = Point()
        tr = Transform()
        v = tr.translation
        v.x, v.y, v.z = (1.0 + d.double() / 8, 1.0 + d.double() / 8, 1.2 + d.double() / 8)
        r = tr.rotation
        r.x, r.y, r.z, r.w = (d.double() if d.u8() < 32 else x for x in (0.0, 0.0, 0.0, 1.0))
        pt.transforms = [tr] * d.choice([1, 1, 1, 1, 0, 2])
        tw = Twist()
        tw.linear.x, tw.linear.y, tw.linear.z = d.double(), d.double(), d.double()
        tw.angular.z = d.double()
        pt.velocities = [tw] * d.choice([1, 1, 0, 2])
        pt.accelerations = [Twist()] * d.choice([1, 0])
        k = d.u8()
        t = t + 0.5 if k < 200 else d.double()
        if math.isfinite(t) and 0 <= t < 2**31:
            pt.time_from_start.sec = int(t)
            pt.time_from_start.nanosec = int((t % 1) * 1e9)
        else:
            pt.time_from_start.sec = d.u32() - 2**31
            pt.time_from_start.nanosec = d.u32()
        points.append(pt)
    msg.points = points
    return msg


def msgs_diagnostics_status(data: bytes) -> None:
    from action_msgs.msg import GoalStatus
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from ap_msgs_py.diagnostics import diagnostics_to_figures, status_level
    from ap_msgs_py.status import goal_status_to_id

    d = Draw(data)
    arr = DiagnosticArray()
    for _ in range(d.below(4)):
        st = DiagnosticStatus(level=bytes([d.u8()]), name=d.text(8, ("ap_mapper", "")),
                              message=d.text(8))
        st.values = [KeyValue(key=d.text(6, ("steps", "")), value=d.text(8, ("1", "nan")))
                     for _ in range(d.below(4))]
        arr.status.append(st)
    try:
        figs = diagnostics_to_figures(arr)
        for name in figs:
            status_level(arr, name)
    except MsgError:
        pass
    gs = GoalStatus(status=d.u8() % 10 - 1)
    gs.goal_info.goal_id.uuid = list(d.take(16))
    gs.goal_info.stamp.sec = d.u32() - 2**31
    gs.goal_info.stamp.nanosec = d.u32()
    try:
        goal_status_to_id(gs)
    except MsgError:
        pass


# ------------------------------------------------------------------------ ap_sim scenes
_PLY_TYPE_NAMES = ("char", "uchar", "short", "ushort", "int", "uint", "float", "double",
                   "int8", "uint8", "int32", "float32", "float64", "long", "")


def _ply_bytes(d: Draw) -> bytes:
    """A PLY file: a header built from the draw (counts up to 10^12) and a fuzzed body."""
    fmt = d.choice(["ascii", "binary_little_endian", "binary_big_endian", "binary", ""])
    lines = ["ply", f"format {fmt} 1.0"]
    elements = []
    for _ in range(d.below(4)):
        name = d.choice(["vertex", "face", "vertex", "face", "edge", ""])
        count = d.choice([d.size(6), d.size(6), 10**12, -1, 2**63, "x", "1.5"])
        lines.append(f"element {name} {count}".rstrip())
        props = []
        for _ in range(d.below(5)):
            if d.u8() < 180:
                pname = d.choice(["x", "y", "z", "red", "green", "blue", "object_id", "x"])
                lines.append(f"property {d.choice(_PLY_TYPE_NAMES)} {pname}")
                props.append(("s", pname))
            else:
                pname = d.choice(["vertex_indices", "vertex_index", "object_id"])
                lines.append(f"property list {d.choice(_PLY_TYPE_NAMES)} "
                             f"{d.choice(_PLY_TYPE_NAMES)} {pname}")
                props.append(("l", pname))
        elements.append((count, props))
    if d.u8() < 20:
        lines.append(d.text(24))
    header = ("\n".join(lines) + ("\nend_header\n" if d.u8() < 245 else "\nend_header")).encode()
    if fmt == "ascii":
        rows = []
        for count, props in elements:
            n = count if isinstance(count, int) and 0 <= count < 16 else d.below(4)
            for _ in range(n):
                row = []
                for kind, _name in props:
                    if kind == "l":
                        k = d.choice([3, 3, 4, 0, 2, -1, 10**6])
                        row.append(str(k))
                        row.extend(str(d.below(8)) for _ in range(min(max(k, 0), 6)))
                    else:
                        row.append(d.choice(["0", "1", "0.5", "-1", "300", "nan", "inf", "1e40",
                                             "x", str(d.below(6))]))
                rows.append(" ".join(row))
        body = ("\n".join(rows) + "\n").encode()
    else:
        body = d.blob(600)
    return header + body


def _write(name: str, content: bytes) -> Path:
    path = _TMP / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content)
    return path


def sim_ply(data: bytes) -> None:
    from ap_sim.loaders import load_replica, read_ply

    d = Draw(data)
    raw = _ply_bytes(d) if d.u8() < 230 else d.blob(600)
    path = _write("ply/mesh_semantic.ply", raw)
    _write("ply/info_semantic.json", json.dumps(
        {"objects": [{"id": i, "class_id": i % 3, "class_name": "c"} for i in range(8)],
         "classes": [{"id": 1, "name": "chair"}]}).encode())
    try:
        elements = read_ply(path)
    except SimError:
        return
    for el in elements.values():
        for col in el.data.values():
            assert len(col) == el.count
    try:
        scene = load_replica(path.parent)
    except SimError:
        return
    assert len(scene.faces) > 0


def _json_value(d: Draw, depth: int = 0):
    k = d.u8() % (9 if depth < 4 else 6)
    if k == 0:
        return d.choice([0, 1, -1, 2**63, 10**12, -(10**12), 7])
    if k == 1:
        return d.choice([0.5, math.nan, math.inf, 1e300, -0.0])
    if k == 2:
        return d.text(6, ("chair", "", "1", "x"))
    if k == 3:
        return d.choice([None, True, False])
    if k == 4:
        return d.size(3)
    if k == 5:
        return d.below(4)
    if k == 6:
        return [_json_value(d, depth + 1) for _ in range(d.below(4))]
    keys = ("id", "class_id", "class_name", "name", "objects", "classes")
    return {d.choice(keys): _json_value(d, depth + 1) for _ in range(d.below(5))}


_TRIANGLE_PLY = (
    b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
    b"property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
    b"property int object_id\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2 1\n3 0 1 3 2\n"
)


def sim_info_semantic(data: bytes) -> None:
    from ap_sim.loaders import load_replica

    d = Draw(data)
    _write("info/mesh_semantic.ply", _TRIANGLE_PLY)
    k = d.u8()
    if k < 150:
        info = {"objects": [{key: _json_value(d) for key in ("id", "class_id", "class_name")
                             if d.u8() < 230} for _ in range(d.below(4))],
                "classes": [{key: _json_value(d) for key in ("id", "name") if d.u8() < 230}
                            for _ in range(d.below(3))]}
        text = json.dumps(info)
    elif k < 200:
        text = json.dumps(_json_value(d))
    elif k < 230:
        text = "[" * d.choice([10, 1000, 100_000]) + "]" * d.below(3)
    else:
        text = d.blob(200).decode("latin-1")
    _write("info/info_semantic.json", text.encode("utf-8", "surrogatepass"))
    if d.u8() < 40:
        _write("info/rooms.json", json.dumps(_json_value(d)).encode())
    else:
        (_TMP / "info/rooms.json").unlink(missing_ok=True)
    try:
        scene = load_replica(_TMP / "info")
    except SimError:
        return
    assert scene.class_names[0] == "none"
    assert all(0 <= o.class_id < len(scene.class_names) for o in scene.objects)


def sim_obj(data: bytes) -> None:
    from ap_sim.loaders import load_mesh

    d = Draw(data)
    lines = []
    for _ in range(d.below(24)):
        k = d.u8() % 10
        if k < 4:
            lines.append("v " + " ".join(d.choice(["0", "1", "-1", "0.5", "nan", "inf", "1e39",
                                                    "x", "2"]) for _ in range(d.choice([3, 3, 2,
                                                                                       4, 6]))))
        elif k < 7:
            idx = [d.choice(["1", "2", "3", "4", "-1", "0", "99", "1/1", "2//1", "a",
                             "2147483648"]) for _ in range(d.choice([3, 3, 4, 2, 5]))]
            lines.append("f " + " ".join(idx))
        elif k == 7:
            lines.append(f"{d.choice(['o', 'g', 'usemtl', 'mtllib', 's'])} "
                         f"{d.text(8, ('Chair.001', 'table_2', '', '../x.mtl'))}")
        elif k == 8:
            lines.append(f"{d.choice(['vt', 'vn'])} {d.double()} {d.double()} {d.double()}")
        else:
            lines.append(d.blob(20).decode("latin-1"))
    path = _write("obj/scene.obj", "\n".join(lines).encode("latin-1"))
    try:
        scene = load_mesh(path)
    except SimError:
        return
    assert np.isfinite(scene.vertices).all()


@functools.cache
def _glb_seed() -> bytes:
    import trimesh

    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    b.apply_translation((2.0, 0.0, 0.0))
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="Chair.001", geom_name="chair")
    scene.add_geometry(b, node_name="table_2", geom_name="table")
    return scene.export(file_type="glb")


def sim_glb(data: bytes) -> None:
    from ap_sim.loaders import load_mesh

    path = _write("glb/scene.glb", data)
    try:
        scene = load_mesh(path)
    except SimError:
        return
    assert np.isfinite(scene.vertices).all() and len(scene.faces) > 0


@functools.cache
def _scene():
    from ap_sim.generator import ApartmentConfig, generate_apartment

    return generate_apartment(0, ApartmentConfig(width=6.0, depth=6.0))


def sim_trajectory(data: bytes) -> None:
    """Trajectory validation and flight in the simulator, from arrays or from a message."""
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from ap_msgs_py.trajectory import trajectory_to_states
    from ap_sim.flight import FlightConfig, plan_flight

    d = Draw(data)
    scene = _scene()
    if d.u8() < 128:
        msg = _trajectory_msg(d, MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint,
                              Transform, Twist)
        try:
            states = trajectory_to_states(msg)
        except MsgError:
            return
    else:
        n = d.below(8)

        def arr(*shape):
            shape = tuple(s + (d.u8() < 10) for s in shape)
            return np.array([d.double() for _ in range(int(np.prod(shape)))]).reshape(shape)

        t = np.cumsum(np.abs(arr(n))) if d.u8() < 200 else arr(n)
        pos = arr(n, 3) / 16 if d.u8() < 40 else (np.array(
            [d.u8() - 128 for _ in range(3 * n)], dtype=np.float64).reshape(n, 3) / 256)
        if pos.shape[-1:] == (3,):
            pos = pos + np.asarray(scene.bounds).mean(axis=0)
        states = SimpleNamespace(t=t, position=pos, velocity=arr(n, 3), acceleration=arr(n, 3),
                                 yaw=arr(n), yaw_rate=arr(n))
        if d.u8() < 8:
            del states.yaw
    start = None if d.u8() < 128 else np.asarray(scene.bounds).mean(axis=0)
    try:
        plan = plan_flight(states, scene, FlightConfig(), start_position=start)
    except SimError:
        return
    assert len(plan.frames) >= 1 if hasattr(plan, "frames") else True


# ------------------------------------------------------------------------ bags
@functools.cache
def _bag_seed() -> bytes:
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    from launch_scripts.recorder import BagRecorder

    out = _TMP / "bag_seed"
    bag = BagRecorder(out)
    bag.add_topic("/camera/color/image_raw", "sensor_msgs/msg/Image")
    bag.add_topic("/camera/pose", "geometry_msgs/msg/PoseStamped")
    for i in range(3):
        img = Image(height=2, width=2, encoding="rgb8", step=6, data=bytes([i] * 12))
        img.header.stamp.sec = 1000 + i
        pose = PoseStamped()
        pose.header.stamp.sec = 1000 + i
        pose.pose.orientation.w = 1.0
        bag.put("/camera/color/image_raw", 10**9 + i, serialize_message(img))
        bag.put("/camera/pose", 10**9 + i + 1, serialize_message(pose))
    bag.close()
    return next(out.glob("*.mcap")).read_bytes()


def bag(data: bytes) -> None:
    """An MCAP file's bytes, read as a bag (the file itself, as ``replay`` may be given)."""
    from launch_scripts.bag_reader import BagReadError, bag_topics, read_bag

    path = _write("bag/fuzz.mcap", data)
    try:
        topics = bag_topics(path)
        msgs = list(read_bag(path))
    except BagReadError:
        return
    assert sum(t.count for t in topics) == len(msgs)


# ------------------------------------------------------------------------ mapper
@functools.cache
def _trainer():
    from ap_mapper.config import MapperConfig
    from ap_mapper.trainer import Trainer

    cfg = MapperConfig(
        bounds_min=(-2.0, -2.0, -0.2), bounds_max=(2.0, 2.0, 2.5), num_classes=4,
        train_width=8, train_height=6, train_rays=64, train_samples=8, render_samples=8,
        hash_log2_table=10, hash_cell_size=0.3, density_hidden=16, head_hidden=8,
        member_widths=(16, 16), max_keyframes=4, device="cpu", view_batch=4, min_step=0.1,
        render_width=8, render_height=6,
    )
    return Trainer(cfg)


def mapper_render_request(data: bytes) -> None:
    """What ``ap_mapper``'s node does with a /mapper/render/views PoseArray (its try block)."""
    from geometry_msgs.msg import Pose, PoseArray

    from ap_mapper.information import render_information
    from ap_msgs_py.geometry import pose_array_to_matrices

    d = Draw(data)
    trainer = _trainer()
    msg = PoseArray(poses=[Pose() for _ in range(1 + d.below(4))])
    for p in msg.poses:
        _pose(d, p)
        if d.u8() < 160:  # mostly valid orientations, so the render itself is reached
            p.orientation.x = p.orientation.y = p.orientation.z = 0.0
            p.orientation.w = 1.0
    w, h = 8, 6
    f = d.choice([4.0, 4.0, 1e-3, 1e6])
    K = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    try:
        T = pose_array_to_matrices(msg)
        info = render_information(trainer, T, w, h, K)
    except (MapperError, MsgError):
        return
    for name in ("total", "rgb", "depth", "semantic"):
        v = np.asarray(getattr(info, name, np.zeros(len(T))))
        assert v.shape == (len(T),), (name, v.shape)


@functools.cache
def _checkpoint_seed() -> bytes:
    from ap_mapper.checkpoint import save_checkpoint

    path = save_checkpoint(_trainer(), _TMP / "ckpt_seed/checkpoint.pt")
    return path.read_bytes()


def checkpoint(data: bytes) -> None:
    """A checkpoint file's bytes, loaded as the mapper does (``load_checkpoint``)."""
    from ap_mapper.checkpoint import load_checkpoint

    path = _write("ckpt/checkpoint.pt", data)
    try:
        load_checkpoint(path, device="cpu")
    except MapperError:
        return


def checkpoint_state(data: bytes) -> None:
    """A structurally valid torch file whose contents are fuzzed (types, keys, shapes)."""
    import torch


    d = Draw(data)
    state = torch.load(io.BytesIO(_checkpoint_seed()), weights_only=True)

    def junk():
        return d.choice([None, 0, -1, 2**40, "x", [], {}, [1, 2], {"a": 1}, 1.5, math.nan,
                         torch.zeros(2), torch.zeros(0), torch.ones(3, 3, dtype=torch.int64)])

    paths = [("format",), ("config",), ("ensemble",), ("optimizer",), ("counters",),
             ("counters", "steps"), ("observed",), ("keyframes",), ("keyframes", "rgb"),
             ("keyframes", "count"), ("keyframes", "K"), ("config", "num_classes"),
             ("config", "member_widths"), ("config", "bounds_min"), ("config", "device")]
    for _ in range(1 + d.below(3)):
        keys = d.choice(paths)
        parent = state
        for key in keys[:-1]:
            parent = parent.get(key) if isinstance(parent, dict) else None
        if not isinstance(parent, dict):
            continue
        if d.u8() < 40:
            parent.pop(keys[-1], None)
        else:
            parent[keys[-1]] = junk()
    buf = io.BytesIO()
    torch.save(state, buf)
    checkpoint(buf.getvalue())


TARGETS: dict[str, Callable[[bytes], None]] = {
    "msgs_image": msgs_image,
    "msgs_camera_info": msgs_camera_info,
    "msgs_point_cloud": msgs_point_cloud,
    "msgs_occupancy": msgs_occupancy,
    "msgs_geometry": msgs_geometry,
    "msgs_trajectory": msgs_trajectory,
    "msgs_diagnostics_status": msgs_diagnostics_status,
    "sim_ply": sim_ply,
    "sim_info_semantic": sim_info_semantic,
    "sim_obj": sim_obj,
    "sim_glb": sim_glb,
    "sim_trajectory": sim_trajectory,
    "bag": bag,
    "mapper_render_request": mapper_render_request,
    "checkpoint": checkpoint,
    "checkpoint_state": checkpoint_state,
}
"""Target name -> target."""

SEEDS: dict[str, Callable[[], bytes]] = {
    "sim_glb": _glb_seed,
    "bag": _bag_seed,
    "checkpoint": _checkpoint_seed,
}
"""Targets that take a whole file: a valid file to mutate from."""

ALLOWED = {
    "msgs": (MsgError,),
    "sim": (SimError, MsgError),
    "mapper": (MapperError, MsgError),
}
"""The errors each package's parsers may raise (the targets catch exactly these)."""


def mutate(seed: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (position, operation, byte) edits to a seed: 0 set, 1 insert, 2 delete, 3 cut."""
    b = bytearray(seed)
    for pos, op, val in edits:
        if not b:
            break
        i = pos % len(b)
        if op == 0:
            b[i] = val
        elif op == 1:
            b[i:i] = bytes([val])
        elif op == 2:
            del b[i]
        else:
            del b[i:]
    return bytes(b)
