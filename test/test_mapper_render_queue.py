"""The mapper under render load: snapshot renders, the bounded request queue, stale requests,
and ingestion, diagnostics and training going on while a render is in progress (issue 10,
item 4; benchmarks/bench_load.py measures the same at scale)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from ap_mapper.synthetic import BoxRoom, intrinsics, spin_poses

ROOM = BoxRoom()
W, H = 32, 24
PARAMS = dict(
    bounds_min=[-2.2, -2.2, -0.2], bounds_max=[2.2, 2.2, 2.7], num_classes=ROOM.num_classes,
    train_width=16, train_height=12, render_width=8, render_height=6, image_width=16,
    image_height=12, max_views=5, train_rays=128, train_samples=8, render_samples=8,
    hash_log2_table=12, hash_cell_size=0.2, density_hidden=16, head_hidden=8,
    max_keyframes=20, device="cpu", diagnostics_period_s=0.1, publish_period_s=0.3,
    occ_warmup_steps=4, num_threads=1, checkpoint_path="",
)


def _cfg():
    from ap_mapper.config import MapperConfig

    keep = {k: tuple(v) if isinstance(v, list) else v for k, v in PARAMS.items()}
    return MapperConfig(**keep)


def _ent(info):
    return np.concatenate(info.entropies(), axis=-1)


def test_snapshot_renders_the_model_of_its_moment_while_training_goes_on() -> None:
    from ap_mapper.information import render_information
    from ap_mapper.keyframes import Frame
    from ap_mapper.snapshot import RenderSnapshot
    from ap_mapper.trainer import Trainer

    tr = Trainer(_cfg())
    K = intrinsics(W, H, 90.0)
    for T in spin_poses([0.0, 0.0, 1.2], 4):
        f = ROOM.render(W, H, K, T)
        tr.add_frame(Frame(f.rgb, f.depth, f.semantic, K, T))
    tr.train(5)
    rng_state = __import__("torch").random.get_rng_state()
    snap = RenderSnapshot(tr)
    assert (__import__("torch").random.get_rng_state() == rng_state).all()  # RNG untouched
    poses = spin_poses([0.0, 0.0, 1.2], 3)
    K8 = intrinsics(8, 6, 90.0)
    assert snap.take() == 5
    mine = render_information(snap, poses, 8, 6, K8)
    theirs = render_information(tr, poses, 8, 6, K8)
    np.testing.assert_allclose(_ent(mine), _ent(theirs), rtol=1e-5, atol=1e-6)
    tr.train(3)  # the snapshot keeps step 5's model until taken again
    again = render_information(snap, poses, 8, 6, K8)
    np.testing.assert_array_equal(_ent(again), _ent(mine))
    assert snap.steps == 5 and snap.take() == 8
    np.testing.assert_allclose(_ent(render_information(snap, poses, 8, 6, K8)),
                               _ent(render_information(tr, poses, 8, 6, K8)),
                               rtol=1e-5, atol=1e-6)
    # Its parameters are its own (no shared storage), and need no gradients.
    for a, b in zip(snap.ensemble.parameters(), tr.ensemble.parameters(), strict=True):
        assert a.data_ptr() != b.data_ptr() and not a.requires_grad


def test_pixel_floors_from_a_snapshot_are_the_trainers() -> None:
    import dataclasses

    from ap_mapper.information import information_floors, render_information
    from ap_mapper.keyframes import Frame
    from ap_mapper.snapshot import RenderSnapshot
    from ap_mapper.trainer import Trainer

    tr = Trainer(dataclasses.replace(_cfg(), pixel_floor_quantile=0.9, floor_views=3))
    K = intrinsics(W, H, 90.0)
    for T in spin_poses([0.0, 0.0, 1.2], 4):
        f = ROOM.render(W, H, K, T)
        tr.add_frame(Frame(f.rgb, f.depth, f.semantic, K, T))
    tr.train(5)
    snap = RenderSnapshot(tr)
    snap.take()
    K8 = intrinsics(8, 6, 90.0)
    mine, theirs = information_floors(snap, 8, 6, K8), information_floors(tr, 8, 6, K8)
    np.testing.assert_allclose(mine.numpy(), theirs.numpy(), rtol=1e-5, atol=1e-6)
    poses = spin_poses([0.0, 0.0, 1.2], 3)
    plain = render_information(snap, poses, 8, 6, K8)
    floored = render_information(snap, poses, 8, 6, K8, floors=mine)
    for m in ("rgb", "depth", "semantic", "occupancy"):
        assert np.all(floored.information(m) <= plain.information(m) + 1e-6)
    assert floored.information("rgb").sum() < plain.information("rgb").sum()


def test_malloc_helpers_are_safe_to_call() -> None:
    from ap_mapper.node import malloc_trim, tune_malloc

    assert tune_malloc(0, 0) == {}  # 0 leaves glibc alone
    glibc = malloc_trim()
    if glibc:  # what the node sets at start, set again: same values
        assert tune_malloc(2, 262144) == {"arena_max": 2, "mmap_threshold": 262144}


@pytest.mark.ros
def test_requests_queue_bounded_stale_dropped_and_ingestion_goes_on_during_a_render(
    ros_ctx, monkeypatch
) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, PoseStamped
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2

    import ap_mapper.node as mapper_node
    from ap_msgs_py import topics
    from ap_msgs_py.camera import CameraModel, model_to_camera_info
    from ap_msgs_py.diagnostics import diagnostics_to_figures
    from ap_msgs_py.geometry import matrices_to_pose_array, matrix_to_pose_stamped
    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.runtime import parameters_from_dict, qos, spin_until, stamp_to_ns

    release = threading.Event()
    entered = threading.Event()
    real = mapper_node.render_information

    def slow_render(renderer, *args, **kwargs):
        assert isinstance(renderer, mapper_node.RenderSnapshot)  # never the live trainer
        entered.set()
        release.wait(30.0)
        return real(renderer, *args, **kwargs)

    monkeypatch.setattr(mapper_node, "render_information", slow_render)
    context, executor = ros_ctx
    node = mapper_node.MapperNode(context=context, parameter_overrides=parameters_from_dict(
        {**PARAMS, "render_queue_size": 2, "render_max_age_s": 2.0}))
    executor.add_node(node)
    io = rclpy.create_node("render_queue_io", context=context)
    executor.add_node(io)
    pubs = {
        "color": io.create_publisher(Image, topics.COLOR, qos("sensor")),
        "depth": io.create_publisher(Image, topics.DEPTH, qos("sensor")),
        "semantic": io.create_publisher(Image, topics.SEMANTIC, qos("sensor")),
        "pose": io.create_publisher(PoseStamped, topics.CAMERA_POSE, qos("sensor")),
    }
    info_pub = io.create_publisher(CameraInfo, topics.CAMERA_INFO, qos("latched"))
    views_pub = io.create_publisher(PoseArray, topics.RENDER_VIEWS, qos("reliable"))
    diags, replies = [], []
    io.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, qos("reliable"))
    io.create_subscription(PointCloud2, topics.RENDER_INFO, replies.append, qos("reliable"))
    K = intrinsics(W, H, 90.0)
    info_pub.publish(model_to_camera_info(CameraModel(W, H, K)))
    poses = spin_poses([0.0, 0.0, 1.2], 8)

    def publish_frame(i):
        f = ROOM.render(W, H, K, poses[i % len(poses)])
        stamp = (100 + i) * 1_000_000_000
        pubs["color"].publish(array_to_image(f.rgb, "rgb8", stamp, "camera"))
        pubs["depth"].publish(array_to_image(f.depth, "32FC1", stamp, "camera"))
        pubs["semantic"].publish(array_to_image(f.semantic, "mono16", stamp, "camera"))
        pubs["pose"].publish(matrix_to_pose_stamped(poses[i % len(poses)], stamp, "map"))
        spin_until(executor, lambda: False, 0.05)

    def request(age_s=0.0):
        stamp = node.get_clock().now().nanoseconds - int(age_s * 1e9)
        views_pub.publish(matrices_to_pose_array(poses[:3], stamp, "map"))
        return stamp

    def figures():
        for msg in reversed(diags):
            fig = diagnostics_to_figures(msg).get("ap_mapper")
            if fig:
                return fig
        return {}

    assert spin_until(executor, lambda: node.have_camera_info, 10.0)
    for i in range(3):
        publish_frame(i)
    assert spin_until(executor, lambda: node.trainer.frames == 3, 10.0)
    assert spin_until(executor, lambda: node.trainer.steps >= 2, 20.0)

    a = request()
    assert spin_until(executor, entered.is_set, 10.0)  # the render thread holds request a
    b = request(age_s=1.0)
    c = request()
    d = request()  # queue of 2: b, the oldest, gives way
    request(age_s=60.0)  # stale on arrival
    assert spin_until(executor, lambda: node.requests_received == 5, 10.0)
    assert node.dropped_by_reason["queue_full"] == 1 and node.dropped_by_reason["stale"] == 1
    assert [j.stamp_ns for j in node._queue] == [c, d] != [b, c]  # b dropped, a rendering

    # While request a renders: frames are integrated, diagnostics stay fresh, the trainer's
    # lock is free and training goes on.
    frames0, steps0, n_diag = node.trainer.frames, node.trainer.steps, len(diags)
    t0 = time.monotonic()
    for i in range(3, 8):
        publish_frame(i)
    assert spin_until(executor, lambda: node.trainer.frames == frames0 + 5, 10.0)
    assert spin_until(executor, lambda: time.monotonic() - t0 > 2.5, 5.0)  # c and d go stale
    assert len(diags) >= n_diag + 5
    fig = figures()
    assert int(fig["frames"]) == frames0 + 5
    assert fig["rendering"] == f"{a // 10**9}.{a % 10**9:09d}"
    assert int(fig["render_queue"]) == 2 and int(fig["dropped_requests_queue_full"]) == 1
    assert node.trainer.lock.acquire(timeout=2.0)
    node.trainer.lock.release()
    assert spin_until(executor, lambda: node.trainer.steps > steps0, 10.0)
    assert not replies

    release.set()
    assert spin_until(executor, lambda: len(replies) == 1, 20.0)
    assert stamp_to_ns(replies[0].header.stamp) == a
    # c and d waited past render_max_age_s: dropped when their turn came, not rendered.
    assert spin_until(executor, lambda: node.dropped_by_reason["stale"] == 3, 10.0)
    e = request()
    assert spin_until(executor, lambda: len(replies) == 2, 20.0)
    assert stamp_to_ns(replies[1].header.stamp) == e
    # The counter follows the publication: wait for it rather than race it.
    assert spin_until(executor, lambda: node.requests_answered == 2, 5.0)
    assert node.dropped_requests == 4
    assert spin_until(executor, lambda: int(figures().get("requests_answered", 0)) == 2, 5.0)
    fig = figures()
    assert int(fig["dropped_requests_stale"]) == 3 and int(fig["dropped_requests"]) == 4
    assert int(fig["snapshot_step"]) >= steps0


@pytest.mark.ros
def test_frames_are_integrated_off_the_executor_and_a_flood_is_bounded(
    ros_ctx, monkeypatch
) -> None:
    """Ingestion runs on its own thread: while it is seconds behind, the executor still
    publishes diagnostics on time, the queue stays at ingest_queue_size with the oldest
    frames dropped and counted, and a flush (what a save waits for) integrates the rest."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image

    import ap_mapper.node as mapper_node
    from ap_msgs_py import topics
    from ap_msgs_py.camera import CameraModel, model_to_camera_info
    from ap_msgs_py.diagnostics import diagnostics_to_figures
    from ap_msgs_py.geometry import matrix_to_pose_stamped
    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.runtime import parameters_from_dict, qos, spin_until

    gate = threading.Event()
    threads: list[str] = []
    real = mapper_node.observation_to_frame

    def gated(m, cam):
        threads.append(threading.current_thread().name)
        gate.wait(30.0)
        return real(m, cam)

    monkeypatch.setattr(mapper_node, "observation_to_frame", gated)
    context, executor = ros_ctx
    node = mapper_node.MapperNode(context=context, parameter_overrides=parameters_from_dict(
        {**PARAMS, "ingest_queue_size": 3, "train_enabled": False}))
    executor.add_node(node)
    io = rclpy.create_node("ingest_flood_io", context=context)
    executor.add_node(io)
    pubs = {k: io.create_publisher(Image, t, qos("sensor")) for k, t in (
        ("color", topics.COLOR), ("depth", topics.DEPTH), ("semantic", topics.SEMANTIC))}
    pose_pub = io.create_publisher(PoseStamped, topics.CAMERA_POSE, qos("sensor"))
    info_pub = io.create_publisher(CameraInfo, topics.CAMERA_INFO, qos("latched"))
    diags: list[float] = []
    figs: list[dict] = []

    def on_diag(msg):
        fig = diagnostics_to_figures(msg).get("ap_mapper")
        if fig:
            diags.append(time.monotonic())
            figs.append(fig)

    io.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos("reliable"))
    K = intrinsics(W, H, 90.0)
    info_pub.publish(model_to_camera_info(CameraModel(W, H, K)))
    assert spin_until(executor, lambda: node.have_camera_info, 10.0)
    poses = spin_poses([0.0, 0.0, 1.2], 8)
    n = 8
    for i in range(n):
        f = ROOM.render(W, H, K, poses[i])
        stamp = (100 + i) * 1_000_000_000
        pubs["color"].publish(array_to_image(f.rgb, "rgb8", stamp, "camera"))
        pubs["depth"].publish(array_to_image(f.depth, "32FC1", stamp, "camera"))
        pubs["semantic"].publish(array_to_image(f.semantic, "mono16", stamp, "camera"))
        pose_pub.publish(matrix_to_pose_stamped(poses[i], stamp, "map"))
        if i == 0:  # the ingestion thread takes the first frame and is held there
            assert spin_until(executor, lambda: len(threads) == 1, 10.0)
        spin_until(executor, lambda: False, 0.05)
    # One frame held by the gated ingestion thread, 3 queued, the 4 oldest of the rest gone.
    assert spin_until(executor, lambda: node.sync.matched == n, 10.0)
    assert spin_until(executor, lambda: node.frames_overflow == n - 1 - 3, 5.0)
    assert len(node._ingest_queue) == 3 and node.trainer.frames == 0
    t0 = len(diags)
    spin_until(executor, lambda: False, 2.0)  # ingestion blocked all along
    assert len(diags) - t0 >= 6  # period 0.1 s: the executor is not waiting for ingestion
    assert int(figs[-1]["frames_overflow"]) == 4 and int(figs[-1]["ingest_queue"]) == 3
    assert int(figs[-1]["dropped"]) == 4
    assert set(threads) == {"ap_mapper_ingest"}
    gate.set()
    assert node.flush_ingest(10.0)  # what a save waits for
    assert node.trainer.frames == 1 + 3 and len(node._ingest_queue) == 0
    # the frames kept are the first (taken before the flood) and the 3 newest
    assert list(node.trainer.frame_stamps // 10**9) == [100, 105, 106, 107]
