"""One exploration run: nodes up, watched until done, final training, checkpoint, nodes down."""

from __future__ import annotations

import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, MultiThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ap_msgs_py.runtime import light_executor
from launch_scripts.monitor import IterationEvent, RunMonitor
from launch_scripts.supervisor import Supervisor

__all__ = ["STOP_REASONS", "ExplorationSession", "Outcome"]

STOP_REASONS = (
    "rule", "distance_budget", "wall_budget", "max_iterations", "stuck", "stalled",
    "node_died", "interrupted",
)
"""Why a run's exploration ended: the planner's termination rule; the distance or wall-time
budget; the iteration limit (launcher's or planner's); the planner found no way to make
progress; the planner waited to plan without progress (e.g. a mapper without frames never
trained); a node died (or never came up); the user interrupted it."""

_PACKAGES = {"ap_sim": "ap_sim", "ap_mapper": "ap_mapper", "ap_planner": "ap_planner"}
_BRIDGE = "foxglove_bridge"
_SNAPSHOT_TIMEOUT_S = 60.0
"""A snapshot save the mapper has not answered by then is given up (and said so)."""


@dataclass
class Outcome:
    """How the exploration phase ended."""

    failed: bool = False
    """A node died or never came up; ``reason`` names it."""
    reason: str = ""
    """Why the exploration stopped (termination rule, budget, failure, interrupt), for people."""
    stop_reason: str = ""
    """The same as one word (:data:`STOP_REASONS`)."""
    wall_s: float = 0.0
    """Seconds from start to the checkpoint."""
    checkpoint: Path | None = None
    """The mapper's final checkpoint, if it was saved."""
    snapshots: list[tuple[float, float, Path]] = field(default_factory=list)
    """``(target_m, distance_m, path)`` per checkpoint saved when the flown distance first
    reached a ``run.snapshot_distances_m`` target (``distance_m``: flown when it was asked)."""


@dataclass
class RunData:
    """What the session collected for the evaluation."""

    events: list[IterationEvent] = field(default_factory=list)
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    """(N, 4): t seconds, x, y, z metres of the flown path."""
    monitor: RunMonitor | None = None


class ExplorationSession:
    """Runs the node graph for one exploration (see :func:`launch_scripts.explore.main`)."""

    def __init__(
        self,
        *,
        scene: Any,
        run_dir: Path,
        params: dict[str, dict[str, Any]],
        params_file: Path,
        settings: Any,
        single_process: bool,
        planner: str,
        progress: bool = True,
        foxglove: tuple[str, int] | None = None,
        bag_dir: Path | None = None,
        log_dir: Path | None = None,
        remaps: dict[str, list[str]] | None = None,
    ) -> None:
        """Prepare a run; nothing starts until :meth:`run`.

        ``foxglove=(host, port)`` also runs the Foxglove bridge (launch_scripts.foxglove_bridge)
        as a supervised child; its death is reported but does not stop the run.
        """
        self.scene = scene
        self.run_dir = Path(run_dir)
        # A resumed run writes bag-resume-N/ and logs-resume-N/ (launch_scripts/resume.py).
        self.bag_dir = Path(bag_dir) if bag_dir is not None else self.run_dir / "bag"
        self.log_dir = Path(log_dir) if log_dir is not None else self.run_dir / "logs"
        self.remaps = dict(remaps or {})
        """Node name -> ``FROM:=TO`` topic remappings passed to that node's process."""
        self.params = params
        self.params_file = params_file
        self.settings = settings
        self.single_process = single_process
        self.planner = planner
        self.progress = progress
        self.foxglove = foxglove
        self.data = RunData()
        self.outcome = Outcome()
        from ap_sim.ground_truth import STRUCTURAL_CLASSES, ground_truth_objects

        self.ignore_classes = tuple(
            i for i, n in enumerate(scene.class_names) if n in STRUCTURAL_CLASSES
        )
        """Class ids never reported as objects (scene structure: walls, floor, ...)."""
        self.n_objects = len(ground_truth_objects(scene))
        """Ground-truth objects to localize."""

    # ------------------------------------------------------------------ progress
    def _objects_found(self, monitor: RunMonitor) -> int:
        from ap_sim.ground_truth import score_objects

        dets = monitor.detections(self.ignore_classes)
        score = score_objects(
            [(d.class_id, d.centroid) for d in dets], self.scene, self.settings.match_radius_m
        )
        return len(score.found)

    def _print_iteration(self, monitor: RunMonitor, event: IterationEvent) -> None:
        found = self._objects_found(monitor)
        event.planner["objects_found"] = str(found)
        if not self.progress:
            return
        p = event.planner

        def f(key: str) -> str:
            try:
                return f"{float(p[key]):.3f}"
            except (KeyError, ValueError):
                return "-"

        print(
            f"iter {event.iteration:3d} | dist {event.distance_m:6.1f} m | objects "
            f"{found:2d}/{self.n_objects} | PI {f('best_pi')} ref {f('reference_pi')} "
            f"(rgb {f('pi_rgb')} depth {f('pi_depth')} sem {f('pi_semantic')} "
            f"occ {f('pi_occupancy')}) | steps "
            f"{event.train_steps:6d} | {event.elapsed_s:6.1f} s",
            flush=True,
        )

    # ------------------------------------------------------------------ run
    def run(self, interrupted: threading.Event) -> Outcome:
        """Start everything, watch until done, save the checkpoint, stop everything."""
        context = Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        # The monitor and the recorder each on a light executor and thread of their own: the
        # monitor's object map must not hold up the recorder, and a multi-threaded executor
        # costs 4-8x the CPU per message (bench_executor.py), taken from the mapper's training.
        executors: list[Executor] = []
        lo, hi = self.scene.bounds
        monitor_box: list[RunMonitor] = []
        monitor = RunMonitor(
            bounds_min=lo,
            bounds_max=hi,
            n_classes=len(self.scene.class_names),
            voxel_size=self.settings.object_voxel_size,
            on_iteration=lambda ev: self._print_iteration(monitor_box[0], ev),
            context=context,
        )
        monitor_box.append(monitor)
        executors.append(light_executor(context))
        executors[-1].add_node(monitor)
        recorder = None
        if self.settings.record:
            from launch_scripts.recorder import RecorderError, RecorderNode

            try:
                recorder = RecorderNode(out_dir=self.bag_dir, context=context)
                executors.append(light_executor(context))
                executors[-1].add_node(recorder)
            except RecorderError as err:  # the run goes on; only the bag is missing
                print(f"recorder: error: {err}; the run goes on without a bag", flush=True)
        supervisor = Supervisor(log_dir=self.log_dir)
        inproc: _InProcessNodes | None = None
        spin_stop = threading.Event()

        def _spin(executor: Executor) -> None:
            while context.ok() and not spin_stop.is_set():
                executor.spin_once(timeout_sec=0.05)

        spinners = [threading.Thread(target=_spin, args=(ex,), name=f"{name}-spin", daemon=True)
                    for ex, name in zip(executors, ("monitor", "recorder"), strict=False)]
        for spinner in spinners:
            spinner.start()
        t0 = time.monotonic()
        try:
            if self.foxglove is not None:
                host, port = self.foxglove
                supervisor.start(_BRIDGE, ["python", "-m", "launch_scripts.foxglove_bridge",
                                           "--host", str(host), "--port", str(int(port))])
            if self.single_process:
                inproc = _InProcessNodes(self.params)
                inproc.start()
            else:
                for node, package in _PACKAGES.items():
                    supervisor.start(
                        node,
                        ["python", "-m", package, "--ros-args", "--params-file",
                         str(self.params_file),
                         *(a for r in self.remaps.get(node, []) for a in ("-r", r))],
                    )
            self._watch(monitor, supervisor, inproc, interrupted, t0)
            if not self.outcome.failed and not interrupted.is_set():
                self._finish(monitor, supervisor, inproc, interrupted)
        finally:
            self.outcome.wall_s = time.monotonic() - t0
            codes = supervisor.stop_all()
            if inproc is not None:
                inproc.stop()
            spin_stop.set()
            for spinner in spinners:
                spinner.join(timeout=5.0)
            if recorder is not None:
                self._close_recorder(recorder)
            self.data.events = list(monitor.events)
            self.data.path = np.asarray(monitor.path, dtype=np.float64).reshape(-1, 4)
            self.data.monitor = monitor
            for executor in executors:
                executor.shutdown(timeout_sec=1.0)
            for node in (monitor, recorder):
                if node is not None:
                    node.destroy_node()
            context.try_shutdown()
            if codes and self.progress:
                print(f"nodes stopped: {codes}", flush=True)
        return self.outcome

    def _close_recorder(self, recorder: Any) -> None:
        from launch_scripts.recorder import RecorderError

        try:
            stats = recorder.close()
            name = "bag_stats.txt" if self.bag_dir.name == "bag" else f"{self.bag_dir.name}.txt"
            (self.run_dir / name).write_text(str(stats) + "\n")
        except (RecorderError, OSError) as err:  # reported when it happened; again at the end
            print(f"recorder: error: {err}", flush=True)

    def _fail(self, reason: str) -> None:
        self.outcome.failed = True
        self.outcome.reason = reason
        self.outcome.stop_reason = "node_died"

    def _stop(self, stop_reason: str, reason: str) -> None:
        self.outcome.stop_reason = stop_reason
        self.outcome.reason = reason

    def _check_children(
        self, supervisor: Supervisor, inproc: _InProcessNodes | None
    ) -> bool:
        dead = supervisor.poll()
        if dead is not None and dead.name == _BRIDGE:  # a viewer never stops the run
            print(f"warning: the Foxglove bridge stopped: {dead.describe()}", flush=True)
            supervisor.stop(_BRIDGE)
            dead = supervisor.poll()
        if dead is not None:
            tail = supervisor.log_tail(dead.name)
            self._fail(dead.describe() + (f"\n--- last lines ---\n{tail}" if tail else ""))
            return False
        if inproc is not None and inproc.error is not None:
            self._fail(f"in-process nodes failed: {inproc.error}")
            return False
        return True

    def _watch(
        self,
        monitor: RunMonitor,
        supervisor: Supervisor,
        inproc: _InProcessNodes | None,
        interrupted: threading.Event,
        t0: float,
    ) -> None:
        s = self.settings
        started = False
        targets = sorted(float(d) for d in getattr(s, "snapshot_distances_m", ()) or ())
        pending: tuple[float, float, Any, float] | None = None
        while True:
            if interrupted.is_set():
                self._stop("interrupted", "interrupted by the user")
                return
            time.sleep(0.1)
            if not self._check_children(supervisor, inproc):
                return
            elapsed = time.monotonic() - t0
            if not started:
                started = all(n in monitor.figures for n in _PACKAGES)
                if not started and elapsed > s.startup_timeout_s:
                    missing = [n for n in _PACKAGES if n not in monitor.figures]
                    self._fail(
                        f"nodes {missing} published no /diagnostics within "
                        f"{s.startup_timeout_s:.0f} s"
                    )
                    return
                continue
            if monitor.text("ap_planner", "terminated") == "true":
                why = monitor.text("ap_planner", "stop_reason") or "rule"
                if why.startswith("max_iterations"):
                    why = "max_iterations"
                if why not in STOP_REASONS:
                    why = "rule"
                self._stop(why, _PLANNER_STOPS.get(why, f"planner stopped: {why}"))
                return
            distance = monitor.figure("ap_sim", "distance_flown", 0.0)
            pending = self._snapshot(monitor, targets, pending, distance)
            if s.distance_budget_m > 0 and distance >= s.distance_budget_m:
                self._stop(
                    "distance_budget", f"distance budget of {s.distance_budget_m:.1f} m reached"
                )
                return
            if len(monitor.events) >= s.max_iterations:
                self._stop("max_iterations", f"{s.max_iterations} iterations reached")
                return
            if elapsed > s.max_wall_s:
                self._stop("wall_budget", f"wall-time budget of {s.max_wall_s:.0f} s reached")
                return

    def _snapshot(
        self, monitor: RunMonitor, targets: list[float],
        pending: tuple[float, float, Any, float] | None, distance: float,
    ) -> tuple[float, float, Any, float] | None:
        """Save the mapper's checkpoint once per distance target reached (never blocks).

        The save request is asynchronous; when its reply says it succeeded the checkpoint is
        copied to ``checkpoint_at_<target>m.pt`` (the mapper keeps overwriting its own). A
        failed save, or one unanswered after ``_SNAPSHOT_TIMEOUT_S``, is reported and the target
        dropped: the final checkpoint still comes.
        """
        if pending is not None:
            target, flown, future, asked = pending
            if not future.done():
                if time.monotonic() - asked < _SNAPSHOT_TIMEOUT_S:
                    return pending
                print(f"warning: snapshot at {target:g} m not saved: the mapper did not "
                      f"answer within {_SNAPSHOT_TIMEOUT_S:.0f} s", flush=True)
                future.cancel()
                return None
            source = Path(self.params["ap_mapper"]["checkpoint_path"])
            failure = "no reply"
            try:
                result = future.result()
            except Exception as err:  # noqa: BLE001 - a failed call is reported, not raised
                result, failure = None, str(err)
            if result is not None and result.success and source.exists():
                dest = self.run_dir / f"checkpoint_at_{target:g}m.pt"
                shutil.copyfile(source, dest)
                self.outcome.snapshots.append((target, flown, dest))
                if self.progress:
                    print(f"snapshot: checkpoint at {flown:.1f} m (target {target:g} m) "
                          f"saved to {dest.name}", flush=True)
            else:
                message = result.message if result is not None else failure
                print(f"warning: snapshot at {target:g} m not saved: {message}", flush=True)
            pending = None
        if targets and distance >= targets[0]:
            future = monitor.request_checkpoint()
            if future is not None:  # else the service is not up yet: ask again next time
                return (targets.pop(0), float(distance), future, time.monotonic())
        return pending

    def _finish(
        self,
        monitor: RunMonitor,
        supervisor: Supervisor,
        inproc: _InProcessNodes | None,
        interrupted: threading.Event,
    ) -> None:
        if self.progress:
            print(f"stopping: {self.outcome.reason}; final training", flush=True)
        # No more trajectories: the planner goes first, so the final training pass sees the
        # map of the flight that was scored (and the sim finishes its current trajectory).
        if inproc is not None:
            inproc.stop_node("ap_planner")
        elif "ap_planner" in supervisor.names:
            supervisor.stop("ap_planner")
        target = monitor.figure("ap_mapper", "train_steps", 0.0) + self.settings.final_train_steps
        deadline = time.monotonic() + 60.0 + self.settings.final_train_steps * 0.5
        while monitor.figure("ap_mapper", "train_steps", 0.0) < target:
            if interrupted.is_set() or not self._check_children(supervisor, inproc):
                return
            if time.monotonic() > deadline:
                print("warning: final training did not finish in time", flush=True)
                break
            time.sleep(0.1)
        deadline = time.monotonic() + 30.0
        future = None
        while future is None and time.monotonic() < deadline:
            future = monitor.request_checkpoint()
            if future is None:
                time.sleep(0.2)
        while future is not None and not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        path = Path(self.params["ap_mapper"]["checkpoint_path"])
        if future is not None and future.done() and future.result().success and path.exists():
            self.outcome.checkpoint = path
        else:
            message = future.result().message if future is not None and future.done() else ""
            print(f"warning: the mapper did not save its checkpoint {message}", flush=True)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, Any]:
        """Score the run against ground truth and write the run directory's report."""
        from launch_scripts.evaluate import evaluate_session

        return evaluate_session(self)


_PLANNER_STOPS = {
    "rule": "planner terminated by its rule (pi: predictive information stayed below the "
    "threshold; frontier: no reachable frontier left)",
    "stuck": "planner stuck: no progress for several iterations and no goal left to try",
    "max_iterations": "planner reached its iteration limit",
    "stalled": "planner stalled: what it waited for to plan (odometry, occupancy, the "
    "mapper's training) made no progress for wait_stall_limit x wait_stall_s (see its log)",
}


class _InProcessNodes:
    """The three nodes composed in one executor, on a thread of this process."""

    def __init__(self, params: dict[str, dict[str, Any]]) -> None:
        self.params = params
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._context = Context()
        self._stop = threading.Event()
        self._nodes: dict[str, Any] = {}
        self._removed: list[Any] = []
        """Nodes taken out by :meth:`stop_node`, destroyed when the spin thread ends."""
        self._executor: MultiThreadedExecutor | None = None

    def start(self) -> None:
        from ap_mapper.node import MapperNode
        from ap_msgs_py.runtime import parameters_from_dict
        from ap_planner.node import PlannerNode
        from ap_sim.node import SimNode

        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        classes = {"ap_sim": SimNode, "ap_mapper": MapperNode, "ap_planner": PlannerNode}
        nodes = [
            cls(context=self._context, parameter_overrides=parameters_from_dict(self.params[n]))
            for n, cls in classes.items()
        ]
        executor = MultiThreadedExecutor(num_threads=4, context=self._context)
        for node in nodes:
            executor.add_node(node)
        self._nodes = dict(zip(classes, nodes, strict=True))
        self._executor = executor

        def _spin() -> None:
            try:
                while self._context.ok() and not self._stop.is_set():
                    executor.spin_once(timeout_sec=0.05)
            except BaseException as err:  # noqa: BLE001 - reported to the watcher
                self.error = err
            finally:
                executor.shutdown(timeout_sec=1.0)
                for node in [*self._nodes.values(), *self._removed]:
                    close = getattr(node, "close", None)
                    if callable(close):
                        close()
                    node.destroy_node()

        self._thread = threading.Thread(target=_spin, name="nodes", daemon=True)
        self._thread.start()

    def stop_node(self, name: str) -> None:
        """Take one node out of the executor; the others keep spinning.

        The node is destroyed when the spin thread ends, not here: a wait set the executor's
        thread already built may still hold the node's handles, and destroying them under it
        fails that spin ("cannot use Destroyable because destruction was requested").
        """
        node = self._nodes.pop(name, None)
        if node is None or self._executor is None:
            return
        self._executor.remove_node(node)
        self._removed.append(node)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=15.0)
        self._context.try_shutdown()
