"""The launcher's own node: watches the run, localizes objects, saves the mapper's checkpoint.

It listens to what every user could listen to (``/diagnostics``, the observation topics,
``/sim/odometry``), so the same monitor works whether the nodes run as separate processes, in
one process, or on other hosts.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from ap_mapper.objects import Detection, SemanticVoxelMap
from ap_msgs_py import topics
from ap_msgs_py.camera import camera_info_to_model
from ap_msgs_py.diagnostics import diagnostics_to_figures
from ap_msgs_py.errors import MsgError
from ap_msgs_py.geometry import pose_stamped_to_matrix
from ap_msgs_py.image import image_to_array
from ap_msgs_py.runtime import qos, stamp_to_ns
from ap_msgs_py.sync import ExactStampSynchronizer

__all__ = ["IterationEvent", "RunMonitor"]


def _num(values: dict[str, str], key: str, default: float = float("nan")) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return default


@dataclass
class IterationEvent:
    """What the monitor saw when the planner finished planning iteration ``iteration``."""

    iteration: int
    elapsed_s: float
    distance_m: float
    train_steps: int
    planner: dict[str, str] = field(default_factory=dict)
    mapper: dict[str, str] = field(default_factory=dict)
    sim: dict[str, str] = field(default_factory=dict)


class RunMonitor(Node):
    """Collects figures from ``/diagnostics``, the flown path, and the observed-frame object map.

    Args:
        bounds_min: (3,) metres, the scene's lower corner (for the object voxel map).
        bounds_max: (3,) metres, its upper corner.
        n_classes: class ids in the scene, 0 included.
        voxel_size: object map voxel size, metres (0.1 in the paper).
        on_iteration: called (from the executor thread) for every new planner iteration.
        context: rclpy context.
    """

    def __init__(
        self,
        *,
        bounds_min: np.ndarray,
        bounds_max: np.ndarray,
        n_classes: int,
        voxel_size: float = 0.1,
        on_iteration: Callable[[IterationEvent], None] | None = None,
        context: Context | None = None,
    ) -> None:
        super().__init__("ap_monitor", context=context)
        self.t0 = time.monotonic()
        self.objects = SemanticVoxelMap(bounds_min, bounds_max, voxel_size, n_classes)
        self._lock = threading.Lock()
        self.figures: dict[str, dict[str, str]] = {}
        self.path: list[tuple[float, float, float, float]] = []
        self.frames = 0
        self.dropped = 0
        self.events: list[IterationEvent] = []
        self._on_iteration = on_iteration
        self._last_iteration = 0
        self._camera = None
        self._sync = ExactStampSynchronizer(("depth", "semantic", "pose"), queue_size=20)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 50)
        self.create_subscription(Odometry, topics.ODOMETRY, self._on_odom, qos("reliable", 50))
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._on_info, qos("sensor"))
        for key, msg_type, topic in (
            ("depth", Image, topics.DEPTH),
            ("semantic", Image, topics.SEMANTIC),
            ("pose", PoseStamped, topics.CAMERA_POSE),
        ):
            self.create_subscription(
                msg_type, topic, self._observation(key), qos("sensor", 50)
            )
        self._save = self.create_client(Trigger, topics.SAVE_CHECKPOINT)

    # ------------------------------------------------------------------ callbacks
    def _on_diag(self, msg: DiagnosticArray) -> None:
        new = diagnostics_to_figures(msg)
        with self._lock:
            self.figures.update(new)
        planner = new.get("ap_planner")
        if planner is None:
            return
        iteration = int(_num(planner, "iteration", -1))
        if iteration <= self._last_iteration:
            return
        self._last_iteration = iteration
        with self._lock:
            event = IterationEvent(
                iteration=iteration,
                elapsed_s=time.monotonic() - self.t0,
                distance_m=_num(self.figures.get("ap_sim", {}), "distance_flown", 0.0),
                train_steps=int(_num(self.figures.get("ap_mapper", {}), "train_steps", 0)),
                planner=dict(planner),
                mapper=dict(self.figures.get("ap_mapper", {})),
                sim=dict(self.figures.get("ap_sim", {})),
            )
            self.events.append(event)
        if self._on_iteration is not None:
            self._on_iteration(event)

    def _on_odom(self, msg: Odometry) -> None:
        p = msg.pose.pose.position
        t = stamp_to_ns(msg.header.stamp) * 1e-9
        if self.path and np.hypot(p.x - self.path[-1][1], p.y - self.path[-1][2]) < 0.02:
            return
        self.path.append((t, p.x, p.y, p.z))

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            self._camera = camera_info_to_model(msg)
        except MsgError as err:
            self.dropped += 1
            self.get_logger().warning(f"dropped camera_info: {err}")

    def _observation(self, key: str) -> Callable[[object], None]:
        def on_message(msg: object) -> None:
            stamp = stamp_to_ns(msg.header.stamp)  # type: ignore[attr-defined]
            matched = self._sync.add(key, stamp, msg)
            if matched is not None:
                self._integrate(matched)

        return on_message

    def _integrate(self, matched: dict[str, object]) -> None:
        if self._camera is None:
            self.dropped += 1
            return
        try:
            depth = image_to_array(matched["depth"])
            semantic = image_to_array(matched["semantic"])
            T = pose_stamped_to_matrix(matched["pose"])
            self.objects.integrate(depth, semantic, self._camera.K, T)
            self.frames += 1
        except (MsgError, ValueError) as err:
            self.dropped += 1
            self.get_logger().warning(f"dropped an observation for the object map: {err}")

    # ------------------------------------------------------------------ queries
    def figure(self, node: str, key: str, default: float = float("nan")) -> float:
        """Latest numeric figure ``key`` that node ``node`` published on /diagnostics."""
        with self._lock:
            return _num(self.figures.get(node, {}), key, default)

    def text(self, node: str, key: str, default: str = "") -> str:
        """Latest text figure ``key`` of node ``node``."""
        with self._lock:
            return self.figures.get(node, {}).get(key, default)

    def detections(self, ignore_classes: tuple[int, ...] = ()) -> list[Detection]:
        """Objects localized so far from the observed frames."""
        return self.objects.localize(ignore_classes=ignore_classes)

    def request_checkpoint(self) -> object | None:
        """Ask the mapper to save its checkpoint; returns the pending future or None."""
        if not self._save.service_is_ready():
            return None
        return self._save.call_async(Trigger.Request())
