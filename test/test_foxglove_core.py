"""Pure parts of the Foxglove bridge and the TF tree: no rclpy, no server, no spinning."""

from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from ap_msgs_py.errors import MsgError
from ap_msgs_py.frames import (
    R_LINK_OPTICAL,
    TfFromPoses,
    camera_frame_transforms,
    pose_from_cdr,
    tf_message_from_cdr,
    tf_message_to_cdr,
)
from ap_sim.flight import camera_poses, flat_attitude
from ap_sim.ground_truth import R_BODY_CAM
from launch_scripts.bridge_core import (
    BridgeError,
    LatestSlots,
    TopicFilter,
    channel_spec,
    ros2msg_schema,
)

TS = get_typestore(Stores.ROS2_JAZZY)


def _pose_matrix(yaw: float, pitch: float, p: tuple[float, float, float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("ZY", [yaw, pitch]).as_matrix()
    m[:3, 3] = p
    return m


def _odometry_cdr(T: np.ndarray, stamp_ns: int, frame: str = "map") -> bytes:
    from scipy.spatial.transform import Rotation

    t = TS.types
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame,
    )
    zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = t["nav_msgs/msg/Odometry"](
        header=header, child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36)),
    )
    return bytes(TS.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def _pose_cdr(T: np.ndarray, stamp_ns: int) -> bytes:
    odom = TS.deserialize_cdr(_odometry_cdr(T, stamp_ns), "nav_msgs/msg/Odometry")
    msg = TS.types["geometry_msgs/msg/PoseStamped"](header=odom.header, pose=odom.pose.pose)
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


# ---------------------------------------------------------------- TF


def test_optical_rotation_matches_the_simulators_camera_mount() -> None:
    np.testing.assert_array_equal(R_LINK_OPTICAL, R_BODY_CAM)
    # Optical z (forward) is camera_link x; optical x (right) is -y; optical y (down) is -z.
    np.testing.assert_array_equal(R_LINK_OPTICAL @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_array_equal(R_LINK_OPTICAL @ [1, 0, 0], [0, -1, 0])
    np.testing.assert_array_equal(R_LINK_OPTICAL @ [0, 1, 0], [0, 0, -1])


@pytest.mark.parametrize("gimbal", [True, False])
def test_chain_composes_to_the_camera_pose_of_a_tilted_body(gimbal: bool) -> None:
    accel = np.array([[1.5, -0.7, 0.3]])  # accelerating: the body rolls and pitches
    yaw = np.array([0.8])
    R_body = flat_attitude(accel, yaw)
    p = np.array([[1.0, 2.0, 1.5]])
    T_map_opt = camera_poses(p, R_body, yaw, gimbal=gimbal)[0]
    T_map_base = np.eye(4)
    T_map_base[:3, :3], T_map_base[:3, 3] = R_body[0], p[0]
    edges = camera_frame_transforms(T_map_base, T_map_opt, 123)
    assert [(e.parent, e.child) for e in edges] == [
        ("map", "base_link"), ("base_link", "camera_link"),
        ("camera_link", "camera_optical_frame")]
    np.testing.assert_allclose(edges[0].matrix @ edges[1].matrix @ edges[2].matrix, T_map_opt,
                               atol=1e-12)
    link = edges[0].matrix @ edges[1].matrix
    if gimbal:  # levelled: camera_link's z is map's z
        np.testing.assert_allclose(link[:3, 2], [0, 0, 1], atol=1e-12)
    else:  # rigid: camera_link is base_link
        np.testing.assert_allclose(edges[1].matrix, np.eye(4), atol=1e-12)
    assert all(e.stamp_ns == 123 for e in edges)


def test_tf_message_round_trips_through_cdr() -> None:
    edges = camera_frame_transforms(_pose_matrix(0.3, 0.1, (1, 2, 3)),
                                    _pose_matrix(-1.0, 0.0, (1, 2, 3.2)), 5_000_000_123)
    data = tf_message_to_cdr(edges)
    msg = TS.deserialize_cdr(data, "tf2_msgs/msg/TFMessage")
    assert [t.child_frame_id for t in msg.transforms] == [
        "base_link", "camera_link", "camera_optical_frame"]
    stamp = msg.transforms[0].header.stamp
    assert (stamp.sec, stamp.nanosec) == (5, 123)
    back = tf_message_from_cdr(data)
    for a, b in zip(edges, back, strict=True):
        assert (a.parent, a.child, a.stamp_ns) == (b.parent, b.child, b.stamp_ns)
        np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-12)


def test_non_finite_poses_and_garbage_bytes_are_msg_errors() -> None:
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(MsgError, match="T_map_base"):
        camera_frame_transforms(bad, np.eye(4), 0)
    with pytest.raises(MsgError, match="cannot decode"):
        tf_message_from_cdr(b"\x00\x01\x00\x00\xff")
    with pytest.raises(MsgError, match="cannot decode"):
        pose_from_cdr(b"\x00\x01", "nav_msgs/msg/Odometry")
    with pytest.raises(MsgError, match="msgtype"):
        pose_from_cdr(b"", "sensor_msgs/msg/Image")


def test_tracker_emits_base_only_until_a_camera_pose_then_the_full_chain() -> None:
    tf = TfFromPoses()
    T_base = _pose_matrix(0.5, 0.0, (1, 1, 1.5))
    first = tf_message_from_cdr(tf.feed("/sim/odometry", _odometry_cdr(T_base, 10)))
    assert [(e.parent, e.child) for e in first] == [("map", "base_link")]
    T_opt = T_base.copy()
    T_opt[:3, :3] = T_base[:3, :3] @ R_LINK_OPTICAL
    assert tf.feed("/camera/pose", _pose_cdr(T_opt, 20)) is None
    full = tf_message_from_cdr(tf.feed("/sim/odometry", _odometry_cdr(T_base, 20)))
    assert [e.child for e in full] == ["base_link", "camera_link", "camera_optical_frame"]
    assert all(e.stamp_ns == 20 for e in full)
    np.testing.assert_allclose(full[1].matrix, np.eye(4), atol=1e-9)
    # Bad input raises (the caller counts and drops it) and leaves the state as it was.
    with pytest.raises(MsgError):
        tf.feed("/sim/odometry", b"garbage")
    with pytest.raises(MsgError, match="frame_id"):
        tf.feed("/sim/odometry", _odometry_cdr(T_base, 30, frame="odom"))
    with pytest.raises(MsgError, match="topic"):
        tf.feed("/other", b"")
    # Idle tick (odometry alone): the body only; the camera edges stay those of the last frame.
    idle = tf_message_from_cdr(tf.feed("/sim/odometry", _odometry_cdr(T_base, 40)))
    assert [e.child for e in idle] == ["base_link"]
    # Odometry first, then its camera pose: the pair completes on the camera pose.
    T_base2 = _pose_matrix(1.0, 0.2, (2, 1, 1.5))
    T_opt2 = T_base2.copy()
    T_opt2[:3, :3] = _pose_matrix(1.0, 0.0, (0, 0, 0))[:3, :3] @ R_LINK_OPTICAL
    assert len(tf_message_from_cdr(tf.feed("/sim/odometry", _odometry_cdr(T_base2, 50)))) == 1
    pair = tf_message_from_cdr(tf.feed("/camera/pose", _pose_cdr(T_opt2, 50)))
    assert [e.stamp_ns for e in pair] == [50, 50, 50]
    np.testing.assert_allclose(pair[0].matrix @ pair[1].matrix @ pair[2].matrix, T_opt2,
                               atol=1e-9)
    # A camera pose of another stamp never pairs with this body.
    assert tf.feed("/camera/pose", _pose_cdr(T_opt, 60)) is None
    assert len(tf_message_from_cdr(tf.feed("/sim/odometry", _odometry_cdr(T_base2, 70)))) == 1


# ---------------------------------------------------------------- channels


def test_channel_spec_has_ros2msg_schema_with_dependencies_and_cdr() -> None:
    spec = channel_spec("/camera/color/image_raw", "sensor_msgs/msg/Image")
    assert spec.schema_name == "sensor_msgs/msg/Image"
    assert (spec.schema_encoding, spec.message_encoding) == ("ros2msg", "cdr")
    text = spec.schema.decode()
    assert text.startswith("std_msgs/Header header\n")
    assert "uint8[] data" in text and "MSG: builtin_interfaces/Time" in text
    tf = ros2msg_schema("tf2_msgs/msg/TFMessage").decode()
    assert tf.startswith("geometry_msgs/TransformStamped[] transforms")


@pytest.mark.parametrize(
    ("topic", "msgtype", "match"),
    [("/x", "nope/msg/Missing", "unknown"), ("/x", "sensor_msgs/Image", "pkg/msg/Name"),
     ("relative", "sensor_msgs/msg/Image", "fully qualified")],
)
def test_channel_spec_rejects_bad_input(topic: str, msgtype: str, match: str) -> None:
    with pytest.raises(BridgeError, match=match):
        channel_spec(topic, msgtype)


def test_topic_filter_globs_and_reports_unmatched_patterns() -> None:
    f = TopicFilter(["/camera/*", "/nothing/here"])
    assert f.matches("/camera/color/image_raw") and not f.matches("/mapper/occupancy")
    assert f.unmatched() == ["/nothing/here"]
    assert TopicFilter().matches("/anything") and TopicFilter().unmatched() == []
    with pytest.raises(BridgeError, match="must be a topic name"):
        TopicFilter(["camera"])


# ---------------------------------------------------------------- buffer


def test_latest_slots_newest_wins_and_counts_drops() -> None:
    s = LatestSlots()
    assert s.put("/img", b"1", 1) and not s.put("/img", b"2", 2) and not s.put("/img", b"3", 3)
    assert s.put("/tf", b"a", 4)
    out = s.take(timeout_s=0.0)
    assert [(p.key, p.data, p.log_time_ns) for p in out] == [("/img", b"3", 3), ("/tf", b"a", 4)]
    assert s.dropped == {"/img": 2} and s.total_dropped() == 2 and s.accepted["/img"] == 3
    assert s.take(timeout_s=0.01) == []
    s.put("/img", b"4", 5)
    s.discard(["/img"])
    assert s.take(timeout_s=0.0) == []
    s.close()
    assert not s.put("/img", b"5", 6) and s.take(timeout_s=None) == []


def test_latest_slots_bound_memory_under_a_fast_producer_and_wake_the_consumer() -> None:
    s = LatestSlots()
    got: list[bytes] = []
    done = threading.Event()

    def consume() -> None:
        while not done.is_set():
            got.extend(p.data for p in s.take(timeout_s=0.5))

    t = threading.Thread(target=consume)
    t.start()
    for i in range(20000):
        s.put("/img", str(i).encode(), i)
    done.set()
    s.close()
    t.join(timeout=5)
    got.extend(p.data for p in s.take(timeout_s=0.0))
    assert not t.is_alive()
    assert len(got) + s.total_dropped() == 20000
    assert got[-1] == b"19999"  # the newest always arrives
    assert [int(x) for x in got] == sorted(int(x) for x in got)


def test_pure_bridge_modules_import_no_rclpy_or_foxglove() -> None:
    code = (
        "import sys, launch_scripts.bridge_core, ap_msgs_py.frames; "
        "print(sorted(m for m in ('rclpy', 'foxglove') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


# ---------------------------------------------------------------- layouts


def _walk(node, key: str):
    if isinstance(node, dict):
        for k, v in node.items():
            if k == key:
                yield v
            yield from _walk(v, key)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v, key)


def test_shipped_foxglove_layout_is_current_and_uses_graph_topics() -> None:
    import json
    from pathlib import Path

    from ap_msgs_py.topics import TOPICS
    from launch_scripts.foxglove_layout import layout_json

    text = (Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json").read_text()
    assert text == layout_json(), "regenerate: python -m launch_scripts.foxglove_layout"
    data = json.loads(text)
    panels = list(_walk(data, "panelType"))
    assert panels.count("Image") == 5 and {"ThreeDee", "Plot"} <= set(panels)
    three_d = next(_walk(data, "followTf"))
    assert three_d == "base_link" and next(_walk(data, "fixedFrame")) == "map"
    used = set(next(_walk(data, "topics"))) | set(_walk(data, "imageTopic"))
    assert used <= set(TOPICS) and {"/camera/camera_info", "/mapper/voxels"} <= used
    plots = [p for p in _walk(data, "value") if isinstance(p, str) and "ap_planner" in p]
    assert len(plots) == 5


def test_shipped_rviz_config_uses_graph_topics_in_map() -> None:
    from pathlib import Path

    import yaml

    from ap_msgs_py.topics import TOPICS

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "docs" / "rviz" /
                          "explore.rviz").read_text())
    manager = cfg["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "map"
    topics = {d["Topic"]["Value"] for d in manager["Displays"] if "Topic" in d}
    assert topics <= set(TOPICS) and "/camera/color/image_raw" in topics
    assert "rviz_default_plugins/TF" in {d["Class"] for d in manager["Displays"]}
