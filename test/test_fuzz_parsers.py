"""Property-based fuzzing of every parser of untrusted input, and the crashing inputs found.

Each target of ``fuzz_targets`` may only succeed or raise its package's own error; hypothesis
drives it with a modest number of examples here (``benchmarks/bench_fuzz.py`` runs atheris,
coverage-guided, for longer). Every input that ever crashed a parser is kept under
``test/data/fuzz/`` (written by ``test/data/fuzz/make_regressions.py``) and replayed below.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import fuzz_targets as ft
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ap_mapper.errors import MapperError
from ap_msgs_py.errors import MsgError
from ap_sim.errors import SimError

DATA = Path(__file__).parent / "data" / "fuzz"

FAST = settings(max_examples=60, deadline=2000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=12, deadline=20000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])

BYTES_TARGETS = ["msgs_image", "msgs_camera_info", "msgs_point_cloud", "msgs_occupancy",
                 "msgs_geometry", "msgs_trajectory", "msgs_diagnostics_status", "sim_ply",
                 "sim_info_semantic", "sim_obj", "sim_trajectory"]


@pytest.mark.parametrize("name", BYTES_TARGETS)
def test_target_raises_only_its_package_errors(name):
    target = ft.TARGETS[name]

    @FAST
    @given(st.binary(max_size=400))
    def run(data):
        target(data)

    run()


@pytest.mark.parametrize(
    "name", ["sim_glb", "bag", pytest.param("checkpoint", marks=pytest.mark.slow)]  # torch: slow
)
def test_mutated_files_raise_only_package_errors(name):
    target, seed = ft.TARGETS[name], ft.SEEDS[name]()
    edit = st.tuples(st.integers(0, 2**30), st.integers(0, 3), st.integers(0, 255))

    @(SLOW if name == "checkpoint" else FAST)
    @given(st.lists(edit, min_size=1, max_size=4))
    def run(edits):
        target(ft.mutate(seed, edits))

    target(seed)  # the seed itself loads
    run()


def test_checkpoint_with_fuzzed_contents_is_refused_cleanly():
    @SLOW
    @given(st.binary(min_size=1, max_size=24))
    def run(data):
        ft.checkpoint_state(data)

    run()


def test_render_requests_raise_only_package_errors():
    @SLOW
    @given(st.binary(max_size=200))
    def run(data):
        ft.mapper_render_request(data)

    run()


# ------------------------------------------------------------------------ properties
ENC = st.sampled_from([("rgb8", np.uint8, 3), ("mono8", np.uint8, 1), ("mono16", np.uint16, 1),
                       ("32FC1", np.float32, 1)])


@FAST
@given(ENC, st.integers(0, 5), st.integers(0, 5), st.integers(0, 7), st.booleans(),
       st.randoms(use_true_random=False))
def test_image_round_trip_any_padding_and_byte_order(enc, h, w, pad, big, rnd):
    from ap_msgs_py.image import array_to_image, image_to_array

    name, dtype, ch = enc
    shape = (h, w, 3) if ch == 3 else (h, w)
    raw = bytes(rnd.getrandbits(8) for _ in range(int(np.prod(shape)) * np.dtype(dtype).itemsize))
    a = np.frombuffer(raw, dtype=dtype).reshape(shape)
    bpp = ch * np.dtype(dtype).itemsize
    msg = array_to_image(a, name, step=w * bpp + pad, bigendian=big)
    b = image_to_array(msg)
    assert b.dtype == a.dtype and b.shape == a.shape
    assert b.tobytes() == a.tobytes()  # bit-exact, NaN payloads included


@FAST
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
       st.binary(max_size=64))
def test_image_huge_dims_are_refused_without_allocating(h, w, step, data):
    from sensor_msgs.msg import Image

    from ap_msgs_py.image import image_to_array

    msg = Image(height=h, width=w, step=step, encoding="32FC1", data=data)
    try:
        arr = image_to_array(msg)
    except MsgError:
        return
    assert arr.nbytes <= len(data)  # what is returned was in the message


FINITE = st.floats(-1e6, 1e6, allow_nan=False)


@FAST
@given(st.tuples(FINITE, FINITE, FINITE, FINITE), st.floats(1e-3, 1e300))
def test_quaternion_rotation_does_not_depend_on_its_scale(q, scale):
    from ap_msgs_py.geometry import quaternion_to_matrix

    q = np.array(q)
    if np.linalg.norm(q) < 1e-3:
        return
    r = quaternion_to_matrix(q)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) > 0
    try:
        r2 = quaternion_to_matrix(q * scale)
    except MsgError:  # q * scale below the zero-quaternion threshold, or overflowing to inf
        assert np.linalg.norm(q * scale) < 1e-9 or not np.isfinite(q * scale).all()
        return
    assert np.allclose(r, r2, atol=1e-9)


def _ply_binary(vertices, faces, object_id, order="<"):
    head = (f"ply\nformat binary_{'little' if order == '<' else 'big'}_endian 1.0\n"
            f"element vertex {len(vertices)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\n"
            "property list uchar int vertex_indices\nproperty int object_id\nend_header\n")
    body = np.asarray(vertices, order + "f4").tobytes()
    for f, o in zip(faces, object_id, strict=True):
        body += bytes([len(f)]) + np.asarray(f, order + "i4").tobytes()
        body += np.asarray([o], order + "i4").tobytes()
    return head.encode() + body


@FAST
@given(st.integers(3, 8), st.data(), st.sampled_from("<>"))
def test_ply_binary_round_trip(n, data, order):
    from ap_sim.loaders import read_ply

    v = np.array(data.draw(st.lists(st.tuples(FINITE, FINITE, FINITE), min_size=n,
                                    max_size=n)), np.float32)
    faces = data.draw(st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=5),
                               min_size=1, max_size=6))
    oid = data.draw(st.lists(st.integers(0, 50), min_size=len(faces), max_size=len(faces)))
    path = ft._write("prop/mesh.ply", _ply_binary(v, faces, oid, order))
    ply = read_ply(path)
    assert np.array_equal(ply["vertex"].data["x"], v[:, 0])
    got = [list(np.asarray(f)) for f in ply["face"].data["vertex_indices"]]
    assert got == faces
    assert list(ply["face"].data["object_id"]) == oid


@FAST
@given(st.sampled_from(["vertex", "face"]), st.integers(10**6, 10**15),
       st.binary(max_size=64), st.sampled_from(["float x", "list uchar int vertex_indices"]))
def test_ply_header_claiming_huge_counts_is_refused_before_allocating(el, count, body, prop):
    from ap_sim.loaders import read_ply

    path = ft._write("prop/huge.ply", (f"ply\nformat binary_little_endian 1.0\nelement {el} "
                                       f"{count}\nproperty {prop}\nend_header\n").encode() + body)
    t0 = time.perf_counter()
    with pytest.raises(SimError, match="claims|truncated"):
        read_ply(path)
    assert time.perf_counter() - t0 < 0.5


def test_ply_header_claiming_1e12_vertices_is_refused_with_a_clear_message():
    from ap_sim.loaders import read_ply

    path = ft._write("prop/1e12.ply", b"ply\nformat ascii 1.0\nelement vertex 1000000000000\n"
                                      b"property float x\nend_header\n0\n1\n")
    with pytest.raises(SimError, match="claims 1000000000000 rows but the body has 4 bytes"):
        read_ply(path)


# ------------------------------------------------------------------------ regressions
def _replica_dir(tmp_path: Path, info: bytes | None = None, rooms: bytes | None = None):
    d = tmp_path / "scene"
    d.mkdir()
    (d / "mesh_semantic.ply").write_bytes(ft._TRIANGLE_PLY)
    (d / "info_semantic.json").write_bytes(
        info or b'{"objects": [{"id": 1, "class_id": 1, "class_name": "chair"}]}')
    if rooms is not None:
        (d / "rooms.json").write_bytes(rooms)
    return d


def _files(sub: str) -> list[Path]:
    return sorted((DATA / sub).iterdir())


@pytest.mark.parametrize("path", _files("ply"), ids=lambda p: p.name)
def test_regression_ply(path, tmp_path):
    from ap_sim.loaders import load_replica

    d = _replica_dir(tmp_path)
    shutil.copy(path, d / "mesh_semantic.ply")
    t0 = time.perf_counter()
    with pytest.raises(SimError, match="mesh_semantic.ply"):
        load_replica(d)
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.parametrize("path", _files("info_semantic"), ids=lambda p: p.name)
def test_regression_info_semantic(path, tmp_path):
    from ap_sim.loaders import load_replica

    d = _replica_dir(tmp_path, info=path.read_bytes())
    t0 = time.perf_counter()
    with pytest.raises(SimError, match="semantic info .* is malformed"):
        load_replica(d)
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.parametrize("path", _files("rooms"), ids=lambda p: p.name)
def test_regression_rooms(path, tmp_path):
    from ap_sim.loaders import load_replica

    d = _replica_dir(tmp_path, rooms=path.read_bytes())
    with pytest.raises(SimError, match="rooms file .* is malformed"):
        load_replica(d)


def test_regression_glb_face_index_out_of_range():
    from ap_sim.loaders import load_mesh

    with pytest.raises(SimError, match="face indices outside its 3 vertices"):
        load_mesh(DATA / "glb" / "face_index_out_of_range.glb")


def test_regression_bag_chunk_claiming_2pow40_bytes():
    from launch_scripts.bag_reader import BagReadError, bag_topics, read_bag

    path = DATA / "bag" / "chunk_length_2pow40.mcap"
    for read in (bag_topics, lambda p: list(read_bag(p))):
        with pytest.raises(BagReadError, match="damaged at byte offset") as info:
            read(path)
        assert info.value.offset is not None and info.value.offset > 8


def test_zstd_chunk_is_decompressed_only_to_its_declared_size():
    from backports import zstd

    from launch_scripts.mcap_check import MAX_CHUNK_BYTES, _zstd_decompress

    bomb = zstd.compress(bytes(4 * 2**20))  # 4 MiB of zeros in a few hundred bytes
    assert len(bomb) < 2000
    assert len(_zstd_decompress(bomb, 4 * 2**20)) == 4 * 2**20
    with pytest.raises(ValueError, match="its header declares 1000"):
        _zstd_decompress(bomb, 1000)
    with pytest.raises(ValueError, match="at most"):
        _zstd_decompress(bomb, MAX_CHUNK_BYTES + 1)


@pytest.mark.parametrize("path", _files("trajectory"), ids=lambda p: p.name)
def test_regression_trajectory(path):
    from ap_sim.flight import FlightConfig, plan_flight

    spec = json.loads(path.read_text())
    scene = ft._scene()
    c = np.asarray(scene.bounds).mean(axis=0)
    states = SimpleNamespace(t=np.array(spec["t"]), position=np.array([c, c]),
                             velocity=np.array(spec["velocity"]), acceleration=np.zeros((2, 3)),
                             yaw=np.zeros(2), yaw_rate=np.zeros(2))
    with pytest.raises(SimError, match="at most 400000"):
        plan_flight(states, scene, FlightConfig())


def test_regression_trajectory_message_lasting_2pow31_s():
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from ap_msgs_py.trajectory import trajectory_to_states
    from ap_sim.flight import plan_flight

    scene = ft._scene()
    c = np.asarray(scene.bounds).mean(axis=0)
    msg = MultiDOFJointTrajectory(joint_names=["base_link"])
    for sec in (0, 2**31 - 1):
        pt = MultiDOFJointTrajectoryPoint()
        pt.transforms = [_transform(c)]
        pt.time_from_start.sec = sec
        msg.points.append(pt)
    with pytest.raises(SimError, match="camera frames"):
        plan_flight(trajectory_to_states(msg), scene)


def _transform(c):
    from geometry_msgs.msg import Transform

    tr = Transform()
    tr.translation.x, tr.translation.y, tr.translation.z = (float(v) for v in c)
    tr.rotation.w = 1.0
    return tr


def test_regression_msgs():
    from geometry_msgs.msg import Pose
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField

    from ap_msgs_py.geometry import pose_to_matrix
    from ap_msgs_py.occupancy import occupancy_to_grid
    from ap_msgs_py.point_cloud import cloud_to_array

    for name in ("cloud_count_2pow31", "cloud_offset_2pow31"):
        spec = json.loads((DATA / "msgs" / f"{name}.json").read_text())
        msg = PointCloud2(fields=[PointField(**f) for f in spec["fields"]],
                          point_step=spec["point_step"])
        with pytest.raises(MsgError, match="a layout numpy can represent"):
            cloud_to_array(msg)
    spec = json.loads((DATA / "msgs" / "pose_quaternion_1e300.json").read_text())
    pose = Pose()
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = spec[
        "orientation"]
    # (1e300, 0, 0, 1) is a half turn about x; its norm overflowed and it read as the identity
    assert np.allclose(pose_to_matrix(pose)[:3, :3], np.diag([1.0, -1.0, -1.0]))
    spec = json.loads((DATA / "msgs" / "grid_orientation_nan.json").read_text())
    msg = OccupancyGrid()
    msg.info.resolution = 0.1
    o = msg.info.origin.orientation
    o.x, o.y, o.z, o.w = spec["orientation"]
    assert math.isnan(o.w)
    with pytest.raises(MsgError, match="orientation"):
        occupancy_to_grid(msg)


@pytest.mark.parametrize("path", _files("checkpoint"), ids=lambda p: p.name)
def test_regression_checkpoint(path):
    from ap_mapper.checkpoint import load_checkpoint

    with pytest.raises(MapperError, match=f"checkpoint '{path}'"):
        load_checkpoint(path, device="cpu")


# ------------------------------------------------------------------------ security
class _WritesMarker:
    """Unpickling this calls ``open(marker, 'w')``: the code a crafted checkpoint would run."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_crafted_pickle_checkpoint_is_refused_and_runs_nothing(tmp_path):
    import torch

    from ap_mapper.checkpoint import load_checkpoint, restore_checkpoint

    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": 2, "config": {}, "payload": _WritesMarker(str(marker))}, path)
    assert not marker.exists()
    # torch.load without weights_only would run it (shown on a copy, then removed):
    torch.load(path, weights_only=False)
    assert marker.exists()
    marker.unlink()
    for load in (lambda: load_checkpoint(path, device="cpu"),
                 lambda: restore_checkpoint(ft._trainer(), path)):
        with pytest.raises(MapperError, match="refused: it holds objects other than tensors"):
            load()
        assert not marker.exists()


def test_nothing_in_the_project_unpickles_or_uses_a_shell():
    root = Path(__file__).parent.parent
    sources = [p for d in ("src", "launch_scripts", "benchmarks") for p in
               (root / d).rglob("*.py")]
    assert len(sources) > 40
    for p in sources:
        text = p.read_text()
        assert "shell=True" not in text, p
        assert "import pickle" not in text or p.name == "checkpoint.py", p
        assert "pickle.load" not in text and "allow_pickle=True" not in text, p
        for line in text.splitlines():
            if "torch.load(" in line and not line.lstrip().startswith(("#", '"', "'")):
                assert "weights_only=True" in line, (p, line)


def test_scene_and_bag_files_are_opened_read_only(tmp_path, monkeypatch):
    import builtins
    import io as _io

    from ap_sim.loaders import load_replica
    from launch_scripts.bag_reader import read_bag

    modes = []
    real_open, real_io_open = builtins.open, _io.open

    def spy(file, mode="r", *a, **k):
        modes.append((str(file), mode))
        return real_open(file, mode, *a, **k)

    d = _replica_dir(tmp_path)
    bag = ft._write("ro/bag.mcap", ft._bag_seed())
    os.chmod(bag, 0o444)
    for p in (d / "mesh_semantic.ply", d / "info_semantic.json"):
        os.chmod(p, 0o444)
    monkeypatch.setattr(builtins, "open", spy)
    monkeypatch.setattr(_io, "open", lambda *a, **k: spy(*a, **k))
    load_replica(d)
    assert len(list(read_bag(bag))) == 6
    monkeypatch.setattr(builtins, "open", real_open)
    monkeypatch.setattr(_io, "open", real_io_open)
    ours = [(f, m) for f, m in modes if f.startswith((str(d), str(bag)))]
    assert ours and all(set(m) <= set("rb") for _, m in ours), ours


FOUND = sorted((DATA / "found").glob("*.bin"))


@pytest.mark.parametrize("path", FOUND, ids=lambda p: p.name)
def test_regression_found_by_bench_fuzz(path):
    """Inputs that crashed a target under benchmarks/bench_fuzz.py (atheris), replayed."""
    name = path.name.rsplit("-", 1)[0]
    t0 = time.perf_counter()
    ft.TARGETS[name](path.read_bytes())  # raises if a parser lets a foreign error out
    assert time.perf_counter() - t0 < 10.0
