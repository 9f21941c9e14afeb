"""Topic names, message types and QoS descriptions of the node graph (plain data, no rclpy).

``ap_msgs_py.runtime.qos(kind)`` turns a :class:`QosDescription` from :data:`QOS_PROFILES`
into an rclpy ``QoSProfile``; :data:`TOPICS` says which kind each topic uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from ap_msgs_py.errors import fail

# ---------------------------------------------------------------- names

COLOR = "/camera/color/image_raw"
"""sensor_msgs/Image rgb8, sim -> mapper."""
DEPTH = "/camera/depth/image_raw"
"""sensor_msgs/Image 32FC1 metres along the optical axis, sim -> mapper."""
SEMANTIC = "/camera/semantic/image_raw"
"""sensor_msgs/Image mono16 class id per pixel, sim -> mapper."""
CAMERA_INFO = "/camera/camera_info"
"""sensor_msgs/CameraInfo, sim -> all."""
CAMERA_POSE = "/camera/pose"
"""geometry_msgs/PoseStamped optical-frame pose in map, sim -> mapper."""
ODOMETRY = "/sim/odometry"
"""nav_msgs/Odometry body state, sim -> planner."""
TRAJECTORY_STATUS = "/sim/trajectory_status"
"""action_msgs/GoalStatus per trajectory id, sim -> planner."""
GT_OBJECTS = "/sim/ground_truth/objects"
"""visualization_msgs/MarkerArray ground-truth objects, sim -> viz."""
TRAJECTORY = "/planner/trajectory"
"""trajectory_msgs/MultiDOFJointTrajectory, planner -> sim; header.stamp is its id."""
PATH = "/planner/path"
"""nav_msgs/Path of the chosen trajectory, planner -> viz."""
CANDIDATES = "/planner/candidates"
"""visualization_msgs/MarkerArray candidates coloured by score, planner -> viz."""
RENDER_VIEWS = "/mapper/render/views"
"""geometry_msgs/PoseArray poses to hallucinate; header.stamp is the request id."""
RENDER_INFO = "/mapper/render/info"
"""sensor_msgs/PointCloud2 one point per requested pose with entropy fields."""
RENDER_IMAGE_REQUEST = "/mapper/render/image_request"
"""geometry_msgs/PoseStamped pose to render; header.stamp is the request id."""
RENDER_IMAGE_COLOR = "/mapper/render/image/color"
"""sensor_msgs/Image rgb8 rendered colour."""
RENDER_IMAGE_DEPTH = "/mapper/render/image/depth"
"""sensor_msgs/Image 32FC1 rendered depth."""
RENDER_IMAGE_SEMANTIC = "/mapper/render/image/semantic"
"""sensor_msgs/Image mono16 rendered class id."""
RENDER_IMAGE_UNCERTAINTY = "/mapper/render/image/uncertainty"
"""sensor_msgs/Image 32FC1 rendered per-pixel uncertainty."""
OCCUPANCY = "/mapper/occupancy"
"""nav_msgs/OccupancyGrid at flight height, mapper -> planner."""
VOXELS = "/mapper/voxels"
"""sensor_msgs/PointCloud2 occupied voxels with class, mapper -> viz."""
OBJECTS = "/mapper/objects"
"""visualization_msgs/MarkerArray localized objects, mapper -> viz."""
DIAGNOSTICS = "/diagnostics"
"""diagnostic_msgs/DiagnosticArray, all nodes."""
SAVE_CHECKPOINT = "/mapper/save_checkpoint"
"""std_srvs/Trigger service of the mapper."""

OBSERVATION_TOPICS = (COLOR, DEPTH, SEMANTIC, CAMERA_POSE)
"""Topics the mapper joins by exact stamp into one observation."""

# ---------------------------------------------------------------- QoS


@dataclass(frozen=True)
class QosDescription:
    """A QoS profile as plain data (history is always keep-last)."""

    depth: int
    """History depth (keep last ``depth`` messages), >= 1."""
    reliability: str
    """``"reliable"`` or ``"best_effort"``."""
    durability: str
    """``"volatile"`` or ``"transient_local"`` (late joiners get the last ``depth``)."""

    def __post_init__(self) -> None:
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 1:
            raise fail("QosDescription.depth", "an int >= 1", self.depth)
        if self.reliability not in ("reliable", "best_effort"):
            raise fail(
                "QosDescription.reliability", "'reliable' or 'best_effort'", self.reliability
            )
        if self.durability not in ("volatile", "transient_local"):
            raise fail(
                "QosDescription.durability", "'volatile' or 'transient_local'", self.durability
            )


QOS_PROFILES: dict[str, QosDescription] = {
    # Observations are the mapper's training data: reliable so none is lost on this host.
    # A reliable publisher also serves best-effort subscribers (RViz, Foxglove).
    "sensor": QosDescription(depth=10, reliability="reliable", durability="volatile"),
    "reliable": QosDescription(depth=10, reliability="reliable", durability="volatile"),
    # Late joiners get the last message (camera info, ground truth, occupancy, path).
    "latched": QosDescription(depth=1, reliability="reliable", durability="transient_local"),
    # For viewers that prefer dropping to waiting.
    "best_effort": QosDescription(depth=5, reliability="best_effort", durability="volatile"),
}
"""QoS kind -> description; ``runtime.qos(kind)`` builds the rclpy profile."""


class TopicSpec(NamedTuple):
    """One topic (or service) of the node graph."""

    name: str
    """Fully qualified name."""
    msg_type: str
    """Interface type, e.g. ``"sensor_msgs/msg/Image"``."""
    qos: str
    """QoS kind, a key of :data:`QOS_PROFILES` (``""`` for services)."""


TOPICS: dict[str, TopicSpec] = {
    spec.name: spec
    for spec in (
        TopicSpec(COLOR, "sensor_msgs/msg/Image", "sensor"),
        TopicSpec(DEPTH, "sensor_msgs/msg/Image", "sensor"),
        TopicSpec(SEMANTIC, "sensor_msgs/msg/Image", "sensor"),
        TopicSpec(CAMERA_INFO, "sensor_msgs/msg/CameraInfo", "latched"),
        TopicSpec(CAMERA_POSE, "geometry_msgs/msg/PoseStamped", "sensor"),
        TopicSpec(ODOMETRY, "nav_msgs/msg/Odometry", "sensor"),
        # Latched: a planner that joins late (slow discovery) still learns the last outcome.
        TopicSpec(TRAJECTORY_STATUS, "action_msgs/msg/GoalStatus", "latched"),
        TopicSpec(GT_OBJECTS, "visualization_msgs/msg/MarkerArray", "latched"),
        TopicSpec(TRAJECTORY, "trajectory_msgs/msg/MultiDOFJointTrajectory", "reliable"),
        TopicSpec(PATH, "nav_msgs/msg/Path", "latched"),
        TopicSpec(CANDIDATES, "visualization_msgs/msg/MarkerArray", "latched"),
        TopicSpec(RENDER_VIEWS, "geometry_msgs/msg/PoseArray", "reliable"),
        TopicSpec(RENDER_INFO, "sensor_msgs/msg/PointCloud2", "reliable"),
        TopicSpec(RENDER_IMAGE_REQUEST, "geometry_msgs/msg/PoseStamped", "reliable"),
        TopicSpec(RENDER_IMAGE_COLOR, "sensor_msgs/msg/Image", "reliable"),
        TopicSpec(RENDER_IMAGE_DEPTH, "sensor_msgs/msg/Image", "reliable"),
        TopicSpec(RENDER_IMAGE_SEMANTIC, "sensor_msgs/msg/Image", "reliable"),
        TopicSpec(RENDER_IMAGE_UNCERTAINTY, "sensor_msgs/msg/Image", "reliable"),
        TopicSpec(OCCUPANCY, "nav_msgs/msg/OccupancyGrid", "latched"),
        TopicSpec(VOXELS, "sensor_msgs/msg/PointCloud2", "latched"),
        TopicSpec(OBJECTS, "visualization_msgs/msg/MarkerArray", "latched"),
        TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "reliable"),
        TopicSpec(SAVE_CHECKPOINT, "std_srvs/srv/Trigger", ""),
    )
}
"""Topic name -> spec, for every topic and service in the table of DESIGN.md."""


def topic_spec(name: str) -> TopicSpec:
    """Return the spec of a topic by name.

    Raises:
        MsgError: the name is not a topic of the graph.
    """
    spec = TOPICS.get(name)
    if spec is None:
        raise fail("topic", f"one of {sorted(TOPICS)}", name)
    return spec


def qos_description(kind: str) -> QosDescription:
    """Return the QoS description of a kind (``sensor``, ``reliable``, ``latched``, ...).

    Raises:
        MsgError: unknown kind.
    """
    desc = QOS_PROFILES.get(kind)
    if desc is None:
        raise fail("QoS kind", f"one of {sorted(QOS_PROFILES)}", kind)
    return desc


__all__ = [
    "CAMERA_INFO",
    "CAMERA_POSE",
    "CANDIDATES",
    "COLOR",
    "DEPTH",
    "DIAGNOSTICS",
    "GT_OBJECTS",
    "OBJECTS",
    "OBSERVATION_TOPICS",
    "OCCUPANCY",
    "ODOMETRY",
    "PATH",
    "QOS_PROFILES",
    "RENDER_IMAGE_COLOR",
    "RENDER_IMAGE_DEPTH",
    "RENDER_IMAGE_REQUEST",
    "RENDER_IMAGE_SEMANTIC",
    "RENDER_IMAGE_UNCERTAINTY",
    "RENDER_INFO",
    "RENDER_VIEWS",
    "SAVE_CHECKPOINT",
    "SEMANTIC",
    "TOPICS",
    "TRAJECTORY",
    "TRAJECTORY_STATUS",
    "VOXELS",
    "QosDescription",
    "TopicSpec",
    "qos_description",
    "topic_spec",
]
