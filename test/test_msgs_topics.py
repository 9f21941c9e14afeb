import pytest

from ap_msgs_py import topics
from ap_msgs_py.errors import MsgError


def test_table_matches_contract():
    expected = {
        "COLOR": ("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        "DEPTH": ("/camera/depth/image_raw", "sensor_msgs/msg/Image"),
        "SEMANTIC": ("/camera/semantic/image_raw", "sensor_msgs/msg/Image"),
        "CAMERA_INFO": ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
        "CAMERA_POSE": ("/camera/pose", "geometry_msgs/msg/PoseStamped"),
        "ODOMETRY": ("/sim/odometry", "nav_msgs/msg/Odometry"),
        "TRAJECTORY_STATUS": ("/sim/trajectory_status", "action_msgs/msg/GoalStatus"),
        "GT_OBJECTS": ("/sim/ground_truth/objects", "visualization_msgs/msg/MarkerArray"),
        "TRAJECTORY": ("/planner/trajectory", "trajectory_msgs/msg/MultiDOFJointTrajectory"),
        "PATH": ("/planner/path", "nav_msgs/msg/Path"),
        "CANDIDATES": ("/planner/candidates", "visualization_msgs/msg/MarkerArray"),
        "RENDER_VIEWS": ("/mapper/render/views", "geometry_msgs/msg/PoseArray"),
        "RENDER_INFO": ("/mapper/render/info", "sensor_msgs/msg/PointCloud2"),
        "RENDER_IMAGE_REQUEST": ("/mapper/render/image_request", "geometry_msgs/msg/PoseStamped"),
        "RENDER_IMAGE_COLOR": ("/mapper/render/image/color", "sensor_msgs/msg/Image"),
        "RENDER_IMAGE_DEPTH": ("/mapper/render/image/depth", "sensor_msgs/msg/Image"),
        "RENDER_IMAGE_SEMANTIC": ("/mapper/render/image/semantic", "sensor_msgs/msg/Image"),
        "RENDER_IMAGE_UNCERTAINTY": (
            "/mapper/render/image/uncertainty",
            "sensor_msgs/msg/Image",
        ),
        "OCCUPANCY": ("/mapper/occupancy", "nav_msgs/msg/OccupancyGrid"),
        "VOXELS": ("/mapper/voxels", "sensor_msgs/msg/PointCloud2"),
        "OBJECTS": ("/mapper/objects", "visualization_msgs/msg/MarkerArray"),
        "DIAGNOSTICS": ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        "SAVE_CHECKPOINT": ("/mapper/save_checkpoint", "std_srvs/srv/Trigger"),
    }
    for const, (name, msg_type) in expected.items():
        assert getattr(topics, const) == name
        assert topics.topic_spec(name).msg_type == msg_type
    assert len(topics.TOPICS) == len(expected)


def test_types_importable_and_qos_known():
    import importlib

    for spec in topics.TOPICS.values():
        pkg, kind, cls = spec.msg_type.split("/")
        assert hasattr(importlib.import_module(f"{pkg}.{kind}"), cls), spec
        if kind == "msg":
            assert spec.qos in topics.QOS_PROFILES
    assert topics.QOS_PROFILES["latched"].durability == "transient_local"
    assert topics.qos_description("sensor").reliability == "reliable"


def test_errors():
    with pytest.raises(MsgError, match="'/nope'"):
        topics.topic_spec("/nope")
    with pytest.raises(MsgError, match="QoS kind"):
        topics.qos_description("fast")
    with pytest.raises(MsgError, match="depth"):
        topics.QosDescription(0, "reliable", "volatile")
    with pytest.raises(MsgError, match="reliability"):
        topics.QosDescription(1, "sometimes", "volatile")
