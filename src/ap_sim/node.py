"""ROS 2 node ``ap_sim``: flies trajectories through a scene, publishes what the camera sees.

States: ``waiting`` (for a colour subscriber, at most ``wait_for_subscribers_s``) ->
``spinning`` (the initial full turn, trajectory id 0) -> ``idle`` <-> ``flying``. A timer at
the camera rate (wall period ``1 / (camera_rate_hz * time_scale)``) publishes one frame of
the active flight per tick: colour, depth, class, camera info and camera pose with one
shared stamp, then odometry. A trajectory that arrives while another is flying preempts it
(the old one is reported ABORTED). Malformed or infeasible trajectories are rejected with
one log line, counted, and reported ABORTED; the node keeps running.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ap_msgs_py import topics
from ap_msgs_py.camera import CameraModel, model_to_camera_info
from ap_msgs_py.diagnostics import OK, figures_to_diagnostics
from ap_msgs_py.environment import ConfigError
from ap_msgs_py.errors import MsgError
from ap_msgs_py.frames import BASE_FRAME, CAMERA_OPTICAL_FRAME, MAP_FRAME
from ap_msgs_py.geometry import (
    BodyState,
    matrix_to_pose_stamped,
    matrix_to_quaternion,
    state_to_odometry,
)
from ap_msgs_py.image import array_to_image
from ap_msgs_py.runtime import declare_config, qos, run_nodes
from ap_msgs_py.status import STATUS_ABORTED, STATUS_EXECUTING, STATUS_SUCCEEDED, make_goal_status
from ap_msgs_py.trajectory import trajectory_id, trajectory_to_states

from .camera import RaycastCamera, intrinsics_from_hfov
from .config import SimConfig
from .errors import SimError
from .flight import FlightConfig, FlightPlan, flat_attitude, plan_flight, spin_states
from .ground_truth import STRUCTURAL_CLASSES, default_spawn
from .loaders import load_scene

__all__ = ["SimNode", "main"]

SPIN_ID = 0
"""Trajectory id of the initial spin."""
CAMERA_FRAME = CAMERA_OPTICAL_FRAME
"""frame_id of the images and camera info: ``camera_optical_frame`` (ap_msgs_py.frames)."""


def _qos(name: str):
    return qos(topics.topic_spec(name).qos)


class SimNode(Node):
    """The simulator node (see the module docstring)."""

    def __init__(
        self, *, context: Context | None = None, parameter_overrides: Sequence[Any] | None = None
    ) -> None:
        """Declare parameters, load the scene, build the camera, wire topics and timers."""
        super().__init__(
            "ap_sim", context=context, parameter_overrides=list(parameter_overrides or [])
        )
        self.config: SimConfig = declare_config(self, SimConfig)
        cfg = self.config
        try:
            self.scene = load_scene(cfg.scene)
            K = intrinsics_from_hfov(cfg.width, cfg.height, np.deg2rad(cfg.hfov_deg))
            self.camera = RaycastCamera(self.scene, cfg.width, cfg.height, K)
            self.flight = FlightConfig(
                camera_rate_hz=cfg.camera_rate_hz,
                gimbal=cfg.gimbal,
                collision_radius=cfg.collision_radius,
                start_tolerance=cfg.start_tolerance,
            )
            if cfg.spawn:
                position, yaw = np.asarray(cfg.spawn[:3], float), float(cfg.spawn[3])
            else:
                clearance = min(cfg.collision_radius + 0.25, 0.5)
                position, yaw = default_spawn(self.scene, cfg.flight_height, clearance), 0.0
            if self.scene.distance.distance(position[None])[0] <= cfg.collision_radius:
                raise SimError(
                    f"spawn point {np.round(position, 3).tolist()} is within "
                    f"{cfg.collision_radius} m of a surface"
                )
        except SimError as err:
            raise ConfigError(f"ap_sim cannot start: {err}") from err
        self.model = CameraModel(cfg.width, cfg.height, K)
        self.position = position
        self.yaw = yaw
        self.R_body = flat_attitude(np.zeros((1, 3)), [yaw])[0]
        self.velocity = np.zeros(3)
        self.angular_velocity = np.zeros(3)
        # Flight state.
        self.state = "waiting"
        self._plan: FlightPlan | None = None
        self._plan_id = SPIN_ID
        self._k = 0
        self._started = time.monotonic()
        # Counters (diagnostics).
        self.frames = 0
        self.distance_flown = 0.0
        self.collisions = 0
        self.trajectories = 0
        self.rejected = 0

        self.pub_color = self.create_publisher(Image, topics.COLOR, _qos(topics.COLOR))
        self.pub_depth = self.create_publisher(Image, topics.DEPTH, _qos(topics.DEPTH))
        self.pub_semantic = self.create_publisher(Image, topics.SEMANTIC, _qos(topics.SEMANTIC))
        self.pub_info = self.create_publisher(CameraInfo, topics.CAMERA_INFO,
                                              _qos(topics.CAMERA_INFO))
        self.pub_pose = self.create_publisher(PoseStamped, topics.CAMERA_POSE,
                                              _qos(topics.CAMERA_POSE))
        self.pub_odom = self.create_publisher(Odometry, topics.ODOMETRY, _qos(topics.ODOMETRY))
        self.pub_status = self.create_publisher(GoalStatus, topics.TRAJECTORY_STATUS,
                                                _qos(topics.TRAJECTORY_STATUS))
        self.pub_gt = self.create_publisher(MarkerArray, topics.GT_OBJECTS,
                                            _qos(topics.GT_OBJECTS))
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              _qos(topics.DIAGNOSTICS))
        self.sub_traj = self.create_subscription(
            MultiDOFJointTrajectory, topics.TRAJECTORY, self._on_trajectory,
            _qos(topics.TRAJECTORY),
        )
        period = 1.0 / (cfg.camera_rate_hz * cfg.time_scale)
        self.timer = self.create_timer(period, self._tick)
        self.diag_timer = self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        if cfg.publish_ground_truth:
            self.pub_gt.publish(self._ground_truth_markers())
        self.pub_info.publish(model_to_camera_info(self.model, self._now(), CAMERA_FRAME))
        n_obj = sum(o.class_name not in STRUCTURAL_CLASSES for o in self.scene.objects)
        self.get_logger().info(
            f"scene '{self.scene.name}': {len(self.scene.faces)} triangles, {n_obj} objects, "
            f"{len(self.scene.class_names)} classes; camera {cfg.width}x{cfg.height} "
            f"@ {cfg.camera_rate_hz} Hz x{cfg.time_scale}; spawn "
            f"{np.round(self.position, 2).tolist()} yaw {self.yaw:.2f}"
        )

    # ------------------------------------------------------------------ helpers
    def _now(self):
        return self.get_clock().now().to_msg()

    def _status(self, traj_id: int, code: int) -> None:
        self.pub_status.publish(make_goal_status(traj_id, code))

    def _ground_truth_markers(self) -> MarkerArray:
        stamp = self._now()
        markers = []
        n = max(1, len(self.scene.class_names))
        for obj in self.scene.objects:
            if obj.class_name in STRUCTURAL_CLASSES:
                continue
            size = np.maximum(obj.aabb[1] - obj.aabb[0], 0.01)
            hue = (obj.class_id * 0.618034) % 1.0
            rgb = np.clip(np.abs(np.array([hue * 6 - 3, 2 - hue * 6, 4 - hue * 6])) - 1, 0, 1)
            if obj.class_id >= n:
                rgb = np.array([0.5, 0.5, 0.5])
            pose = Pose(
                position=Point(x=float(obj.centroid[0]), y=float(obj.centroid[1]),
                               z=float(obj.centroid[2])),
                orientation=Quaternion(w=1.0),
            )
            box = Marker(ns="gt_objects", id=int(obj.id), type=Marker.CUBE, action=Marker.ADD,
                         pose=pose,
                         scale=Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                         color=ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]),
                                         a=0.5),
                         text=obj.class_name)
            box.header.stamp, box.header.frame_id = stamp, "map"
            label = Marker(ns="gt_labels", id=int(obj.id), type=Marker.TEXT_VIEW_FACING,
                           action=Marker.ADD, pose=pose, scale=Vector3(z=0.15),
                           color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0),
                           text=f"{obj.class_name} {obj.id}")
            label.pose.position.z = float(obj.aabb[1, 2] + 0.1)
            label.header.stamp, label.header.frame_id = stamp, "map"
            markers += [box, label]
        return MarkerArray(markers=markers)

    def _start(self, plan: FlightPlan, traj_id: int, state: str) -> None:
        self._plan, self._plan_id, self._k, self.state = plan, traj_id, 0, state
        self._status(traj_id, STATUS_EXECUTING)
        if len(plan) == 0:  # in collision from its first sample on
            self._finish()

    def _finish(self) -> None:
        plan = self._plan
        assert plan is not None
        if plan.collided:
            self.collisions += 1
            p = np.round(plan.collision_point, 2).tolist()
            self.get_logger().warning(
                f"trajectory {self._plan_id} collided at t = {plan.collision_t:.2f} s near {p}; "
                f"stopped at the last safe pose"
            )
            self._status(self._plan_id, STATUS_ABORTED)
        else:
            self._status(self._plan_id, STATUS_SUCCEEDED)
        self.velocity = np.zeros(3)
        self.angular_velocity = np.zeros(3)
        self._plan = None
        self.state = "idle"
        self._publish_diagnostics()

    # ------------------------------------------------------------------ callbacks
    def _on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        try:
            traj_id = trajectory_id(msg)
        except MsgError as err:
            self.rejected += 1
            self.get_logger().error(f"rejected trajectory with a bad stamp: {err}")
            return
        try:
            states = trajectory_to_states(msg)
            plan = plan_flight(states, self.scene, self.flight, start_position=self.position)
        except (MsgError, SimError) as err:
            self.rejected += 1
            self.get_logger().error(f"rejected trajectory {traj_id}: {err}")
            self._status(traj_id, STATUS_ABORTED)
            self._publish_diagnostics()
            return
        if self._plan is not None:
            self.get_logger().info(
                f"trajectory {traj_id} preempts trajectory {self._plan_id} (aborted)"
            )
            self._status(self._plan_id, STATUS_ABORTED)
            self._plan = None
        self.trajectories += 1
        self._start(plan, traj_id, "flying")

    def _subscriber_ready(self) -> bool:
        """Whether the awaited subscriber is there and every known reader of a frame is matched.

        The graph shows a subscription (``ros_discovery_info``) before the publisher's DDS
        writer has matched its reader, and a sample written before the match never reaches
        that reader: so besides the awaited node (on all four observation topics, or on
        ``wait_for_topic`` when the launcher moved its colour), each observation publisher
        must have matched at least as many readers as the graph lists on its topic.
        """
        cfg = self.config
        observation = {topics.COLOR: self.pub_color, topics.DEPTH: self.pub_depth,
                       topics.SEMANTIC: self.pub_semantic, topics.CAMERA_POSE: self.pub_pose}
        awaited = [cfg.wait_for_topic] if cfg.wait_for_topic else list(observation)
        if not cfg.wait_for_node:
            awaited = awaited[:1]
        for topic in awaited:
            infos = self.get_subscriptions_info_by_topic(topic)
            if not any(not cfg.wait_for_node or i.node_name == cfg.wait_for_node
                       for i in infos):
                return False
        return all(pub.get_subscription_count() >= self._compatible_readers(topic)
                   for topic, pub in observation.items())

    def _compatible_readers(self, topic: str) -> int:
        """Readers the graph lists on ``topic`` that a reliable, volatile writer can match.

        Every reliability matches a reliable writer; a reader asking for transient-local
        durability never matches a volatile one, so it is not waited for. (rclpy's
        ``qos_check_compatible`` cannot be used on graph profiles: they report an infinite
        deadline where a created publisher reports 0, which it calls incompatible.)
        """
        from rclpy.qos import DurabilityPolicy

        return sum(info.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
                   for info in self.get_subscriptions_info_by_topic(topic))

    def _tick(self) -> None:
        cfg = self.config
        if self.state == "waiting":
            waited = time.monotonic() - self._started
            ready = self._subscriber_ready()
            if not ready and waited < cfg.wait_for_subscribers_s:
                return
            if not ready:
                self.get_logger().warning(
                    f"no subscriber {cfg.wait_for_node or ''} matched on the observation "
                    f"topics after {cfg.wait_for_subscribers_s:.0f} s: starting anyway; frames "
                    "published before it subscribes are lost to it"
                )
            if cfg.spin_duration_s > 0:
                states = spin_states(self.position, self.yaw, cfg.spin_duration_s)
                self._start(plan_flight(states, self.scene, self.flight), SPIN_ID, "spinning")
            else:
                self.state = "idle"
                self._status(SPIN_ID, STATUS_SUCCEEDED)
        plan = self._plan
        if plan is None:
            self._publish_odometry(self._now())
            return
        k = self._k
        self.position = plan.position[k]
        self.yaw = float(plan.yaw[k])
        self.R_body = plan.R_body[k]
        self.velocity = plan.velocity[k]
        self.angular_velocity = plan.angular_velocity[k]
        if k > 0:
            self.distance_flown += float(plan.distance[k] - plan.distance[k - 1])
        self._publish_frame(plan.T_world_cam[k])
        self._k += 1
        if self._k >= len(plan):
            self._finish()

    def _publish_frame(self, T_world_cam: np.ndarray) -> None:
        frame = self.camera.render(T_world_cam)
        stamp = self._now()
        self.pub_color.publish(array_to_image(frame.rgb, "rgb8", stamp, CAMERA_FRAME))
        self.pub_depth.publish(array_to_image(frame.depth, "32FC1", stamp, CAMERA_FRAME))
        self.pub_semantic.publish(array_to_image(frame.semantic, "mono16", stamp, CAMERA_FRAME))
        self.pub_info.publish(model_to_camera_info(self.model, stamp, CAMERA_FRAME))
        self.pub_pose.publish(matrix_to_pose_stamped(T_world_cam, stamp, "map"))
        self._publish_odometry(stamp)
        self.frames += 1

    def _publish_odometry(self, stamp) -> None:
        state = BodyState(
            position=np.asarray(self.position, float),
            quaternion=matrix_to_quaternion(self.R_body),
            linear_velocity=np.asarray(self.velocity, float),
            angular_velocity=np.asarray(self.angular_velocity, float),
        )
        self.pub_odom.publish(state_to_odometry(state, stamp, MAP_FRAME, BASE_FRAME))

    def _publish_diagnostics(self) -> None:
        figures = {
            "frames": self.frames,
            "distance_flown": round(self.distance_flown, 4),
            "collisions": self.collisions,
            "trajectories": self.trajectories,
            "rejected": self.rejected,
            "state": "spinning" if self.state == "waiting" else self.state,
        }
        self.pub_diag.publish(figures_to_diagnostics("ap_sim", figures, self._now(), OK,
                                                     f"scene {self.scene.name}"))

    def close(self) -> None:
        """Stop the timers (the node is destroyed by its owner)."""
        for timer in (self.timer, self.diag_timer):
            timer.cancel()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulator node until SIGINT/SIGTERM; ``--ros-args --params-file f.yaml`` works.

    Args:
        argv: command line including ``--ros-args ...`` (None: ``sys.argv``).

    Returns:
        The exit status.
    """
    # One callback group (the node's default): a light executor loses no concurrency.
    return run_nodes([lambda ctx: SimNode(context=ctx)], argv=argv, light=True)


if __name__ == "__main__":
    sys.exit(main())
