"""End-of-run evaluation: score an exploration against ground truth and write its report.

:func:`evaluate_session` is what :meth:`launch_scripts.session.ExplorationSession.evaluate`
calls once the nodes have stopped. It turns what the session collected (the iteration events,
the flown path, the observed-frame object map, the mapper's final checkpoint) into a
:class:`launch_scripts.report.RunRecord`, writes the report into the run directory
(``metrics.json``, ``iterations.csv``, PNG plots, ``mesh.ply``) and returns the metrics.

No rclpy here: the session object is duck-typed (:class:`SessionLike`), so the evaluation
runs on a finished session, on a fake one in tests, or on a run re-scored offline. Each part
is also a function of its own: :func:`iteration_rows`, :func:`score_detections`,
:func:`evaluate_checkpoint`, :func:`free_space_grid`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from launch_scripts.report import (
    DetectionRecord,
    GroundTruthObject,
    IterationRow,
    ReconstructionMetrics,
    RunRecord,
    TopDownGrid,
    ViewComparison,
    write_report,
)

__all__ = [
    "CheckpointEvaluation",
    "EvaluationError",
    "RunEnd",
    "SessionLike",
    "build_record",
    "evaluate_checkpoint",
    "evaluate_session",
    "flight_height",
    "free_space_grid",
    "hfov_deg",
    "iteration_rows",
    "score_detections",
]

DEFAULT_HFOV_DEG = 90.0
"""Horizontal field of view assumed when the sim's parameters name none, degrees."""
DEFAULT_FLIGHT_HEIGHT = 1.5
"""Flight height assumed when neither planner nor mapper parameters give one, metres."""
HFOV_KEYS = ("hfov_deg", "camera_hfov_deg", "fov_deg", "hfov")
"""Sim parameter names searched, in order, for the camera's horizontal FOV in degrees
(``ap_sim.config.SimConfig.hfov_deg`` first)."""
N_VIEW_FIGURES = 3
"""Ground truth vs rendered test views drawn in ``views.png``."""
FREE_SPACE_RESOLUTION = 0.1
"""Cell edge of the ground-truth free-space slice under the top-down map, metres."""


class EvaluationError(ValueError):
    """The session lacks something the evaluation cannot do without (e.g. a scene)."""


class SessionLike(Protocol):
    """What :func:`evaluate_session` reads from an :class:`ExplorationSession`.

    ``data`` has ``events`` (IterationEvent-like: ``iteration``, ``elapsed_s``,
    ``distance_m``, ``train_steps``, dicts of strings ``planner``, ``mapper``, ``sim``),
    ``path`` ((N, 4): t s, x, y, z m) and ``monitor`` (``detections(ignore_classes)``, or
    None); ``outcome`` has ``checkpoint`` (path or None), ``wall_s`` and ``reason``;
    ``settings`` is a :class:`launch_scripts.explore.RunSettings`; ``params`` maps node name
    (``ap_sim``, ``ap_mapper``, ``ap_planner``) to its parameter dict.
    """

    scene: Any
    run_dir: Path
    params: Mapping[str, Mapping[str, Any]]
    settings: Any
    planner: str
    ignore_classes: tuple[int, ...]
    data: Any
    outcome: Any


class CheckpointEvaluation(NamedTuple):
    """The final NeRF scored at the ground-truth test viewpoints."""

    metrics: ReconstructionMetrics
    """PSNR, depth MSE, class CE, depth 1-sigma coverage over all test views."""
    views: tuple[ViewComparison, ...]
    """A few ground truth vs rendered triples for ``views.png``."""
    rgb_coverage: float
    """Fraction of colour channels within one predicted sigma of the truth."""
    train_steps: int
    """Training steps stored in the checkpoint."""
    mesh_vertices: int
    """Vertices of the written mesh (0: none written)."""
    mesh_faces: int
    """Faces of the written mesh (0: none written)."""
    notes: tuple[str, ...]
    """Warnings for people (e.g. why the mesh was skipped)."""


# ---------------------------------------------------------------------------- parameters
def _float(value: Any, default: float = math.nan) -> float:
    """``float(value)``, or ``default`` when it is missing, unparsable or not finite."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return default
    return x if math.isfinite(x) else default


def _number(values: Mapping[str, Any] | None, key: str, default: float = math.nan) -> float:
    """``float(values[key])``, or ``default`` when missing, unparsable or not finite."""
    return _float((values or {}).get(key), default)


def hfov_deg(sim_params: Mapping[str, Any] | None) -> float:
    """The sim camera's horizontal field of view in degrees (first of ``HFOV_KEYS``)."""
    for key in HFOV_KEYS:
        x = _number(sim_params, key)
        if 0.0 < x < 180.0:
            return x
    return DEFAULT_HFOV_DEG


def flight_height(params: Mapping[str, Mapping[str, Any]]) -> float:
    """Flight height in metres: the planner's, else the mapper's, else the sim's, else 1.5."""
    for node in ("ap_planner", "ap_mapper", "ap_sim"):
        x = _number(params.get(node), "flight_height")
        if math.isfinite(x):
            return x
    return DEFAULT_FLIGHT_HEIGHT


# ---------------------------------------------------------------------------- iterations
class RunEnd(NamedTuple):
    """The state at the end of the exploration: what the last iteration's flight led to."""

    distance_m: float
    """Distance flown by the end, metres."""
    objects_found: int
    """Ground-truth objects localized by the end."""
    train_steps: int
    """Mapper training steps by the end."""
    flight_s: float = 0.0
    """Wall seconds of the last flight (0: unknown)."""


def _event_state(ev: Any) -> RunEnd:
    """The state an event reports.

    Its ``flight_s`` is the previous trajectory's flight time: the planner's figure (measured
    when it starts planning), else the sim's.
    """
    p = getattr(ev, "planner", None) or {}
    flight = _number(p, "flight_s")
    if not math.isfinite(flight):
        flight = _number(getattr(ev, "sim", None) or {}, "flight_s", 0.0)
    return RunEnd(
        distance_m=_float(getattr(ev, "distance_m", 0.0), 0.0),
        objects_found=max(0, int(_number(p, "objects_found", 0.0))),
        train_steps=max(0, int(_float(getattr(ev, "train_steps", 0), 0.0))),
        flight_s=max(0.0, flight),
    )


class _Start(NamedTuple):
    """The event of iteration 0 (the start) when the monitor recorded none."""

    iteration: int = 0
    elapsed_s: float = 0.0
    distance_m: float = 0.0
    train_steps: int = 0
    planner: dict[str, str] = {}
    sim: dict[str, str] = {}


def iteration_rows(events: Sequence[Any], end: RunEnd | None = None) -> tuple[IterationRow, ...]:
    """One :class:`IterationRow` per planner iteration event, parsed defensively.

    The monitor records an event when the planner publishes iteration ``k``: its chosen
    candidate's information and its timings (``train_wait_s``, ``render_s``, ``plan_s``),
    with the state *before* flying it. A row holds the state *after* the flight, as the
    report's schema says: distance flown, objects found, train steps, ``flight_s`` and
    ``flight_steps`` are taken from the next event (whose planner measured the flight before
    planning again), and for the last iteration from ``end`` (the end of the run; without it,
    from the event itself, with no flight time; its flight's steps are unknown: 0).
    ``elapsed_s`` is the time the iteration was planned.

    Row 0 is the start of the run (the initial spin; no information): when the planner's
    iteration 0 was not recorded it is added, holding the state the first planned iteration
    saw (or, if nothing was planned, the end state), so objects seen before the first flight
    count at distance 0.

    Missing or unparsable figures become nan (information) or 0 (counts, timings). Repeated
    or decreasing iteration numbers are dropped and the distance flown is made non-decreasing
    (a late ``/diagnostics`` message can carry an older distance).

    Args:
        events: IterationEvent-like objects in arrival order. Planner figures read:
            ``best_pi``, ``reference_pi``, ``pi_rgb``, ``pi_depth``, ``pi_semantic``,
            ``pi_occupancy``, ``objects_found``, ``train_wait_s``, ``render_s``, ``plan_s``,
            ``flight_s`` (the previous trajectory's flight; the sim's ``flight_s`` when the
            planner has none).
        end: the state at the end of the exploration.

    Returns:
        The rows, strictly increasing in iteration from 0 (empty without events and end).
    """
    kept: list[tuple[int, Any]] = []
    for ev in events:
        try:
            iteration = int(ev.iteration)
        except (AttributeError, TypeError, ValueError):
            continue
        if not kept or iteration > kept[-1][0]:
            kept.append((iteration, ev))
    if not kept and end is None:
        return ()
    if not kept or kept[0][0] > 0:
        # Iteration 0 is the start (the initial spin): its "after" state is what the first
        # planned iteration saw, or the end of a run in which nothing was planned.
        kept.insert(0, (0, _Start()))
    rows: list[IterationRow] = []
    distance = 0.0
    for i, (iteration, ev) in enumerate(kept):
        p = dict(getattr(ev, "planner", None) or {})
        if i + 1 < len(kept):
            after = _event_state(kept[i + 1][1])
            nxt = dict(getattr(kept[i + 1][1], "planner", None) or {})
        else:
            after = end if end is not None else _event_state(ev)._replace(flight_s=0.0)
            nxt = {}
        distance = max(distance, after.distance_m, 0.0)
        rows.append(
            IterationRow(
                iteration=iteration,
                distance_m=distance,
                objects_found=after.objects_found,
                best_pi=_number(p, "best_pi"),
                pi_rgb=_number(p, "pi_rgb"),
                pi_depth=_number(p, "pi_depth"),
                pi_semantic=_number(p, "pi_semantic"),
                pi_occupancy=_number(p, "pi_occupancy"),
                reference_pi=_number(p, "reference_pi"),
                **{f"{side}_{m}": _number(p, f"{side}_{m}") for side in ("max", "ref")
                   for m in ("rgb", "depth", "semantic", "occupancy")},
                train_steps=after.train_steps,
                elapsed_s=max(0.0, _float(getattr(ev, "elapsed_s", 0.0), 0.0)),
                train_s=max(0.0, _number(p, "train_wait_s", 0.0)),
                render_s=max(0.0, _number(p, "render_s", 0.0)),
                plan_s=max(0.0, _number(p, "plan_s", 0.0)),
                flight_s=after.flight_s,
                # the next planner measured this flight (0: the last one, not measured)
                flight_steps=int(max(0.0, _number(nxt, "flight_steps", 0.0))),
                wait_steps=int(max(0.0, _number(p, "wait_steps", 0.0))),
            )
        )
    return tuple(rows)


# ---------------------------------------------------------------------------- objects
def score_detections(
    detections: Sequence[Any], scene: Any, radius_m: float
) -> tuple[tuple[GroundTruthObject, ...], tuple[DetectionRecord, ...]]:
    """Match localized objects to the scene's ground truth one-to-one.

    Matching is :func:`ap_sim.ground_truth.score_objects` (same class, within ``radius_m``,
    minimum total distance); structural classes are not ground-truth objects.

    Args:
        detections: ``ap_mapper.objects.Detection``-like (``class_id``, ``centroid`` (3,)
            metres, ``n_voxels``).
        scene: the ``ap_sim`` scene.
        radius_m: match radius, metres.

    Returns:
        Every ground-truth object (found or missed, with its error) and every detection
        (with the id of the object it matched, -1 for a false positive).
    """
    from ap_sim.ground_truth import ground_truth_objects, score_objects

    dets = list(detections)
    score = score_objects(
        [(int(d.class_id), np.asarray(d.centroid, np.float64)) for d in dets], scene, radius_m
    )
    by_object = {m.object_id: m for m in score.matches}
    by_detection = {m.detection: m.object_id for m in score.matches}
    names = {o.id: o.name for o in scene.objects}
    objects = []
    for g in ground_truth_objects(scene):
        m = by_object.get(g.id)
        objects.append(
            GroundTruthObject(
                object_id=int(g.id),
                class_id=int(g.class_id),
                name=str(names.get(g.id, scene.class_names[g.class_id])),
                centroid=np.asarray(g.centroid, np.float64),
                found=m is not None,
                error_m=m.distance if m is not None else math.nan,
            )
        )
    records = tuple(
        DetectionRecord(
            class_id=int(d.class_id),
            centroid=np.asarray(d.centroid, np.float64),
            n_voxels=int(getattr(d, "n_voxels", 0)),
            matched_object=int(by_detection.get(i, -1)),
        )
        for i, d in enumerate(dets)
    )
    return tuple(objects), records


# ---------------------------------------------------------------------------- free space
def free_space_grid(
    scene: Any, height: float, resolution: float = FREE_SPACE_RESOLUTION
) -> TopDownGrid:
    """Ground-truth free space of the slice at ``height`` as a nav_msgs-valued grid.

    A cell is free (0) when a sphere of one cell edge around its centre touches no surface
    and it lies inside the building; everything else is occupied (100).
    """
    from ap_sim.scene import MAX_BODY_RADIUS

    fs = scene.free_space(height, resolution, min(resolution, MAX_BODY_RADIUS))
    data = np.where(fs.free, 0, 100).astype(np.int8)
    return TopDownGrid(data, float(fs.resolution), (float(fs.origin[0]), float(fs.origin[1])))


# ---------------------------------------------------------------------------- reconstruction
def _test_views(
    scene: Any, height: float, per_room: int
) -> tuple[npt.NDArray[np.float64], tuple[str, ...]]:
    """The first ``per_room`` (at most four) ground-truth test poses of every room."""
    from ap_sim.ground_truth import test_viewpoints

    tv = test_viewpoints(scene, height)
    poses, names, seen = [], [], {}
    for T, room in zip(tv.poses, tv.rooms, strict=True):
        k = seen.get(room, 0)
        seen[room] = k + 1
        if k < per_room:
            poses.append(T)
            names.append(f"{room}/view{k}")
    return np.asarray(poses, np.float64).reshape(-1, 4, 4), tuple(names)


def evaluate_checkpoint(
    checkpoint: str | Path,
    scene: Any,
    *,
    width: int,
    height: int,
    hfov: float,
    flight_height_m: float,
    views_per_room: int = 4,
    mesh_resolution: float = 0.0,
    mesh_path: str | Path | None = None,
    n_figures: int = N_VIEW_FIGURES,
) -> CheckpointEvaluation:
    """Render the final ensemble at the ground-truth test viewpoints and score it.

    Ground truth comes from ``ap_sim``'s ray-casting camera at ``width`` x ``height`` with
    the sim's horizontal field of view; the ensemble (on CUDA when available) renders the
    same poses; :func:`ap_mapper.evaluation.evaluate` scores the ensemble mean.

    Args:
        checkpoint: the mapper's checkpoint file.
        scene: the ``ap_sim`` scene (with rooms).
        width: test view width, pixels.
        height: test view height, pixels.
        hfov: horizontal field of view, degrees.
        flight_height_m: camera height of the test views, metres.
        views_per_room: test views per room (at most the four ``test_viewpoints`` gives).
        mesh_resolution: marching-cubes spacing, metres; 0 = no mesh.
        mesh_path: where to write the PLY mesh (needed when ``mesh_resolution`` > 0).
        n_figures: test views kept as ground truth vs rendered triples.

    Returns:
        Metrics, figure triples, mesh size and notes.

    Raises:
        ap_mapper.errors.MapperError: the checkpoint cannot be read.
        ap_sim.errors.SimError: the scene has no rooms or no free space for test views.
        EvaluationError: no test views (``views_per_room`` < 1).
    """
    import torch

    from ap_mapper.checkpoint import load_checkpoint
    from ap_mapper.errors import MapperError
    from ap_mapper.evaluation import evaluate
    from ap_mapper.keyframes import Frame
    from ap_sim.camera import RaycastCamera

    poses, names = _test_views(scene, flight_height_m, min(int(views_per_room), 4))
    if len(poses) == 0:
        raise EvaluationError(
            f"no test views: eval_views_per_room is {views_per_room}, expected 1 to 4"
        )
    trainer = load_checkpoint(checkpoint, device="auto")
    camera = RaycastCamera.from_hfov(scene, width, height, hfov)
    gt = [camera.render(T) for T in poses]
    frames = [Frame(f.rgb, f.depth, f.semantic, camera.K, T) for f, T in zip(gt, poses,
                                                                          strict=True)]
    result = evaluate(trainer, poses, frames, camera.K)
    metrics = ReconstructionMetrics(
        psnr_db=float(result.psnr),
        depth_mse_m2=float(result.depth_mse),
        class_ce=float(result.semantic_ce),
        coverage_1sigma=float(result.depth_coverage),
        n_views=len(poses),
    )
    picks = sorted(set(np.linspace(0, len(poses) - 1, min(n_figures, len(poses))).astype(int)))
    views = tuple(
        ViewComparison(
            name=names[i], gt_rgb=gt[i].rgb, gt_depth=gt[i].depth, gt_semantic=gt[i].semantic,
            rgb=result.rgb[i], depth=result.depth[i], semantic=result.semantic[i],
        )
        for i in picks
    )
    notes: list[str] = []
    n_vertices = n_faces = 0
    if mesh_resolution > 0:
        from ap_mapper.mesh import extract_mesh, write_ply

        if mesh_path is None:
            raise EvaluationError("mesh_resolution > 0 needs a mesh_path")
        try:
            with torch.no_grad():
                mesh = extract_mesh(trainer.ensemble, resolution=float(mesh_resolution))
            write_ply(mesh, mesh_path)
            n_vertices, n_faces = len(mesh.vertices), len(mesh.faces)
        except MapperError as err:
            notes.append(f"no mesh written: {err}")
    return CheckpointEvaluation(
        metrics, views, float(result.rgb_coverage), int(trainer.steps), n_vertices, n_faces,
        tuple(notes),
    )


# ---------------------------------------------------------------------------- the record
def _stop_reason(session: SessionLike) -> str:
    """The outcome's stop reason.

    For older sessions without one: from the planner's last diagnostics (``rule`` when it
    said it terminated, else empty).
    """
    reason = str(getattr(session.outcome, "stop_reason", "") or "")
    if reason:
        return reason
    events = list(getattr(session.data, "events", []) or [])
    if events and str(events[-1].planner.get("terminated", "")).lower() == "true":
        why = str(events[-1].planner.get("stop_reason", "") or "rule")
        return "rule" if why == "low_information" else why.split(" ")[0]
    return ""


def _run_end(
    monitor: Any, events: Sequence[Any], path: np.ndarray, objects: Sequence[GroundTruthObject]
) -> RunEnd:
    """The end state: the monitor's last figures, else the flown path's length.

    The last flight's time is known only if the sim reports ``flight_s`` (the planner measures
    a flight when it plans the next iteration, which it did not).
    """
    figure = getattr(monitor, "figure", None)
    last = _event_state(events[-1]) if events else RunEnd(0.0, 0, 0)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
    distance = _float(figure("ap_sim", "distance_flown")) if callable(figure) else math.nan
    steps = _float(figure("ap_mapper", "train_steps")) if callable(figure) else math.nan
    flight = _float(figure("ap_sim", "flight_s"), 0.0) if callable(figure) else 0.0
    return RunEnd(
        distance_m=max(last.distance_m, distance if math.isfinite(distance) else length),
        objects_found=sum(o.found for o in objects),
        train_steps=max(last.train_steps, int(steps) if math.isfinite(steps) else 0),
        flight_s=max(0.0, flight),
    )


def build_record(session: SessionLike) -> tuple[RunRecord, tuple[str, ...]]:
    """The :class:`RunRecord` of a finished session, plus notes for people.

    The reconstruction part is None (and a note says why) when there is no checkpoint or it
    cannot be evaluated, so a failed final save still gives a report.
    """
    from ap_mapper.errors import MapperError
    from ap_sim.errors import SimError

    scene = session.scene
    if scene is None:
        raise EvaluationError("the session has no scene to evaluate against")
    settings = session.settings
    params = session.params
    data = session.data
    events = list(getattr(data, "events", []) or [])
    path4 = np.asarray(getattr(data, "path", np.zeros((0, 4))), np.float64)
    path = path4.reshape(-1, 4)[:, 1:4] if path4.size else np.zeros((0, 3))
    monitor = getattr(data, "monitor", None)
    detections = monitor.detections(tuple(session.ignore_classes)) if monitor else []
    objects, records = score_detections(detections, scene, settings.match_radius_m)
    rows = iteration_rows(events, _run_end(monitor, events, path, objects))
    height = flight_height(params)
    notes: list[str] = []
    extra: dict[str, float] = {}
    reconstruction = None
    views: tuple[ViewComparison, ...] = ()
    checkpoint = getattr(session.outcome, "checkpoint", None)
    if checkpoint is not None and Path(checkpoint).exists():
        try:
            ev = evaluate_checkpoint(
                checkpoint, scene,
                width=settings.eval_width, height=settings.eval_height,
                hfov=hfov_deg(params.get("ap_sim")), flight_height_m=height,
                views_per_room=settings.eval_views_per_room,
                mesh_resolution=settings.mesh_resolution,
                mesh_path=Path(session.run_dir) / "mesh.ply",
            )
        except (MapperError, SimError, EvaluationError) as err:
            notes.append(f"no reconstruction metrics: {err}")
        else:
            reconstruction, views = ev.metrics, ev.views
            notes.extend(ev.notes)
            extra.update(
                rgb_coverage_1sigma=ev.rgb_coverage, checkpoint_train_steps=ev.train_steps,
                mesh_vertices=ev.mesh_vertices, mesh_faces=ev.mesh_faces,
            )
    else:
        notes.append("no reconstruction metrics: the mapper saved no checkpoint")
    try:
        free = free_space_grid(scene, height)
    except SimError as err:
        free = None
        notes.append(f"no free space under the map: {err}")
    if monitor is not None:
        for key in ("frames", "dropped"):
            if isinstance(getattr(monitor, key, None), int):
                extra[f"object_map_{key}"] = getattr(monitor, key)
    extra["planning_iterations"] = sum(r.iteration > 0 for r in rows)
    collisions = 0
    if monitor is not None and callable(getattr(monitor, "figure", None)):
        value = _float(monitor.figure("ap_sim", "collisions"), 0.0)
        collisions = int(value) if math.isfinite(value) else 0
    if events:
        extra["steps_per_s"] = _number(events[-1].mapper, "steps_per_s")
    sim_params = params.get("ap_sim") or {}
    seed = params.get("ap_planner", {}).get("seed", params.get("ap_mapper", {}).get("seed", 0))
    record = RunRecord(
        planner=str(session.planner),
        scene=str(sim_params.get("scene", getattr(scene, "name", "scene"))),
        seed=int(seed),
        iterations=rows,
        path=path,
        objects=objects,
        detections=records,
        reconstruction=reconstruction,
        views=views,
        free_space=free,
        class_names=tuple(scene.class_names),
        match_radius_m=float(settings.match_radius_m),
        wall_time_s=float(getattr(session.outcome, "wall_s", 0.0) or 0.0),
        stop_reason=_stop_reason(session),
        collisions=collisions,
        extra={k: float(v) for k, v in extra.items()},
    )
    return record, tuple(notes)


def evaluate_snapshots(
    session: SessionLike, final: Mapping[str, Any] | None, flown_m: float = math.inf
) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    """Reconstruction metrics at each ``run.snapshot_distances_m`` target.

    A target the run reached is scored from the checkpoint saved then; one it never reached
    (the planner stopped sooner than ``flown_m``) gets the final map's metrics, since that is
    the map it had at that distance (``reached: false``; the final map also had the final
    training pass). A target reached whose save failed gets no entry, and a note.

    Returns:
        One entry per target (``target_m``, ``reached``, ``distance_m`` when it was saved,
        ``train_steps`` and the metrics of :class:`ReconstructionMetrics`), and notes.
    """
    from ap_mapper.errors import MapperError
    from ap_sim.errors import SimError

    settings = session.settings
    targets = sorted(float(d) for d in getattr(settings, "snapshot_distances_m", ()) or ())
    saved = {float(t): (float(d), Path(p))
             for t, d, p in getattr(session.outcome, "snapshots", ()) or ()}
    out: list[dict[str, Any]] = []
    notes: list[str] = []
    for target in targets:
        entry: dict[str, Any] = {"target_m": target}
        if target in saved:
            flown, path = saved[target]
            try:
                ev = evaluate_checkpoint(
                    path, session.scene, width=settings.eval_width, height=settings.eval_height,
                    hfov=hfov_deg(session.params.get("ap_sim")),
                    flight_height_m=flight_height(session.params),
                    views_per_room=settings.eval_views_per_room, n_figures=0,
                )
            except (MapperError, SimError, EvaluationError) as err:
                notes.append(f"no metrics at {target:g} m: {err}")
                continue
            entry.update(reached=True, distance_m=flown, train_steps=ev.train_steps,
                         **dataclasses.asdict(ev.metrics))
        elif flown_m >= target:
            notes.append(f"no metrics at {target:g} m: reached, but its snapshot was not saved")
            continue
        elif final:
            entry.update(reached=False, **dict(final))
        else:
            notes.append(f"no metrics at {target:g} m: not reached and no final map")
            continue
        out.append(entry)
    return out, tuple(notes)


def evaluate_session(session: SessionLike) -> dict[str, Any]:
    """Score a finished session against ground truth and write the run directory's report.

    Writes ``metrics.json``, ``iterations.csv``, ``objects_vs_distance.png``,
    ``information.png``, ``map.png``, ``views.png`` (with a checkpoint) and ``mesh.ply``
    (with a checkpoint and ``mesh_resolution`` > 0) into ``session.run_dir``.

    Returns:
        The metrics (the contents of ``metrics.json``), with ``notes``: why a part is missing.
    """
    record, notes = build_record(session)
    files = write_report(record, session.run_dir)
    metrics = json.loads(files.metrics.read_text())
    at, snap_notes = evaluate_snapshots(
        session, metrics.get("reconstruction"), float(metrics.get("distance_m", math.inf)))
    notes = (*notes, *snap_notes)
    if at:
        metrics["at_distance"] = at
    metrics["notes"] = list(notes)
    files.metrics.write_text(json.dumps(metrics, indent=2) + "\n")
    if getattr(session, "progress", False):
        for note in notes:
            print(f"evaluation: warning: {note}", file=sys.stderr, flush=True)
        rec = metrics.get("reconstruction") or {}
        print(
            f"evaluation: objects {metrics['objects_found']}/{metrics['objects_total']} "
            f"({metrics['false_positives']} false positives), distance "
            f"{metrics['distance_m']:.1f} m, PSNR {_fmt(rec.get('psnr_db'))} dB, depth MSE "
            f"{_fmt(rec.get('depth_mse_m2'), 4)} m^2, class CE {_fmt(rec.get('class_ce'))}",
            flush=True,
        )
    return metrics


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"
