"""ROS 2 node `ap_mapper`: observations in, online training thread, render replies, maps out.

Callbacks only translate messages (ap_msgs_py) and call the core (Trainer, information,
freespace). Training runs in a plain thread, and so do renders: a render request is checked
and queued by its callback (bounded queue, stale requests dropped), and the render thread
answers it from a :class:`~ap_mapper.snapshot.RenderSnapshot` of the model, so neither
ingestion, diagnostics, the map publisher nor training waits for a render round.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
import os
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_srvs.srv import Trigger

from ap_mapper.checkpoint import restore_checkpoint, save_checkpoint
from ap_mapper.config import MapperConfig
from ap_mapper.errors import MapperError
from ap_mapper.freespace import (
    VOXEL_DTYPE,
    height_slice,
    occupied_centers,
    occupied_voxels,
)
from ap_mapper.information import information_floors, pixel_entropies, render_information
from ap_mapper.keyframes import Frame
from ap_mapper.snapshot import RenderSnapshot
from ap_mapper.trainer import Trainer
from ap_msgs_py import topics
from ap_msgs_py.camera import CameraModel, camera_info_to_model, scale_intrinsics
from ap_msgs_py.diagnostics import figures_to_diagnostics
from ap_msgs_py.geometry import pose_array_to_matrices, pose_stamped_to_matrix
from ap_msgs_py.image import array_to_image, image_to_array
from ap_msgs_py.occupancy import grid_to_occupancy
from ap_msgs_py.point_cloud import array_to_cloud
from ap_msgs_py.render_info import RENDER_INFO_DTYPE, RenderInfo, render_info_to_cloud
from ap_msgs_py.runtime import declare_config, qos, run_nodes, stamp_to_ns
from ap_msgs_py.sync import ExactStampSynchronizer

INFO_DTYPE = RENDER_INFO_DTYPE
"""Fields of /mapper/render/info (``ap_msgs_py.render_info``, docs/INTERFACES.md)."""

_KEYS = ("color", "depth", "semantic", "pose")
_AWAIT_INFO_FRAMES = 10
"""Paired frames held while no camera info has arrived yet; beyond that the oldest is
dropped (counted and logged)."""
_DROP_REASONS = ("invalid", "stale", "queue_full", "failed")
"""Why a render request was dropped (diagnostics ``dropped_requests_<reason>``)."""
_M_MMAP_THRESHOLD, _M_ARENA_MAX = -3, -8
"""glibc's mallopt parameter numbers (malloc.h)."""


@functools.cache
def _glibc():
    """The process's glibc (ctypes), or None where the C library is another one."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):
        return None
    return libc


def tune_malloc(arena_max: int, mmap_threshold: int = 0) -> dict[str, int]:
    """Set glibc's arena limit and mmap threshold (each 0: left as it is); what was set.

    Threads that start afterwards share ``arena_max`` arenas instead of each taking its own
    (glibc's default allows 8 per core, and each arena keeps the memory freed into it);
    allocations of ``mmap_threshold`` bytes or more are mapped on their own and unmapped
    when freed (a fixed threshold also stops glibc from raising it).
    """
    libc = _glibc()
    done: dict[str, int] = {}
    if libc is None:
        return done
    for name, param, value in (("arena_max", _M_ARENA_MAX, arena_max),
                               ("mmap_threshold", _M_MMAP_THRESHOLD, mmap_threshold)):
        if value > 0 and libc.mallopt(param, int(value)):
            done[name] = int(value)
    return done


def malloc_trim() -> bool:
    """Return freed heap memory to the system (glibc ``malloc_trim(0)``); False elsewhere."""
    libc = _glibc()
    if libc is None:
        return False
    libc.malloc_trim(0)
    return True


class RenderJob(NamedTuple):
    """A render request waiting for the render thread."""

    kind: str
    """'views' (/mapper/render/views) or 'image' (/mapper/render/image/request)."""
    rid: str
    """The request's stamp as text (its id), for logs."""
    stamp: object
    """The request's header stamp (builtin_interfaces/Time), echoed in the reply."""
    stamp_ns: int
    frame_id: str
    T: np.ndarray
    """(B, 4, 4) poses."""
    received: float
    """time.monotonic() when the callback queued it."""


def observation_to_frame(m: dict, cam: CameraModel) -> Frame:
    """A synchronized observation -> a training :class:`Frame` with ``cam``'s intrinsics.

    ``m`` holds the ``color``, ``depth``, ``semantic`` and ``pose`` messages of one stamp;
    ``cam`` is the latest camera_info.

    Raises:
        MapperError: wrong encodings, a non-finite pose or a size other than the camera's.
    """
    rgb = image_to_array(m["color"])
    if m["color"].encoding == "bgr8":
        rgb = rgb[..., ::-1]
    if rgb.ndim != 3 or m["color"].encoding not in ("rgb8", "bgr8"):
        raise MapperError(f"colour must be rgb8/bgr8, got {m['color'].encoding}")
    depth = image_to_array(m["depth"])
    if depth.dtype != np.float32:
        raise MapperError(f"depth must be 32FC1, got {m['depth'].encoding}")
    sem = image_to_array(m["semantic"])
    if sem.dtype != np.uint16:
        raise MapperError(f"semantic must be mono16/16UC1, got {m['semantic'].encoding}")
    T = pose_stamped_to_matrix(m["pose"])
    if not np.all(np.isfinite(T)):
        raise MapperError("camera pose is not finite")
    if depth.shape != (cam.height, cam.width):
        raise MapperError(
            f"depth is {depth.shape[1]}x{depth.shape[0]}, camera_info says "
            f"{cam.width}x{cam.height}"
        )
    return Frame(np.ascontiguousarray(rgb), depth, sem, cam.K, T)


class MapperNode(Node):
    """The mapper: owns one Trainer; see docs/ap_mapper.md for topics and parameters."""

    def __init__(self, *, context=None, parameter_overrides=None) -> None:
        super().__init__("ap_mapper", context=context, parameter_overrides=parameter_overrides)
        self.cfg: MapperConfig = declare_config(self, MapperConfig)
        cfg = self.cfg
        self.malloc_tuning = tune_malloc(cfg.malloc_arena_max, cfg.malloc_mmap_threshold)
        """What tune_malloc set, before the model and the threads allocate (empty: glibc's
        defaults, or not glibc)."""
        torch.set_num_threads(cfg.num_threads)
        self.trainer = Trainer(cfg)
        if cfg.resume and os.path.exists(cfg.checkpoint_path):
            restore_checkpoint(self.trainer, cfg.checkpoint_path)
            self.get_logger().info(
                f"resumed from {cfg.checkpoint_path}: {self.trainer.steps} steps, "
                f"{len(self.trainer.keyframes)} keyframes"
            )
        self.camera = CameraModel.from_hfov(
            cfg.train_width, cfg.train_height, math.radians(cfg.hfov_deg)
        )
        self.have_camera_info = False
        self.sync = ExactStampSynchronizer(_KEYS, queue_size=10)
        self._awaiting_info: deque[dict] = deque()
        """Paired frames that arrived before the first camera info (kept, at most
        ``_AWAIT_INFO_FRAMES``): the info is latched, but on its own topic it can come a
        moment after the first images, and those frames are not to be lost."""
        self.dropped = 0
        self.dropped_requests = 0
        self.dropped_by_reason = dict.fromkeys(_DROP_REASONS, 0)
        """Render requests dropped, by reason (their sum is dropped_requests)."""
        self.requests_received = 0
        self.requests_answered = 0
        self.render_seconds: deque[float] = deque(maxlen=100)
        """Durations of the last renders (snapshot to reply), seconds."""
        self.obs_received = 0
        """Observation messages (colour, depth, class, pose) handed to the synchronizer."""
        self.frames_overflow = 0
        """Paired frames dropped because the ingestion queue was full (also in dropped)."""
        self._ingest_queue: deque[dict] = deque()
        self._ingest_cv = threading.Condition()
        self._ingest_busy = False
        self._drop_lock = threading.Lock()
        self._save_lock = threading.Lock()
        self._queue: deque[RenderJob] = deque()
        self._queue_cv = threading.Condition()
        self._rendering: RenderJob | None = None
        self.snapshot = RenderSnapshot(self.trainer)
        self.last_floors: list[float] = []
        ingest = MutuallyExclusiveCallbackGroup()
        render = MutuallyExclusiveCallbackGroup()
        save = MutuallyExclusiveCallbackGroup()
        diag = MutuallyExclusiveCallbackGroup()
        sensor = qos("sensor", depth=self.cfg.obs_queue_depth)
        self.create_subscription(Image, topics.COLOR, lambda m: self._on_obs("color", m),
                                 sensor, callback_group=ingest)
        self.create_subscription(Image, topics.DEPTH, lambda m: self._on_obs("depth", m),
                                 sensor, callback_group=ingest)
        self.create_subscription(Image, topics.SEMANTIC, lambda m: self._on_obs("semantic", m),
                                 sensor, callback_group=ingest)
        self.create_subscription(PoseStamped, topics.CAMERA_POSE,
                                 lambda m: self._on_obs("pose", m), sensor,
                                 callback_group=ingest)
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._on_camera_info,
                                 qos("latched"), callback_group=ingest)
        self.create_subscription(PoseArray, topics.RENDER_VIEWS, self._on_views,
                                 qos("reliable"), callback_group=render)
        self.create_subscription(PoseStamped, topics.RENDER_IMAGE_REQUEST, self._on_image,
                                 qos("reliable"), callback_group=render)
        self.info_pub = self.create_publisher(PointCloud2, topics.RENDER_INFO, qos("reliable"))
        rel = qos("reliable")
        self.image_pubs = {
            k: self.create_publisher(Image, name, rel) for k, name in (
                ("color", topics.RENDER_IMAGE_COLOR), ("depth", topics.RENDER_IMAGE_DEPTH),
                ("semantic", topics.RENDER_IMAGE_SEMANTIC),
                ("uncertainty", topics.RENDER_IMAGE_UNCERTAINTY),
            )
        }
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid

        self.occ_pub = self.create_publisher(OccupancyGrid, topics.OCCUPANCY, qos("latched"))
        self.vox_pub = self.create_publisher(PointCloud2, topics.VOXELS, qos("latched"))
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, rel)
        self.create_service(Trigger, topics.SAVE_CHECKPOINT, self._on_save, callback_group=save)
        # Own group: diagnostics stay fresh while a checkpoint is saved on request.
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics,
                          callback_group=diag)
        if cfg.malloc_trim_period_s > 0 and _glibc() is not None:
            self.create_timer(cfg.malloc_trim_period_s, malloc_trim, callback_group=diag)
        self._rate_mark = (time.monotonic(), self.trainer.steps)
        self.steps_per_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._train_loop, name="ap_mapper_train",
                                        daemon=True)
        if cfg.train_enabled:
            self._thread.start()
        self._render_thread = threading.Thread(target=self._render_loop,
                                               name="ap_mapper_render", daemon=True)
        self._render_thread.start()
        # Frames are decoded, downsampled, stored and marked on a thread of their own: the
        # executor's callbacks stay short, so under a flood of frames the diagnostics timer
        # and render requests are not queued behind seconds of ingestion.
        self._ingest_thread = threading.Thread(target=self._ingest_loop,
                                               name="ap_mapper_ingest", daemon=True)
        self._ingest_thread.start()
        # The maps (occupancy slice, voxels) and periodic checkpoints are built on a thread of
        # their own, not in executor callbacks: the node's callbacks stay short, and it spins
        # on the light executor (see main()).
        self._maps_thread = threading.Thread(target=self._maps_loop, name="ap_mapper_maps",
                                             daemon=True)
        self._maps_thread.start()
        self.get_logger().info(
            f"ap_mapper on {self.trainer.device}: {len(cfg.member_widths)} members, bounds "
            f"{cfg.bounds_min}..{cfg.bounds_max}, keyframes {cfg.train_width}x{cfg.train_height}"
        )

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop the worker threads (called before destroy_node).

        Frames already received are integrated first (for at most 2 s), so a checkpoint the
        launcher saves afterwards holds them.
        """
        self.flush_ingest(2.0)
        self._stop.set()
        with self._queue_cv:
            self._queue_cv.notify_all()
        with self._ingest_cv:
            self._ingest_cv.notify_all()
        for thread in (self._thread, self._render_thread, self._maps_thread,
                       self._ingest_thread):
            if thread.is_alive():
                thread.join(timeout=10.0)

    def _maps_loop(self) -> None:
        """The maps every ``publish_period_s``, a checkpoint every ``checkpoint_period_s``."""
        cfg = self.cfg
        periodic = cfg.checkpoint_period_s > 0 and bool(cfg.checkpoint_path)
        now = time.monotonic()
        next_maps, next_save = now + cfg.publish_period_s, now + cfg.checkpoint_period_s
        while True:
            due = min(next_maps, next_save) if periodic else next_maps
            if self._stop.wait(max(0.0, due - time.monotonic())):
                return
            now = time.monotonic()
            try:
                if now >= next_maps:
                    next_maps = now + cfg.publish_period_s
                    self._publish_maps()
                if periodic and now >= next_save:
                    next_save = now + cfg.checkpoint_period_s
                    self._periodic_checkpoint()
            except Exception as err:  # noqa: BLE001 -- keep publishing, report it
                self.get_logger().error(f"map publication failed: {err!r}",
                                        throttle_duration_sec=30.0)

    def _train_loop(self) -> None:
        torch.set_num_threads(self.cfg.num_threads)
        while not self._stop.is_set():
            if len(self.trainer.keyframes) == 0:
                self._stop.wait(0.05)
                continue
            try:
                self.trainer.step()
            except Exception as err:  # noqa: BLE001 -- keep training alive, report once per error
                self.get_logger().error(f"training step failed: {err!r}")
                self._stop.wait(1.0)

    # ------------------------------------------------------------------ ingestion
    def _drop(self, what: str, why: str, request: bool = False,
              reason: str = "invalid") -> None:
        with self._drop_lock:
            if request:
                self.dropped_requests += 1
                self.dropped_by_reason[reason] += 1
            else:
                self.dropped += 1
        self.get_logger().warning(f"dropped {what}: {why}")

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.camera = camera_info_to_model(msg)
            self.have_camera_info = True
        except ValueError as err:
            self._drop("camera_info", str(err))
            return
        while self._awaiting_info:
            self._enqueue_frame(self._awaiting_info.popleft())

    def _on_obs(self, key: str, msg) -> None:
        with self._drop_lock:
            self.obs_received += 1
        before = self.sync.dropped_stale + self.sync.dropped_unmatched
        matched = self.sync.add(key, stamp_to_ns(msg.header.stamp), msg)
        lost = self.sync.dropped_stale + self.sync.dropped_unmatched - before
        if lost > 0:
            self._drop(f"{lost} unpaired observation message(s)",
                       "no exact-stamp partner on the other observation topics")
        if matched is None:
            return
        if not self.have_camera_info:
            if len(self._awaiting_info) >= _AWAIT_INFO_FRAMES:
                old = self._awaiting_info.popleft()["depth"].header.stamp
                self._drop(f"frame at {old.sec}.{old.nanosec:09d}",
                           f"no {topics.CAMERA_INFO} received yet (intrinsics unknown) after "
                           f"{_AWAIT_INFO_FRAMES} frames")
            self._awaiting_info.append(matched)
            return
        self._enqueue_frame(matched)

    def _enqueue_frame(self, matched: dict) -> None:
        """Queue a paired frame for the ingestion thread (the oldest gives way when full)."""
        old = None
        with self._ingest_cv:
            if len(self._ingest_queue) >= self.cfg.ingest_queue_size:
                old = self._ingest_queue.popleft()
            self._ingest_queue.append(matched)
            self._ingest_cv.notify_all()
        if old is not None:
            with self._drop_lock:
                self.dropped += 1
                self.frames_overflow += 1
                n = self.frames_overflow
            stamp = old["depth"].header.stamp
            self.get_logger().warning(
                f"dropped frame at {stamp.sec}.{stamp.nanosec:09d}: ingestion queue full "
                f"({self.cfg.ingest_queue_size} waiting), frames arrive faster than they are "
                f"integrated; the oldest gives way ({n} so far, frames_overflow)",
                throttle_duration_sec=5.0)

    def _wait_for_work(self, queue: deque, cv: threading.Condition) -> bool:
        """Under ``cv``: wait until ``queue`` holds an item (True) or the node stops (False)."""
        while not queue and not self._stop.is_set():
            cv.wait(0.5)
        return not self._stop.is_set()

    def _ingest_loop(self) -> None:
        while True:
            with self._ingest_cv:
                if not self._wait_for_work(self._ingest_queue, self._ingest_cv):
                    return
                matched = self._ingest_queue.popleft()
                self._ingest_busy = True
            try:
                self._ingest(matched)
            except Exception as err:  # noqa: BLE001 -- keep ingesting, count the frame
                stamp = matched["depth"].header.stamp
                self._drop(f"frame at {stamp.sec}.{stamp.nanosec:09d}",
                           f"ingestion failed: {err!r}")
            finally:
                with self._ingest_cv:
                    self._ingest_busy = False
                    self._ingest_cv.notify_all()

    def flush_ingest(self, timeout_s: float) -> bool:
        """Wait until every queued frame is integrated (at most ``timeout_s``); True if so."""
        deadline = time.monotonic() + timeout_s
        with self._ingest_cv:
            while self._ingest_queue or self._ingest_busy:
                left = deadline - time.monotonic()
                if left <= 0 or not self._ingest_thread.is_alive():
                    return False
                self._ingest_cv.wait(left)
        return True

    def _ingest(self, matched: dict) -> None:
        stamp = matched["depth"].header.stamp
        try:
            frame = self._to_frame(matched)
            self.trainer.add_frame(frame, stamp_to_ns(stamp))
        except (MapperError, ValueError) as err:
            self._drop(f"frame at {stamp.sec}.{stamp.nanosec:09d}", str(err))

    def _to_frame(self, m: dict) -> Frame:
        if not self.have_camera_info:
            raise MapperError(f"no {topics.CAMERA_INFO} received yet (intrinsics unknown)")
        return observation_to_frame(m, self.camera)

    # ------------------------------------------------------------------ render requests
    def _on_views(self, msg: PoseArray) -> None:
        rid = f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
        with self._drop_lock:
            self.requests_received += 1
        n = len(msg.poses)
        if n == 0 or n > self.cfg.max_views:
            self._drop(f"render request {rid}",
                       f"{n} poses (expected 1..{self.cfg.max_views})", request=True)
            return
        try:
            T = pose_array_to_matrices(msg)
            if not np.all(np.isfinite(T)):
                raise MapperError("non-finite pose")
        except (MapperError, ValueError) as err:
            self._drop(f"render request {rid}", str(err), request=True)
            return
        self._enqueue(RenderJob("views", rid, msg.header.stamp, stamp_to_ns(msg.header.stamp),
                                msg.header.frame_id or self.cfg.frame_id, T, time.monotonic()))

    def _on_image(self, msg: PoseStamped) -> None:
        rid = f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
        with self._drop_lock:
            self.requests_received += 1
        try:
            T = pose_stamped_to_matrix(msg)
            if not np.all(np.isfinite(T)):
                raise MapperError("non-finite pose")
        except (MapperError, ValueError) as err:
            self._drop(f"image request {rid}", str(err), request=True)
            return
        self._enqueue(RenderJob("image", rid, msg.header.stamp, stamp_to_ns(msg.header.stamp),
                                msg.header.frame_id or self.cfg.frame_id, T[None],
                                time.monotonic()))

    def _age_s(self, job: RenderJob) -> float:
        return (self.get_clock().now().nanoseconds - job.stamp_ns) * 1e-9

    def _drop_if_stale(self, job: RenderJob, when: str) -> bool:
        """Drop ``job`` (counted, logged) when its stamp is older than cfg.render_max_age_s."""
        limit = self.cfg.render_max_age_s
        age = self._age_s(job)
        if limit <= 0 or age <= limit:
            return False
        self._drop(f"{job.kind} request {job.rid}",
                   f"stale {when}: stamped {age:.1f} s ago, more than render_max_age_s "
                   f"{limit:g} s (its requester has given up on it)",
                   request=True, reason="stale")
        return True

    def _enqueue(self, job: RenderJob) -> None:
        if self._drop_if_stale(job, "on arrival"):
            return
        with self._queue_cv:
            if len(self._queue) >= self.cfg.render_queue_size:
                old = self._queue.popleft()
                self._drop(f"{old.kind} request {old.rid}",
                           f"render queue full ({self.cfg.render_queue_size} waiting): the "
                           f"oldest gives way to {job.kind} request {job.rid}",
                           request=True, reason="queue_full")
            self._queue.append(job)
            self._queue_cv.notify()

    def _render_loop(self) -> None:
        torch.set_num_threads(self.cfg.num_threads)
        while not self._stop.is_set():
            with self._queue_cv:
                if not self._wait_for_work(self._queue, self._queue_cv):
                    return
                job = self._queue.popleft()
                self._rendering = job
            try:
                if not self._drop_if_stale(job, "when its turn came"):
                    self._serve(job)
            except Exception as err:  # noqa: BLE001 -- keep answering, report the request
                if self._stop.is_set():  # shutting down: publishers may be gone
                    return
                self._drop(f"{job.kind} request {job.rid}", f"render failed: {err!r}",
                           request=True, reason="failed")
            finally:
                self._rendering = None

    def _serve(self, job: RenderJob) -> None:
        """Render one request on a fresh snapshot (one round, one model) and publish it."""
        t0 = time.monotonic()
        try:
            self.snapshot.take()
            if job.kind == "views":
                self._serve_views(job)
            else:
                self._serve_image(job)
        except (MapperError, ValueError) as err:
            self._drop(f"{job.kind} request {job.rid}", str(err), request=True)
            return
        with self._drop_lock:
            self.requests_answered += 1
            self.render_seconds.append(time.monotonic() - t0)

    def _serve_views(self, job: RenderJob) -> None:
        w, h = self.cfg.render_width, self.cfg.render_height
        K = scale_intrinsics(self.camera, w, h)
        # With pixel_floor_quantile, stored keyframes rendered on the same snapshot set the
        # per-pixel floor every view of the request is scored above.
        floors = information_floors(self.snapshot, w, h, K)
        if floors is not None:
            self.last_floors = [round(float(f), 4) for f in floors]
        info = render_information(self.snapshot, job.T, w, h, K, floors=floors)
        cloud = render_info_to_cloud(
            RenderInfo(job.T[:, :3, 3], *info.entropies()), job.stamp, job.frame_id
        )
        self.info_pub.publish(cloud)

    def _serve_image(self, job: RenderJob) -> None:
        w, h = self.cfg.image_width, self.cfg.image_height
        Ks = scale_intrinsics(self.camera, w, h)
        r = self.snapshot.render_views(job.T, w, h, Ks)
        r_info = self.snapshot.render_views(job.T, w, h, Ks, information=True)
        ent = pixel_entropies(r_info, min_rgb_var=self.cfg.min_rgb_var,
                              min_depth_var=self.cfg.min_depth_var)
        pi = ent.total_information()[0]
        rgb = (r.rgb.mean(0)[0].clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
        depth = r.depth.mean(0)[0].numpy().astype(np.float32)
        sem = r.semantic.mean(0)[0].argmax(-1).numpy().astype(np.uint16)
        stamp, frame = job.stamp, job.frame_id
        self.image_pubs["color"].publish(array_to_image(rgb, "rgb8", stamp, frame))
        self.image_pubs["depth"].publish(array_to_image(depth, "32FC1", stamp, frame))
        self.image_pubs["semantic"].publish(array_to_image(sem, "mono16", stamp, frame))
        self.image_pubs["uncertainty"].publish(
            array_to_image(pi.numpy().astype(np.float32), "32FC1", stamp, frame)
        )

    # ------------------------------------------------------------------ periodic outputs
    def _publish_diagnostics(self) -> None:
        now, steps = time.monotonic(), self.trainer.steps
        t0, s0 = self._rate_mark
        if now - t0 > 0:
            self.steps_per_s = (steps - s0) / (now - t0)
        self._rate_mark = (now, steps)
        stats = self.trainer.last_stats
        sync = self.sync.counters()
        with self._drop_lock:  # the render thread appends under it
            secs = list(self.render_seconds)
        figures = {
            "train_steps": steps,
            "steps_since_last_frame": self.trainer.steps_since_last_frame(),
            "frames": self.trainer.frames,
            "keyframes": len(self.trainer.keyframes),
            "dropped": self.dropped,
            "frames_overflow": self.frames_overflow,
            "ingest_queue": len(self._ingest_queue),
            "dropped_requests": self.dropped_requests,
            **{f"dropped_requests_{k}": v for k, v in self.dropped_by_reason.items()},
            "requests_received": self.requests_received,
            "requests_answered": self.requests_answered,
            "render_queue": len(self._queue),
            "rendering": self._rendering.rid if self._rendering is not None else "",
            "render_s_last": round(secs[-1], 3) if secs else "",
            "render_s_mean": round(sum(secs) / len(secs), 3) if secs else "",
            "snapshot_step": self.snapshot.steps,
            # Per-pixel information floors of the last request (rgb, depth, semantic,
            # occupancy; nats), empty when pixel_floor_quantile is off.
            "pixel_floors": " ".join(f"{f:g}" for f in self.last_floors),
            "malloc_arena_max": self.malloc_tuning.get("arena_max", 0),
            "malloc_mmap_threshold": self.malloc_tuning.get("mmap_threshold", 0),
            # received = paired + dropped + pending, message by message (test/test_faults.py)
            "obs_received": self.obs_received,
            "obs_paired": len(_KEYS) * sync.matched,
            "obs_dropped": sync.dropped_stale + sync.dropped_unmatched,
            "obs_pending": self.sync.pending_messages,
            "loss": stats.loss,
            "loss_rgb": stats.rgb,
            "loss_depth": stats.depth,
            "loss_semantic": stats.semantic,
            "steps_per_s": round(self.steps_per_s, 2),
            "device": self.trainer.device,
        }
        stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(figures_to_diagnostics("ap_mapper", figures, stamp))

    def _publish_maps(self) -> None:
        tr, cfg = self.trainer, self.cfg
        vox = tr.planning_voxels()
        stamp = self.get_clock().now().to_msg()
        try:
            grid = height_slice(vox, cfg.flight_height, cfg.slice_half_height)
        except MapperError as err:
            self.get_logger().error(f"no occupancy slice: {err}")
            return
        self.occ_pub.publish(grid_to_occupancy(grid, stamp, cfg.frame_id))
        centers = occupied_centers(vox)
        classes = None
        if len(centers):
            with tr.lock:
                classes = tr.ensemble.class_at(torch.as_tensor(centers)).numpy()
        cloud = occupied_voxels(vox, classes)
        assert cloud.dtype == VOXEL_DTYPE
        self.vox_pub.publish(array_to_cloud(cloud, stamp, cfg.frame_id))

    def save(self) -> str:
        """Save a checkpoint to cfg.checkpoint_path; returns the path."""
        if not self.cfg.checkpoint_path:
            raise MapperError("checkpoint_path is empty: set the parameter to save checkpoints")
        # Frames received before the save are in it (unless ingestion is seconds behind).
        self.flush_ingest(5.0)
        with self._save_lock:  # a request and the periodic save write the same file
            return str(save_checkpoint(self.trainer, self.cfg.checkpoint_path))

    def _on_save(self, request: Trigger.Request, response: Trigger.Response):
        try:
            path = self.save()
            response.success, response.message = True, f"saved {path} at step {self.trainer.steps}"
        except (MapperError, OSError) as err:
            response.success, response.message = False, str(err)
        return response

    def _periodic_checkpoint(self) -> None:
        try:
            self.save()
        except (MapperError, OSError) as err:
            self.get_logger().error(f"periodic checkpoint failed: {err}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the mapper until SIGINT/SIGTERM; `--ros-args --params-file f.yaml` works.

    Returns:
        The exit status.
    """
    # One light executor thread: training, renders, ingestion, maps and periodic checkpoints
    # have their own threads, so what runs in callbacks is pairing messages, queuing frames
    # and render requests, diagnostics and a checkpoint on request (its seconds are covered
    # by obs_queue_depth).
    # A multi-threaded executor cost a sixth of the mapper's CPU in flight (session 8).
    return run_nodes([lambda ctx: MapperNode(context=ctx)], argv=argv, light=True)


__all__ = ["MapperNode", "main", "observation_to_frame", "scale_intrinsics"]
