"""ROS 2 node ``ap_planner``: the thin wiring of the planner core to topics.

A timer drives a small state machine; callbacks only translate messages and record them:

``waiting`` (for the last trajectory's terminal status, the odometry, the occupancy slice
and, if ``wait_train_steps`` > 0, a mapper diagnostics message received after that status
with ``steps_since_last_frame >= wait_train_steps``, or with ``wait_counts_flight`` that many
steps since the trajectory was sent) -> ``rendering`` (pi only: a
:class:`~ap_planner.render_round.RenderRound` decides the ``/mapper/render/views`` requests,
matches the ``/mapper/render/info`` replies by stamp, retries after ``render_timeout_s`` and
chooses or falls back; the node publishes its requests and feeds it replies and ticks)
-> publish -> ``waiting`` ... -> ``terminated`` (diagnostics say so; no more trajectories).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseArray, PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ap_msgs_py import topics
from ap_msgs_py.camera import camera_info_to_model
from ap_msgs_py.diagnostics import OK, WARN, diagnostics_to_figures, figures_to_diagnostics
from ap_msgs_py.errors import MsgError
from ap_msgs_py.geometry import (
    matrices_to_pose_array,
    odometry_to_state,
    pose_stamped_to_matrix,
    quaternion_to_yaw,
)
from ap_msgs_py.image import image_to_array
from ap_msgs_py.occupancy import occupancy_to_grid
from ap_msgs_py.point_cloud import cloud_to_array
from ap_msgs_py.runtime import declare_config, qos, run_nodes, stamp_to_ns
from ap_msgs_py.status import STATUS_ABORTED, goal_status_to_id, is_terminal
from ap_msgs_py.sync import ExactStampSynchronizer
from ap_msgs_py.trajectory import matrices_to_path, states_to_trajectory

from .baselines import BaselinePlanner, ObservedSlice
from .config import PlannerConfig
from .errors import PlannerError
from .information import MODALITIES, ViewEntropies
from .minsnap import Trajectory
from .planner import (
    IterationRecord,
    PIPlanner,
    TrajectoryBuilder,
    path_poses,
    spin_candidate,
)
from .render_round import RenderRequest, RenderRound, RoundResult

__all__ = ["PlannerNode", "main"]

_MAX_PENDING_FRAMES = 200


def _qos(name: str):
    return qos(topics.topic_spec(name).qos)



def _per_modality(prefix: str, values) -> dict[str, float]:
    """``{prefix}_{modality}`` figures from (4,) values or the column maxima of (N, 4) ones.

    Unscored (nan) entries are ignored; a column that is nan throughout gives nan.
    """
    arr = np.full((1, len(MODALITIES)), np.nan) if values is None else np.atleast_2d(
        np.asarray(values, dtype=np.float64))
    if arr.shape[1:] != (len(MODALITIES),) or len(arr) == 0:
        arr = np.full((1, len(MODALITIES)), np.nan)
    top = np.where(np.isfinite(arr), arr, -np.inf).max(axis=0)
    return {f"{prefix}_{m}": float(v) if np.isfinite(v) else math.nan
            for m, v in zip(MODALITIES, top, strict=True)}

class PlannerNode(Node):
    """Plans the next trajectory whenever the last one has finished (see module docstring)."""

    def __init__(
        self, *, context: Context | None = None, parameter_overrides: Sequence[Any] | None = None
    ) -> None:
        """Declare parameters, build the core planner, wire topics and the timer."""
        super().__init__(
            "ap_planner", context=context, parameter_overrides=list(parameter_overrides or [])
        )
        self.config: PlannerConfig = declare_config(self, PlannerConfig)
        cfg = self.config
        self.pi = PIPlanner(cfg) if cfg.planner == "pi" else None
        self.baseline: BaselinePlanner | None = None
        self.state = "waiting"
        self.expected_id = 0  # the sim's initial spin is trajectory 0
        self.sim_done = False
        self.sim_done_time_ns = 0
        self.stop_reason = ""
        # Wall-clock split of each iteration, published on /diagnostics: waiting for the
        # mapper's training, rendering (waiting for replies), planning compute, and the flight
        # of the previous trajectory.
        self._t_published = time.monotonic()
        self._t_sim_done = time.monotonic()
        self._t_plan_start = time.monotonic()
        self._plan_compute_s = 0.0
        self.timing = {"train_wait_s": 0.0, "render_s": 0.0, "plan_s": 0.0, "flight_s": 0.0,
                       "flight_steps": 0.0, "wait_steps": 0.0}
        self.mapper_steps: int | None = None
        """The mapper's last reported steps since its last frame."""
        self.mapper_total_steps: int | None = None
        """The mapper's last reported train steps in all."""
        self.mapper_steps_time_ns = 0
        self.mapper_frames: int | None = None
        """The mapper's last reported frames received in all (None: not reported)."""
        self._no_frames_since: float | None = None
        """Since when (monotonic) the mapper reports no frame while the planner waits on it."""
        self.respins = 0
        """Spins in place flown again because the mapper had no frame."""
        self._respin_id = 0
        """Trajectory id of the last of them (0: none); like the initial spin, no goal."""
        self._spin_builder = TrajectoryBuilder(cfg.timing, cfg.yaw, cfg.minsnap)
        self._steps_published: int | None = 0  # mapper_total_steps when the trajectory was sent
        self._steps_sim_done = 0  # ... and when its flight ended
        self.grid = None
        self.body = None
        self.camera = None
        self.iteration = 0
        self.last_record: IterationRecord | None = None
        self.errors = 0
        self.fallbacks = 0
        self.aborted = 0
        self.status_timeouts = 0
        self.status_deadline = math.inf
        """Monotonic time by which the expected trajectory's terminal status must come."""
        self.terminated = False
        self._last_id = 0
        self._stall: tuple[str, float, int] = ("", time.monotonic(), 0)
        """(what is waited for, with its progress; since when; warnings given) while waiting."""
        self.stalls = 0
        """Stall warnings given in all."""
        # Rendering state (pi): requests, replies, retries and the choice of one round.
        self.render_round = (
            RenderRound(self.pi, cfg, new_id=self._unique_ns) if self.pi is not None else None
        )
        self._pending_frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

        self.pub_traj = self.create_publisher(
            MultiDOFJointTrajectory, topics.TRAJECTORY, _qos(topics.TRAJECTORY)
        )
        self.pub_path = self.create_publisher(Path, topics.PATH, _qos(topics.PATH))
        self.pub_cand = self.create_publisher(
            MarkerArray, topics.CANDIDATES, _qos(topics.CANDIDATES)
        )
        self.pub_diag = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, _qos(topics.DIAGNOSTICS)
        )
        self.pub_views = self.create_publisher(
            PoseArray, topics.RENDER_VIEWS, _qos(topics.RENDER_VIEWS)
        )
        self.create_subscription(
            OccupancyGrid, topics.OCCUPANCY, self._on_occupancy, _qos(topics.OCCUPANCY)
        )
        self.create_subscription(
            GoalStatus, topics.TRAJECTORY_STATUS, self._on_status, _qos(topics.TRAJECTORY_STATUS)
        )
        self.create_subscription(
            Odometry, topics.ODOMETRY, self._on_odometry, _qos(topics.ODOMETRY)
        )
        self.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, _qos(topics.DIAGNOSTICS)
        )
        self.create_subscription(
            PointCloud2, topics.RENDER_INFO, self._on_render_info, _qos(topics.RENDER_INFO)
        )
        if cfg.planner != "pi":
            self.sync = ExactStampSynchronizer(("depth", "pose"))
            self.create_subscription(
                CameraInfo, topics.CAMERA_INFO, self._on_camera_info, _qos(topics.CAMERA_INFO)
            )
            self.create_subscription(Image, topics.DEPTH, self._on_depth, _qos(topics.DEPTH))
            self.create_subscription(
                PoseStamped, topics.CAMERA_POSE, self._on_pose, _qos(topics.CAMERA_POSE)
            )
        self.timer = self.create_timer(cfg.tick_period_s, self._tick)
        # Diagnostics also go out periodically, so the state is visible while waiting.
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"ap_planner ready: planner={cfg.planner}, {cfg.sampling.n_candidates} candidates x "
            f"{cfg.sampling.n_views} views, wait_train_steps={cfg.wait_train_steps}"
        )

    # ------------------------------------------------------------------ callbacks

    def _on_occupancy(self, msg: OccupancyGrid) -> None:
        try:
            self.grid = occupancy_to_grid(msg)
        except MsgError as err:
            self._error(f"bad occupancy grid: {err}")
            return
        if self.config.planner != "pi" and self.baseline is None:
            observed = ObservedSlice.like(
                self.grid, self.config.flight_height, self.config.baseline
            )
            self.baseline = BaselinePlanner(self.config.planner, observed, self.config)
            for depth, K, T in self._pending_frames:
                observed.integrate(depth, K, T)
            self._pending_frames.clear()

    def _on_status(self, msg: GoalStatus) -> None:
        try:
            tid, status = goal_status_to_id(msg)
        except MsgError as err:
            self._error(f"bad trajectory status: {err}")
            return
        if tid == self.expected_id and is_terminal(status) and not self.sim_done:
            core = self.pi if self.pi is not None else self.baseline
            if status == STATUS_ABORTED and core is not None and tid not in (0, self._respin_id):
                core.guard.trajectory_failed(self.iteration, "the vehicle aborted its trajectory")
                self.aborted += 1
                self.get_logger().warning(
                    f"trajectory {tid} was aborted by the vehicle; its goal is avoided for "
                    f"{self.config.progress.failed_goal_memory} iterations"
                )
            self._flight_ended()

    def _flight_ended(self) -> None:
        self.sim_done = True
        self.sim_done_time_ns = self._now_ns()
        self._t_sim_done = time.monotonic()
        self._steps_sim_done = self.mapper_total_steps or 0

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            self.body = odometry_to_state(msg)
        except MsgError as err:
            self._error(f"bad odometry: {err}")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        mapper = diagnostics_to_figures(msg).get("ap_mapper")
        if mapper and "steps_since_last_frame" in mapper:
            try:
                self.mapper_steps = int(float(mapper["steps_since_last_frame"]))
                total = mapper.get("train_steps")
                if total is not None:
                    self.mapper_total_steps = int(float(total))
                frames = mapper.get("frames")
                if frames is not None:
                    self.mapper_frames = int(float(frames))
            except (ValueError, OverflowError):
                return
            self.mapper_steps_time_ns = self._now_ns()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.camera = camera_info_to_model(msg)
        except MsgError as err:
            self._error(f"bad camera info: {err}")

    def _on_depth(self, msg: Image) -> None:
        self._observe(self.sync.add("depth", stamp_to_ns(msg.header.stamp), msg))

    def _on_pose(self, msg: PoseStamped) -> None:
        self._observe(self.sync.add("pose", stamp_to_ns(msg.header.stamp), msg))

    def _observe(self, pair: dict | None) -> None:
        if pair is None or self.camera is None:
            return
        try:
            depth = np.array(image_to_array(pair["depth"]), dtype=np.float32)
            T = pose_stamped_to_matrix(pair["pose"])
        except MsgError as err:
            self._error(f"bad observation: {err}")
            return
        K = np.asarray(self.camera.K, dtype=np.float64)
        if self.baseline is None:
            if len(self._pending_frames) < _MAX_PENDING_FRAMES:
                self._pending_frames.append((depth, K, T))
            return
        try:
            self.baseline.observed.integrate(depth, K, T)
        except PlannerError as err:
            self._error(f"could not integrate depth image: {err}")

    def _on_render_info(self, msg: PointCloud2) -> None:
        rnd = self.render_round
        if self.state != "rendering" or rnd is None:
            return
        request_id = stamp_to_ns(msg.header.stamp)
        if not rnd.expects(request_id):
            rnd.ignore(request_id)  # stale (re-sent since) or unknown: not even parsed
            return
        try:
            ent = ViewEntropies.from_structured(cloud_to_array(msg).reshape(-1))
            requests = rnd.on_reply(request_id, ent, self._now_ns())
        except (MsgError, PlannerError) as err:
            self._error(f"bad render reply {request_id}: {err}")
            return
        self._render_step(requests)

    # ------------------------------------------------------------------ state machine

    def _tick(self) -> None:
        if self.state == "terminated":
            return
        if self.state == "rendering":
            self._render_step(self.render_round.on_timeout(self._now_ns()))
            return
        if not self.sim_done and time.monotonic() > self.status_deadline:
            self._status_timed_out()
        if self._ready():
            self._stall = ("", time.monotonic(), 0)
            self._plan()
        elif not self._watch_frames():
            self._watch_wait()

    def _waiting_for(self) -> str:
        """What the planner waits for before it can plan ("" while a flight is under way)."""
        if not self.sim_done:
            if math.isfinite(self.status_deadline):
                return ""  # a flight: the status timeout watches it
            return f"the vehicle's status of trajectory {self.expected_id} (the initial spin)"
        if self.body is None:
            return f"odometry on {topics.ODOMETRY}"
        if self.grid is None or (self.config.planner != "pi" and self.baseline is None):
            return f"the occupancy slice on {topics.OCCUPANCY}"
        needed = self._needed_steps()
        if self.mapper_steps is None:
            return f"the mapper's training figures on {topics.DIAGNOSTICS} (none received)"
        return (f"the mapper's training ({self.mapper_steps} of {needed} steps since its last "
                f"frame, {self.mapper_total_steps} in all)")

    def _watch_wait(self) -> None:
        """Warn, then stop, when what the planner waits for makes no progress."""
        cfg = self.config
        # The text names what is waited for and its progress (the trajectory id, the mapper's
        # step counts): a change of text is progress.
        what = self._waiting_for()
        now = time.monotonic()
        last, since, warned = self._stall
        if not what or what != last:
            self._stall = (what, now, 0)
            return
        if now - since < cfg.wait_stall_s * (warned + 1):
            return
        warned += 1
        self._stall = (what, since, warned)
        self.stalls += 1
        text = f"no progress for {now - since:.0f} s waiting for {what}"
        if cfg.wait_stall_limit and warned >= cfg.wait_stall_limit:
            self.get_logger().error(f"{text}: ending the exploration (stop reason stalled)")
            self.terminated, self.stop_reason, self.state = True, "stalled", "terminated"
        else:
            hint = "is the mapper receiving frames? " if "mapper" in what else ""
            self.get_logger().warning(
                f"{text} ({hint}warning {warned} of {cfg.wait_stall_limit or 'unlimited'})"
            )
        self._publish_diagnostics()

    def _watch_frames(self) -> bool:
        """Fly the spin in place again when the mapper, up and reporting, has no frame.

        A frame written before DDS has matched a reader is lost to that reader: behind a proxy,
        or with a slow discovery on a loaded machine, the mapper can miss every frame of the
        initial spin (about a second of wall time on the tiny profile), and a mapper with no
        frame never trains. After ``respin_after_s`` of waiting on such a mapper, the spin is
        flown again from where the body is, at most ``max_respins`` times; the stall watchdog
        ends a run that stays without frames. True when a spin was sent.
        """
        cfg = self.config
        waiting_on_mapper = (
            self.sim_done and self.body is not None and self._needed_steps() > 0
            and self.mapper_frames == 0 and self.mapper_steps_time_ns >= self.sim_done_time_ns
        )
        now = time.monotonic()
        if not waiting_on_mapper:
            self._no_frames_since = None
            return False
        if self._no_frames_since is None:
            self._no_frames_since = now
        if (cfg.respin_after_s <= 0 or self.respins >= cfg.max_respins
                or now - self._no_frames_since < cfg.respin_after_s):
            return False
        self.respins += 1
        self._no_frames_since = None
        start = np.asarray(self.body.position, dtype=np.float64)
        yaw0 = float(quaternion_to_yaw(self.body.quaternion))
        try:
            cand = spin_candidate(
                self._spin_builder, start, yaw0, cfg.sampling.n_views, cfg.sampling.spin_views
            )
        except PlannerError as err:
            self._error(f"could not build a spin in place: {err}")
            return False
        tid = self._send(cand.trajectory, cand.waypoints)
        if tid is not None:
            self._respin_id = tid  # not a goal of the planner: a failure is not remembered
            self.get_logger().warning(
                f"the mapper has no frame {cfg.respin_after_s:g} s after the flight ended "
                f"(lost before its readers were matched, or not reaching it?): flying the spin "
                f"in place again, trajectory {tid} (respin {self.respins} of {cfg.max_respins})"
            )
        return tid is not None

    def _status_timed_out(self) -> None:
        """No terminal status for the expected trajectory: count it as aborted, plan again."""
        self.status_timeouts += 1
        self.get_logger().error(
            f"no status for trajectory {self.expected_id} within {self.config.status_timeout_s}"
            f" s after its end (is the simulator or vehicle running?); counting it as aborted"
        )
        core = self.pi if self.pi is not None else self.baseline
        if core is not None and self.expected_id != self._respin_id:
            core.guard.trajectory_failed(self.iteration, "no status from the vehicle")
        self.status_deadline = math.inf
        self._flight_ended()
        self._publish_diagnostics()

    def _ready(self) -> bool:
        if not self.sim_done or self.body is None:
            return False
        if self.config.planner == "pi" and self.grid is None:
            return False
        if self.config.planner != "pi" and self.baseline is None:
            return False
        needed = self._needed_steps()
        if needed > 0:
            if self.mapper_steps is None or self.mapper_steps_time_ns < self.sim_done_time_ns:
                return False
            # Counted from the trajectory's start only when both counts are known and the
            # mapper's total has not gone back (a restarted mapper counts from its checkpoint
            # or 0): otherwise the steps since the last frame decide, as without the option.
            if (self.config.wait_counts_flight and self.iteration > 0
                    and self.mapper_total_steps is not None and self._steps_published is not None
                    and self.mapper_total_steps >= self._steps_published):
                return self.mapper_total_steps - self._steps_published >= needed
            if self.mapper_steps < needed:
                return False
        return True

    def _needed_steps(self) -> int:
        """Mapper train steps to wait for before this iteration (0: none)."""
        if self.iteration == 0 and self.config.initial_train_steps > 0:
            return self.config.initial_train_steps
        return self.config.wait_train_steps

    def _plan(self) -> None:
        start = np.asarray(self.body.position, dtype=np.float64)
        yaw0 = float(quaternion_to_yaw(self.body.quaternion))
        self._t_plan_start = time.monotonic()
        self.timing["train_wait_s"] = self._t_plan_start - self._t_sim_done
        self.timing["flight_s"] = self._t_sim_done - self._t_published
        # Steps trained while the frames of the flight arrived, and while the planner waited.
        now_steps = self.mapper_total_steps or 0
        sent = self._steps_published
        flight = self._steps_sim_done - sent if sent is not None else 0
        self.timing["flight_steps"] = float(max(0, flight))
        self.timing["wait_steps"] = float(max(0, now_steps - self._steps_sim_done))
        self._plan_compute_s = 0.0
        try:
            if self.pi is not None:
                proposal = self.pi.propose(self.grid, start, yaw0)
                self._plan_compute_s += time.monotonic() - self._t_plan_start
                if proposal.spin_only:
                    self._finish(self.pi.spin_record(proposal))
                    return
                self.state = "rendering"
                self._render_step(self.render_round.start(proposal, self._now_ns()))
            else:
                self._finish(self.baseline.plan(start, yaw0))
        except PlannerError as err:
            self._error(f"planning failed: {err}")

    def _render_step(self, requests: list[RenderRequest]) -> None:
        """Publish the render round's requests; finish the iteration when the round is done."""
        for req in requests:
            if req.replaces is not None:
                self.get_logger().warning(
                    f"render reply {req.replaces} not within {self.config.render_timeout_s} s;"
                    f" retry {req.attempt - 1}/{self.config.render_retries}"
                )
            self.pub_views.publish(matrices_to_pose_array(req.views, req.request_id, "map"))
        if self.render_round.done and self.state == "rendering":
            self._round_finished(self.render_round.result)

    def _round_finished(self, result: RoundResult) -> None:
        """Log and count how the round ended, then finish the iteration with its record."""
        if result.ending == "reference_missing":
            self.get_logger().warning(
                "no reply for the reference views; the termination count is left as it was"
            )
        elif result.ending == "timed_out":
            self.fallbacks += 1
        if result.error:
            self._error(f"scoring failed: {result.error}")
        self._plan_compute_s += result.choose_s
        self._finish(result.record)

    def _finish(self, rec: IterationRecord) -> None:
        total = time.monotonic() - self._t_plan_start
        if self.pi is None:
            self._plan_compute_s = total
        self.timing["plan_s"] = self._plan_compute_s
        self.timing["render_s"] = max(total - self._plan_compute_s, 0.0)
        self.iteration = rec.iteration
        self.last_record = rec
        limit = self.config.max_iterations
        self.terminated = rec.terminated or (limit > 0 and rec.iteration >= limit)
        if self.terminated:
            self.stop_reason = rec.stop_reason if rec.terminated else "max_iterations"
        if rec.warning:
            self.get_logger().warning(f"iteration {rec.iteration}: {rec.warning}")
        self._publish_candidates(rec)
        if self.terminated:
            self.state = "terminated"
            self.get_logger().info(
                f"exploration ended after {rec.iteration} iterations, stop reason "
                f"{self.stop_reason} (low_count {rec.low_count}, no progress for "
                f"{rec.no_progress}); no more trajectories"
            )
            self._publish_diagnostics()
            return
        cand = rec.chosen_candidate
        tid = self._send(rec.trajectory, cand.waypoints)
        if tid is not None:
            self.get_logger().info(
                f"iteration {rec.iteration}: trajectory {tid} ({rec.trajectory.duration:.1f} s) "
                f"to {np.round(cand.goal, 2).tolist()}, score {rec.totals[rec.chosen]:.4g}"
                f"{' nats/s above the floor' if rec.per_second else ''}"
            )

    def _send(self, trajectory: Trajectory, waypoints: np.ndarray) -> int | None:
        """Publish ``trajectory`` (and its path) and wait for its status; its id, or None."""
        try:
            states = trajectory.to_sampled_states(self.config.sample_rate)
            tid = self._unique_ns()
            msg = states_to_trajectory(states, tid, "map")
            path = matrices_to_path(path_poses(waypoints), tid, "map")
        except (MsgError, PlannerError) as err:
            # Nothing was sent, so no status will come: plan again (the watchdog ends a run
            # that keeps failing here).
            self._error(f"could not publish trajectory: {err}")
            self.sim_done = True
            self.state = "waiting"
            return None
        self.expected_id = tid
        self.sim_done = False
        self.state = "waiting"
        self._t_published = time.monotonic()
        self._steps_published = self.mapper_total_steps  # None: not known yet
        self.status_deadline = (
            self._t_published + trajectory.duration + self.config.status_timeout_s
        )
        self.pub_traj.publish(msg)
        self.pub_path.publish(path)
        self._publish_diagnostics()
        return tid

    # ------------------------------------------------------------------ outputs

    def _publish_candidates(self, rec: IterationRecord) -> None:
        totals = np.asarray(rec.totals, dtype=np.float64)
        finite = np.isfinite(totals)
        lo = totals[finite].min() if finite.any() else 0.0
        hi = totals[finite].max() if finite.any() else 1.0
        arr = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])
        for i, cand in enumerate(rec.candidates):
            st = cand.trajectory.sample(np.linspace(0, cand.trajectory.path_duration, 30))
            m = Marker()
            m.header.frame_id = "map"
            m.ns = "candidates"
            m.id = i
            m.type = Marker.LINE_STRIP
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = 0.05 if i == rec.chosen else 0.02
            v = (totals[i] - lo) / (hi - lo) if finite[i] and hi > lo else 0.5
            m.color = ColorRGBA(r=float(v), g=0.2, b=float(1 - v), a=1.0 if finite[i] else 0.4)
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in st.position]
            arr.markers.append(m)
        self.pub_cand.publish(arr)

    def _publish_diagnostics(self) -> None:
        rec = self.last_record
        core = self.pi if self.pi is not None else self.baseline
        scores = rec.modality_scores() if rec is not None else {}
        figures = {
            "iteration": self.iteration,
            "best_pi": float(rec.best_pi) if rec is not None else math.nan,
            "reference_pi": float(rec.reference_pi) if rec is not None else math.nan,
            "pi_rgb": scores.get("rgb", math.nan),
            "pi_depth": scores.get("depth", math.nan),
            "pi_semantic": scores.get("semantic", math.nan),
            "pi_occupancy": scores.get("occupancy", math.nan),
            # Per modality the highest candidate mean and the highest reference-window mean:
            # enough to replay a per-modality termination rule on iterations.csv.
            **_per_modality("max", rec.scores if rec is not None else None),
            **_per_modality("ref", rec.reference_scores if rec is not None else None),
            "low_count": rec.low_count if rec is not None else 0,
            "no_progress_iterations": rec.no_progress if rec is not None else 0,
            "failed_goals": len(core.guard.memory.goals) if core is not None else 0,
            "aborted_trajectories": self.aborted,
            "status_timeouts": self.status_timeouts,
            "terminated": self.terminated,
            "stop_reason": self.stop_reason,
            "planner": self.config.planner,
            "state": self.state,
            "fallbacks": self.fallbacks,
            "errors": self.errors,
            "waiting_for": self._waiting_for() if self.state == "waiting" else "",
            "waiting_s": round(time.monotonic() - self._stall[1], 1) if self._stall[0] else 0.0,
            "stall_warnings": self.stalls,
            "respins": self.respins,
            **{k: round(v, 4) for k, v in self.timing.items()},
        }
        level = WARN if rec is not None and rec.warning else OK
        message = rec.warning if rec is not None else ""
        if self._stall[2]:
            level, message = WARN, f"no progress waiting for {self._waiting_for()}"
        if self.stop_reason == "stalled":
            level, message = WARN, "ended: no progress waiting to plan (see the log)"
        self.pub_diag.publish(
            figures_to_diagnostics("ap_planner", figures, self._now_ns(), level, message)
        )

    # ------------------------------------------------------------------ helpers

    def _error(self, text: str) -> None:
        self.errors += 1
        self.get_logger().error(text)

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _unique_ns(self) -> int:
        self._last_id = max(self._now_ns(), self._last_id + 1)
        return self._last_id


def main(argv: Sequence[str] | None = None) -> int:
    """Run the planner node until SIGINT/SIGTERM; ``--ros-args --params-file f.yaml`` works."""
    # One callback group (the node's default): a light executor loses no concurrency.
    return run_nodes([lambda ctx: PlannerNode(context=ctx)], argv=argv, light=True)


if __name__ == "__main__":
    sys.exit(main())
