"""Recorder: raw CDR subscriptions -> rosbag2 MCAP, read back with rosbags."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from launch_scripts.recorder import (
    DEFAULT_TOPICS,
    BagRecorder,
    RecorderError,
    RecorderNode,
    TopicSpec,
    message_class,
)

pytestmark = pytest.mark.ros

INTERFACES = Path(__file__).resolve().parents[1] / "docs" / "INTERFACES.md"


def test_default_topics_cover_the_interface_table():
    text = INTERFACES.read_text()
    section = text.split("## Topics")[1].split("\n## ")[0]
    names: set[str] = set()
    for row in section.splitlines():
        cells = [c.strip() for c in row.split("|")]
        if len(cells) < 4 or not cells[2].startswith("/") or "(service)" in cells[1]:
            continue
        name = cells[2]
        if m := re.match(r"(.*)\{(.*)\}$", name):
            names.update(m.group(1) + part for part in m.group(2).split(","))
        else:
            names.add(name)
    assert len(names) >= 20
    assert names == {t.name for t in DEFAULT_TOPICS}
    for spec in DEFAULT_TOPICS:
        assert message_class(spec.msgtype).__name__ == spec.msgtype.rsplit("/", 1)[1]


def test_bag_recorder_refuses_bad_targets(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(RecorderError, match="not empty"):
        BagRecorder(tmp_path / "full")
    bag = BagRecorder(tmp_path / "ok")
    with pytest.raises(RecorderError, match="unknown"):
        bag.add_topic("/x", "nope_msgs/msg/Nope")
    with pytest.raises(RecorderError, match="not added"):
        bag.put("/y", 1, b"")
    stats = bag.close()
    assert stats.counts == {} and (tmp_path / "ok" / "metadata.yaml").exists()
    assert bag.close() is stats
    with pytest.raises(RecorderError):
        message_class("sensor_msgs/Image")


def test_record_three_types_and_read_back(ros_ctx, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from visualization_msgs.msg import Marker, MarkerArray

    from ap_msgs_py.runtime import spin_until

    context, executor = ros_ctx
    pub_node = rclpy_node(context, "test_publisher")
    executor.add_node(pub_node)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_img = pub_node.create_publisher(Image, "/camera/color/image_raw", 10)
    pub_pose = pub_node.create_publisher(PoseStamped, "/camera/pose", 10)
    pub_gt = pub_node.create_publisher(MarkerArray, "/sim/ground_truth/objects", latched)
    # Published before the recorder exists: only transient-local adaptation can record it.
    gt = MarkerArray(markers=[Marker(id=7, ns="gt")])
    pub_gt.publish(gt)

    topics = [
        TopicSpec("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        TopicSpec("/camera/pose", "geometry_msgs/msg/PoseStamped"),
        TopicSpec("/sim/ground_truth/objects", "visualization_msgs/msg/MarkerArray"),
        TopicSpec("/mapper/occupancy", "nav_msgs/msg/OccupancyGrid"),  # never published
    ]
    rec = RecorderNode(context=context, out_dir=tmp_path / "bag", topics=topics)
    executor.add_node(rec)
    wanted = {t.name for t in topics[:3]}
    assert spin_until(executor, lambda: rec.subscribed >= wanted, 5.0), rec.subscribed
    # Give the subscriptions time to match the publishers before publishing.
    assert spin_until(executor, lambda: pub_img.get_subscription_count() > 0
                      and pub_pose.get_subscription_count() > 0, 5.0)

    rng = np.random.default_rng(1)
    images = [rng.integers(0, 255, (6, 8, 3), dtype=np.uint8) for _ in range(4)]
    for i, arr in enumerate(images):
        img = Image(height=6, width=8, encoding="rgb8", step=24, data=arr.tobytes())
        img.header.stamp.sec = 100 + i
        pub_img.publish(img)
        pose = PoseStamped()
        pose.header.stamp.sec = 100 + i
        pose.pose.position.x = float(i) * 0.5
        pose.pose.orientation.w = 1.0
        pub_pose.publish(pose)
        executor.spin_once(timeout_sec=0.01)
    expected = {"/camera/color/image_raw": 4, "/camera/pose": 4, "/sim/ground_truth/objects": 1}
    assert spin_until(executor, lambda: rec.counts == expected, 5.0), rec.counts
    stats = rec.close()
    assert stats.counts == expected and stats.dropped == 0
    assert rec.close() is stats  # idempotent; the fixture calls it again

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 9
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == wanted  # nothing for the topic without a publisher
        assert conns["/camera/pose"].msgtype == "geometry_msgs/msg/PoseStamped"
        gt_qos = conns["/sim/ground_truth/objects"].ext.offered_qos_profiles
        assert gt_qos and gt_qos[0].durability == QosDurability.TRANSIENT_LOCAL
        got_imgs, got_x = [], []
        for conn, ts, raw in reader.messages():
            assert ts > 0
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/camera/color/image_raw":
                got_imgs.append((msg.header.stamp.sec, msg.data.reshape(6, 8, 3)))
            elif conn.topic == "/camera/pose":
                got_x.append(msg.pose.position.x)
            else:
                assert [m.id for m in msg.markers] == [7]
    assert [s for s, _ in got_imgs] == [100, 101, 102, 103]
    for (_, got), want in zip(got_imgs, images, strict=True):
        np.testing.assert_array_equal(got, want)
    assert got_x == [0.0, 0.5, 1.0, 1.5]


def test_full_queue_drops_and_counts(tmp_path):
    bag = BagRecorder(tmp_path / "b", max_queue_bytes=10)
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    assert bag.put("/diagnostics", 5, b"\x00" * 11) is False
    assert bag.dropped == 1
    stats = bag.close()
    assert stats.dropped == 1 and stats.counts == {"/diagnostics": 0}


def rclpy_node(context, name):
    from rclpy.node import Node

    return Node(name, context=context)
