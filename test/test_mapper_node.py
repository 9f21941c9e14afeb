"""In-process tests of the ap_mapper node: frames in, training, render replies, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ap_mapper.synthetic import BoxRoom, intrinsics, look_pose, spin_poses

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOM = BoxRoom()
W, H = 32, 24
PARAMS = dict(
    bounds_min=[-2.2, -2.2, -0.2], bounds_max=[2.2, 2.2, 2.7], num_classes=ROOM.num_classes,
    train_width=16, train_height=12, render_width=8, render_height=6, image_width=16,
    image_height=12, max_views=5, train_rays=256, train_samples=8, render_samples=8,
    hash_log2_table=12, hash_cell_size=0.2, density_hidden=16, head_hidden=8,
    max_keyframes=10, device="cpu", diagnostics_period_s=0.2, publish_period_s=0.3,
    occ_warmup_steps=8, num_threads=1,
    render_max_age_s=0.0,  # the requests below carry made-up stamps (1970), not stale ones
)


def _figures(msgs):
    from ap_msgs_py.diagnostics import diagnostics_to_figures

    for msg in reversed(msgs):
        fig = diagnostics_to_figures(msg).get("ap_mapper")
        if fig:
            return fig
    return None


def test_node_trains_answers_and_drops_bad_input(ros_ctx, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, PoseStamped
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2
    from std_srvs.srv import Trigger

    from ap_mapper.node import INFO_DTYPE, MapperNode
    from ap_msgs_py import topics
    from ap_msgs_py.camera import CameraModel, model_to_camera_info
    from ap_msgs_py.geometry import matrices_to_pose_array, matrix_to_pose_stamped
    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.point_cloud import cloud_to_array
    from ap_msgs_py.runtime import parameters_from_dict, qos, spin_until

    context, executor = ros_ctx
    ckpt = tmp_path / "ckpt.pt"
    node = MapperNode(context=context, parameter_overrides=parameters_from_dict(
        {**PARAMS, "checkpoint_path": str(ckpt)}))
    executor.add_node(node)
    io = __import__("rclpy").create_node("mapper_test_io", context=context)
    executor.add_node(io)
    pubs = {
        "color": io.create_publisher(Image, topics.COLOR, qos("sensor")),
        "depth": io.create_publisher(Image, topics.DEPTH, qos("sensor")),
        "semantic": io.create_publisher(Image, topics.SEMANTIC, qos("sensor")),
        "pose": io.create_publisher(PoseStamped, topics.CAMERA_POSE, qos("sensor")),
    }
    info_pub = io.create_publisher(CameraInfo, topics.CAMERA_INFO, qos("latched"))
    views_pub = io.create_publisher(PoseArray, topics.RENDER_VIEWS, qos("reliable"))
    image_req = io.create_publisher(PoseStamped, topics.RENDER_IMAGE_REQUEST, qos("reliable"))
    diags, replies, grids, images = [], [], [], []
    io.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, qos("reliable"))
    io.create_subscription(PointCloud2, topics.RENDER_INFO, replies.append, qos("reliable"))
    io.create_subscription(OccupancyGrid, topics.OCCUPANCY, grids.append, qos("latched"))
    io.create_subscription(Image, topics.RENDER_IMAGE_UNCERTAINTY, images.append,
                           qos("reliable"))
    save = io.create_client(Trigger, topics.SAVE_CHECKPOINT)
    K = intrinsics(W, H, 90.0)
    model = CameraModel(W, H, K)

    def publish(i, T, frame=None, skip=()):
        f = frame or ROOM.render(W, H, K, T)
        stamp = (100 + i) * 1_000_000_000
        msgs = {
            "color": array_to_image(f.rgb, "rgb8", stamp, "camera"),
            "depth": array_to_image(f.depth, "32FC1", stamp, "camera"),
            "semantic": array_to_image(f.semantic, "mono16", stamp, "camera"),
        }
        if np.all(np.isfinite(T)):
            msgs["pose"] = matrix_to_pose_stamped(T, stamp, "map")
        else:
            msgs["pose"] = matrix_to_pose_stamped(np.eye(4), stamp, "map")
            msgs["pose"].pose.position.x = math.nan
        for k, m in msgs.items():
            if k not in skip:
                pubs[k].publish(m)
        spin_until(executor, lambda: False, 0.1)  # deliver before the next (keep-last 10)

    poses = spin_poses([0.0, 0.0, 1.2], 4)
    # Frames that come before the first camera info are held, not dropped.
    for i in (0, 1):
        publish(i, poses[i])
    assert node.trainer.frames == 0 and not node.have_camera_info and node.dropped == 0
    info_pub.publish(model_to_camera_info(model))
    assert spin_until(executor, lambda: node.have_camera_info, 10.0)
    for i in (2, 3):
        publish(i, poses[i])
    assert spin_until(executor, lambda: node.trainer.frames == 4, 10.0)
    assert node.dropped == 0

    def steps():
        fig = _figures(diags)
        return int(fig["train_steps"]) if fig else -1

    assert spin_until(executor, lambda: steps() >= 3, 30.0), _figures(diags)
    first = steps()
    assert spin_until(executor, lambda: steps() > first, 20.0)  # keeps training
    fig = _figures(diags)
    assert int(fig["frames"]) == 4 and int(fig["keyframes"]) == 4 and fig["device"] == "cpu"

    # render request: same stamp, one point per pose, finite entropies
    req = matrices_to_pose_array(np.stack([poses[0], look_pose([0.3, 0.2, 1.0], 0.5),
                                           poses[2]]), 777_000_000_123, "map")
    views_pub.publish(req)
    assert spin_until(executor, lambda: len(replies) == 1, 30.0)
    reply = replies[0]
    assert (reply.header.stamp.sec, reply.header.stamp.nanosec) == (777, 123)
    arr = cloud_to_array(reply)
    assert arr.shape == (3,) and set(INFO_DTYPE.names) <= set(arr.dtype.names)
    assert np.allclose(arr["x"], [0.0, 0.3, 0.0])
    for name in INFO_DTYPE.names[3:]:
        assert np.all(np.isfinite(arr[name])), name

    image_req.publish(matrix_to_pose_stamped(poses[1], 5, "map"))
    assert spin_until(executor, lambda: len(images) == 1, 30.0)
    assert (images[0].width, images[0].height) == (16, 12)
    assert spin_until(executor, lambda: len(grids) > 0, 10.0)
    assert grids[-1].info.resolution == pytest.approx(0.2)
    values = set(grids[-1].data)
    assert -1 in values and values - {-1}  # unobserved cells unknown, observed ones known

    # bad inputs: each is dropped and counted, the node keeps going
    base = node.dropped
    publish(10, poses[0], frame=ROOM.render(W // 2, H // 2, intrinsics(W // 2, H // 2), poses[0]))
    publish(11, np.full((4, 4), np.nan), frame=ROOM.render(W, H, K, poses[0]))
    publish(12, poses[1], skip=("semantic",))  # unpaired: never completes
    for i in range(13, 13 + 11):  # push the incomplete stamp out of the sync queue
        publish(i, poses[i % 4])
    assert spin_until(executor, lambda: node.dropped >= base + 3, 20.0), node.dropped
    assert spin_until(executor, lambda: node.trainer.frames == 4 + 11, 20.0)
    base_req = node.dropped_requests
    empty = PoseArray()
    empty.header.stamp.sec = 1
    views_pub.publish(empty)
    views_pub.publish(matrices_to_pose_array(np.stack([poses[0]] * 6), 2, "map"))  # > max
    nan_req = matrices_to_pose_array(poses[:2], 3, "map")
    nan_req.poses[1].position.y = math.nan
    views_pub.publish(nan_req)
    assert spin_until(executor, lambda: node.dropped_requests == base_req + 3, 20.0)
    views_pub.publish(matrices_to_pose_array(poses[:2], 4, "map"))
    assert spin_until(executor, lambda: len(replies) == 2, 30.0)  # still answering
    assert replies[1].width * replies[1].height == 2
    assert spin_until(executor, lambda: int(_figures(diags)["dropped"]) >= base + 3, 10.0)

    # checkpoint service
    assert save.wait_for_service(timeout_sec=5.0)
    fut = save.call_async(Trigger.Request())
    assert spin_until(executor, fut.done, 30.0)
    assert fut.result().success, fut.result().message
    assert ckpt.exists()
