"""Evaluation report of one exploration run: ``metrics.json``, ``iterations.csv`` and PNG plots.

Pure: numpy, csv/json and matplotlib (drawn through ``matplotlib.figure.Figure`` with the Agg
canvas, no pyplot state, so it is safe in any thread and needs no display). No rclpy.

The launcher fills a :class:`RunRecord` (schema in docs/evaluation.md) at the end of a run and
calls :func:`write_report`::

    files = write_report(record, run_dir)
    print(files.metrics)           # run_dir / "metrics.json"
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "DetectionRecord",
    "GroundTruthObject",
    "IterationRow",
    "ReconstructionMetrics",
    "ReportError",
    "ReportFiles",
    "RunRecord",
    "TopDownGrid",
    "ViewComparison",
    "detections_from_core",
    "objects_found_at",
    "read_iterations",
    "write_report",
]


class ReportError(ValueError):
    """A run record is inconsistent or the report cannot be written."""


@dataclass(frozen=True)
class IterationRow:
    """One planning iteration (one row of ``iterations.csv``)."""

    iteration: int
    """Planning iteration, from 0 (or 1) increasing."""
    distance_m: float
    """Distance flown so far, metres (after this iteration's flight)."""
    objects_found: int
    """Ground-truth objects localized so far (matched within ``match_radius_m``)."""
    best_pi: float
    """Predictive information of the chosen candidate, weighted total, nats."""
    pi_rgb: float = math.nan
    """Chosen candidate's colour predictive information, nats."""
    pi_depth: float = math.nan
    """Chosen candidate's depth predictive information, nats."""
    pi_semantic: float = math.nan
    """Chosen candidate's class predictive information, nats."""
    pi_occupancy: float = math.nan
    """Chosen candidate's occupancy (termination) predictive information, nats."""
    reference_pi: float = math.nan
    """Weighted information of already-flown reference views, nats: the termination rule
    tests ``best_pi - reference_pi`` (nan: none scored, the rule tests ``best_pi``)."""
    max_rgb: float = math.nan
    """Highest colour information among the candidates, nats (max_*: per modality, the
    termination's best-candidate side, whichever candidate it belongs to)."""
    max_depth: float = math.nan
    """Highest depth information among the candidates, nats."""
    max_semantic: float = math.nan
    """Highest class information among the candidates, nats."""
    max_occupancy: float = math.nan
    """Highest occupancy information among the candidates, nats."""
    ref_rgb: float = math.nan
    """Highest colour information among the reference (flown) windows, nats (ref_*: per
    modality; nan when none were scored)."""
    ref_depth: float = math.nan
    """Highest depth information among the reference windows, nats."""
    ref_semantic: float = math.nan
    """Highest class information among the reference windows, nats."""
    ref_occupancy: float = math.nan
    """Highest occupancy information among the reference windows, nats."""
    train_steps: int = 0
    """Mapper training steps so far."""
    elapsed_s: float = 0.0
    """Wall time since the start of the run, seconds."""
    train_s: float = 0.0
    """Wall time of this iteration spent waiting for training, seconds."""
    render_s: float = 0.0
    """Wall time of this iteration's render requests for the planner, seconds."""
    plan_s: float = 0.0
    """Wall time of this iteration's candidate generation and scoring, seconds."""
    flight_s: float = 0.0
    """Wall time of this iteration's flight, seconds."""
    flight_steps: int = 0
    """Mapper training steps during that flight (while its frames arrived); 0 where not
    measured (the run's last flight)."""
    wait_steps: int = 0
    """Mapper training steps while the planner waited for this iteration's training (after
    the previous flight): the steps of ``train_s``."""

    def __post_init__(self) -> None:
        if self.distance_m < 0 or self.objects_found < 0 or self.train_steps < 0:
            raise ReportError(
                f"iteration {self.iteration}: distance, objects found and train steps must be "
                f">= 0, got {self.distance_m}, {self.objects_found}, {self.train_steps}"
            )


@dataclass(frozen=True)
class GroundTruthObject:
    """A ground-truth object and whether it was localized."""

    object_id: int
    """Scene object id."""
    class_id: int
    """Class id (>= 1)."""
    name: str
    """Class name (or instance name)."""
    centroid: npt.NDArray[np.float64]
    """(3,) metres in ``map``."""
    found: bool
    """A detection of the same class lies within the match radius."""
    error_m: float = math.nan
    """Distance to the matched detection's centroid, metres (nan if missed)."""


@dataclass(frozen=True)
class DetectionRecord:
    """A localized object (from ``ap_mapper.objects.Detection``)."""

    class_id: int
    """Class id."""
    centroid: npt.NDArray[np.float64]
    """(3,) metres in ``map``."""
    n_voxels: int
    """Cluster size in voxels."""
    matched_object: int = -1
    """Ground-truth object id it was matched to, -1 for a false positive."""


@dataclass(frozen=True)
class ReconstructionMetrics:
    """Quality of the final NeRF at the ground-truth test viewpoints."""

    psnr_db: float
    """Colour PSNR, dB (images in [0, 1])."""
    depth_mse_m2: float
    """Mean squared depth error over pixels with valid ground-truth depth, m^2."""
    class_ce: float
    """Mean per-pixel class cross-entropy, nats."""
    coverage_1sigma: float
    """Fraction of valid pixels whose depth error is within one predicted sigma."""
    n_views: int
    """Test views evaluated (four per room)."""


@dataclass(frozen=True)
class ViewComparison:
    """Ground truth vs rendering at one test viewpoint."""

    name: str
    """Label, e.g. ``room2/view1``."""
    gt_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) ground-truth colour."""
    gt_depth: npt.NDArray[np.float32]
    """(H, W) ground-truth depth, metres (inf = no hit)."""
    gt_semantic: npt.NDArray[np.integer]
    """(H, W) ground-truth class ids."""
    rgb: npt.NDArray[Any]
    """(H, W, 3) rendered colour, uint8 or float in [0, 1]."""
    depth: npt.NDArray[np.floating]
    """(H, W) rendered depth, metres."""
    semantic: npt.NDArray[np.integer]
    """(H, W) rendered class ids (argmax)."""

    def __post_init__(self) -> None:
        h, w = np.shape(self.gt_depth)
        shapes = {
            "gt_rgb": (np.shape(self.gt_rgb), (h, w, 3)), "rgb": (np.shape(self.rgb), (h, w, 3)),
            "gt_semantic": (np.shape(self.gt_semantic), (h, w)),
            "depth": (np.shape(self.depth), (h, w)),
            "semantic": (np.shape(self.semantic), (h, w)),
        }
        for name, (got, want) in shapes.items():
            if tuple(got) != want:
                raise ReportError(f"view '{self.name}': {name} has shape {got}, expected {want}")


@dataclass(frozen=True)
class TopDownGrid:
    """A 2-D grid at flight height (e.g. ground-truth free space) for the map plot."""

    data: npt.NDArray[np.int8]
    """(H, W) int8, row = y, col = x: -1 unknown, 0 free, 100 occupied (nav_msgs)."""
    resolution: float
    """Cell edge, metres."""
    origin: tuple[float, float]
    """(x, y) metres of the corner of cell (0, 0)."""


@dataclass(frozen=True)
class RunRecord:
    """Everything the report needs from one run (see docs/evaluation.md)."""

    planner: str
    """``pi``, ``frontier`` or ``frequency``."""
    scene: str
    """Scene spec (generator seed or directory)."""
    seed: int
    """Run seed."""
    iterations: tuple[IterationRow, ...]
    """Per planning iteration, in order."""
    path: npt.NDArray[np.float64]
    """(N, 3) metres: the flown positions in ``map``, in time order."""
    objects: tuple[GroundTruthObject, ...]
    """Every ground-truth object with found / missed."""
    detections: tuple[DetectionRecord, ...] = ()
    """Every localized object."""
    reconstruction: ReconstructionMetrics | None = None
    """Final NeRF quality at the test viewpoints (None if not evaluated)."""
    views: tuple[ViewComparison, ...] = ()
    """A few ground truth vs rendered triples for the figure."""
    free_space: TopDownGrid | None = None
    """Ground-truth free space at flight height, drawn under the map."""
    class_names: tuple[str, ...] = ()
    """``class_names[i]`` names class i (labels in plots)."""
    match_radius_m: float = 0.5
    """Radius within which a detection matches a ground-truth object, metres."""
    wall_time_s: float = 0.0
    """Wall time of the whole run, seconds."""
    stop_reason: str = ""
    """Why the exploration ended (``launch_scripts.session.STOP_REASONS``: rule,
    distance_budget, wall_budget, max_iterations, stuck, node_died, interrupted)."""
    collisions: int = 0
    """Trajectories the simulator stopped because they touched a surface."""
    extra: dict[str, float] = field(default_factory=dict)
    """Further scalar figures to put in metrics.json (e.g. train steps per second)."""

    def __post_init__(self) -> None:
        path = np.asarray(self.path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 3:
            raise ReportError(f"path must be (N, 3) metres, got shape {path.shape}")
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "iterations", tuple(self.iterations))
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "detections", tuple(self.detections))
        object.__setattr__(self, "views", tuple(self.views))
        its = [r.iteration for r in self.iterations]
        if its != sorted(set(its)):
            raise ReportError(f"iterations must be strictly increasing, got {its}")
        dist = [r.distance_m for r in self.iterations]
        if any(b < a - 1e-9 for a, b in zip(dist, dist[1:], strict=False)):
            raise ReportError(f"distance flown must not decrease over iterations, got {dist}")
        if not self.match_radius_m > 0:
            raise ReportError(f"match_radius_m must be > 0, got {self.match_radius_m}")


    @property
    def terminated(self) -> bool:
        """Whether the planner's termination rule ended the run."""
        return self.stop_reason == "rule"


class ReportFiles(NamedTuple):
    """Paths written by :func:`write_report`."""

    metrics: Path
    """``metrics.json``."""
    iterations: Path
    """``iterations.csv``."""
    objects_vs_distance: Path
    """``objects_vs_distance.png``."""
    information: Path
    """``information.png``: predictive information per modality per iteration."""
    map: Path
    """``map.png``: top-down map with path and found / missed objects."""
    views: Path | None
    """``views.png``: ground truth vs rendered; None when the record has no views."""


# ---------------------------------------------------------------------------- numbers
def objects_found_at(record: RunRecord, distance_m: float) -> int:
    """Objects found by the last iteration whose distance flown is <= ``distance_m``."""
    found = 0
    for row in record.iterations:
        if row.distance_m <= distance_m + 1e-9:
            found = row.objects_found
    return found


def _class_name(record: RunRecord, class_id: int) -> str:
    if 0 <= class_id < len(record.class_names):
        return record.class_names[class_id]
    return f"class {class_id}"


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _metrics(record: RunRecord) -> dict[str, Any]:
    n_obj = len(record.objects)
    n_found = sum(o.found for o in record.objects)
    last = record.iterations[-1] if record.iterations else None
    distance = last.distance_m if last else float(
        np.linalg.norm(np.diff(record.path, axis=0), axis=1).sum()
    )
    out: dict[str, Any] = {
        "planner": record.planner,
        "scene": record.scene,
        "seed": record.seed,
        "iterations": len(record.iterations),
        "distance_m": distance,
        "objects_total": n_obj,
        "objects_found": n_found,
        "found_fraction": n_found / n_obj if n_obj else None,
        "match_radius_m": record.match_radius_m,
        "detections": len(record.detections),
        "false_positives": sum(d.matched_object < 0 for d in record.detections),
        "train_steps": last.train_steps if last else 0,
        "wall_time_s": record.wall_time_s,
        "stop_reason": record.stop_reason,
        "terminated": record.terminated,
        "collisions": int(record.collisions),
        "objects_found_at_distance_fraction": {
            f"{int(f * 100)}%": objects_found_at(record, f * distance) for f in (0.25, 0.5, 1.0)
        },
        "reconstruction": (
            None if record.reconstruction is None else {
                k: _finite(v) if isinstance(v, float) else v
                for k, v in dataclasses.asdict(record.reconstruction).items()
            }
        ),
        "time_split_s": {
            k: float(sum(getattr(r, k) for r in record.iterations))
            for k in ("train_s", "render_s", "plan_s", "flight_s")
        },
        "objects": [
            {"object_id": o.object_id, "class_id": o.class_id, "name": o.name,
             "centroid": [float(v) for v in o.centroid], "found": bool(o.found),
             "error_m": _finite(o.error_m)}
            for o in record.objects
        ],
        "detected": [
            {"class_id": d.class_id, "class_name": _class_name(record, d.class_id),
             "centroid": [float(v) for v in d.centroid], "n_voxels": int(d.n_voxels),
             "matched_object": int(d.matched_object)}
            for d in record.detections
        ],
        "extra": {k: _finite(float(v)) for k, v in record.extra.items()},
    }
    return out


def _write_csv(record: RunRecord, path: Path) -> None:
    names = [f.name for f in dataclasses.fields(IterationRow)]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for row in record.iterations:
            writer.writerow([getattr(row, n) for n in names])


_OPTIONAL_COLUMNS = tuple(f"{p}_{m}" for p in ("max", "ref")
                          for m in ("rgb", "depth", "semantic", "occupancy")) + (
    "flight_steps", "wait_steps")
"""Columns added in session 6: an older ``iterations.csv`` without them reads as nan."""


def read_iterations(path: str | Path) -> list[IterationRow]:
    """Read ``iterations.csv`` back into rows (for comparisons across runs).

    Raises:
        ReportError: missing columns or values of the wrong type.
    """
    types = {f.name: f.type for f in dataclasses.fields(IterationRow)}
    rows: list[IterationRow] = []
    with Path(path).open(newline="") as f:
        reader = csv.DictReader(f)
        present = set(reader.fieldnames or ())
        missing = set(types) - present - set(_OPTIONAL_COLUMNS)
        if missing:
            raise ReportError(f"'{path}' lacks columns {sorted(missing)}")
        for i, raw in enumerate(reader):
            try:
                rows.append(IterationRow(**{
                    k: int(raw[k]) if types[k] in (int, "int") else float(raw[k])
                    for k in types if k in present
                }))
            except ValueError as err:
                raise ReportError(f"'{path}' row {i + 1}: {err}") from err
    return rows


# ---------------------------------------------------------------------------- plots
def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)


def _plot_objects(record: RunRecord, path: Path) -> None:
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    d = [0.0] + [r.distance_m for r in record.iterations]
    n = [0] + [r.objects_found for r in record.iterations]
    ax.step(d, n, where="post", marker="o", ms=3, label=record.planner)
    if record.objects:
        ax.axhline(len(record.objects), color="0.5", ls="--", lw=1,
                   label=f"{len(record.objects)} objects in the scene")
    ax.set_xlabel("distance flown (m)")
    ax.set_ylabel("objects localized")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(f"objects found vs distance ({record.scene})")
    _save(fig, path)


def _plot_information(record: RunRecord, path: Path) -> None:
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    its = [r.iteration for r in record.iterations]
    for key, label in (("best_pi", "weighted total"),
                       ("reference_pi", "total of flown views (reference)"),
                       ("pi_rgb", "colour"), ("pi_depth", "depth"), ("pi_semantic", "class"),
                       ("pi_occupancy", "occupancy")):
        vals = np.array([getattr(r, key) for r in record.iterations], dtype=float)
        if np.isfinite(vals).any():
            ax.plot(its, vals, marker="o", ms=3, lw=2 if key == "best_pi" else 1, label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel("predictive information of the chosen path (nats)")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend()
    ax.set_title("predictive information per modality")
    _save(fig, path)


def _plot_map(record: RunRecord, path: Path) -> None:
    fig = Figure(figsize=(6.5, 6), layout="constrained")
    ax = fig.add_subplot()
    if record.free_space is not None:
        g = record.free_space
        img = np.full(g.data.shape, 0.75)  # unknown: light grey
        img[g.data == 0] = 1.0
        img[g.data > 50] = 0.25
        h, w = g.data.shape
        ox, oy = g.origin
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", interpolation="nearest",
                  extent=(ox, ox + w * g.resolution, oy, oy + h * g.resolution))
    if len(record.path):
        ax.plot(record.path[:, 0], record.path[:, 1], color="tab:blue", lw=1.2,
                label="flown path")
        ax.plot(*record.path[0, :2], "o", color="tab:blue", label="start")
        ax.plot(*record.path[-1, :2], "s", color="tab:blue", label="end")
    found = [o for o in record.objects if o.found]
    missed = [o for o in record.objects if not o.found]
    if found:
        c = np.array([o.centroid for o in found])
        ax.scatter(c[:, 0], c[:, 1], s=40, facecolors="none", edgecolors="tab:green",
                   linewidths=1.5, label=f"found ({len(found)})")
    if missed:
        c = np.array([o.centroid for o in missed])
        ax.scatter(c[:, 0], c[:, 1], s=40, marker="x", color="tab:red",
                   label=f"missed ({len(missed)})")
    # Only the missed objects are named: with some sixty objects, naming all of them hides
    # the map (found ones are in metrics.json with their errors).
    for o in missed:
        ax.annotate(o.name.split("/")[-1], o.centroid[:2], fontsize=6, xytext=(3, 3),
                    textcoords="offset points", color="tab:red")
    if record.detections:
        c = np.array([d.centroid for d in record.detections])
        ax.scatter(c[:, 0], c[:, 1], s=8, color="tab:orange", label="detections")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"top-down map: {record.planner} on {record.scene}")
    _save(fig, path)


def _plot_views(record: RunRecord, path: Path) -> None:
    views = record.views
    fig = Figure(figsize=(12, 2.2 * len(views) + 0.4), layout="constrained")
    axes = fig.subplots(len(views), 6, squeeze=False)
    titles = ("GT colour", "rendered colour", "GT depth", "rendered depth", "GT class",
              "rendered class")
    n_cls = max([len(record.class_names), 2] + [int(np.max(v.gt_semantic)) + 1 for v in views]
                + [int(np.max(v.semantic)) + 1 for v in views])
    for row, v in zip(axes, views, strict=True):
        rgb = np.asarray(v.rgb)
        if rgb.dtype != np.uint8:
            rgb = np.clip(rgb, 0.0, 1.0)
        gt_d = np.where(np.isfinite(v.gt_depth), v.gt_depth, np.nan)
        dmax = float(np.nanmax(gt_d)) if np.isfinite(gt_d).any() else 1.0
        images = (
            (v.gt_rgb, {}), (rgb, {}),
            (gt_d, {"cmap": "viridis", "vmin": 0.0, "vmax": dmax}),
            (np.asarray(v.depth, dtype=float), {"cmap": "viridis", "vmin": 0.0, "vmax": dmax}),
            (v.gt_semantic, {"cmap": "tab20", "vmin": 0, "vmax": n_cls - 1,
                             "interpolation": "nearest"}),
            (v.semantic, {"cmap": "tab20", "vmin": 0, "vmax": n_cls - 1,
                          "interpolation": "nearest"}),
        )
        for ax, title, (img, kw) in zip(row, titles, images, strict=True):
            ax.imshow(img, **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title, fontsize=8)
        row[0].set_ylabel(v.name, fontsize=8)
    _save(fig, path)


def write_report(record: RunRecord, out_dir: str | Path) -> ReportFiles:
    """Write ``metrics.json``, ``iterations.csv`` and the PNG plots into ``out_dir``.

    Returns:
        The paths written.

    Raises:
        ReportError: the directory cannot be created or written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        files = ReportFiles(
            metrics=out / "metrics.json",
            iterations=out / "iterations.csv",
            objects_vs_distance=out / "objects_vs_distance.png",
            information=out / "information.png",
            map=out / "map.png",
            views=out / "views.png" if record.views else None,
        )
        files.metrics.write_text(json.dumps(_metrics(record), indent=2, allow_nan=False) + "\n")
        _write_csv(record, files.iterations)
        _plot_objects(record, files.objects_vs_distance)
        _plot_information(record, files.information)
        _plot_map(record, files.map)
        if files.views is not None:
            _plot_views(record, files.views)
    except OSError as err:
        raise ReportError(f"cannot write the report into '{out}': {err}") from err
    return files


def detections_from_core(detections: Sequence[Any], objects: Sequence[GroundTruthObject],
                         radius_m: float) -> tuple[DetectionRecord, ...]:
    """``ap_mapper.objects.Detection``-like items -> records matched to the nearest object.

    A detection matches the nearest ground-truth object of its class within ``radius_m``.
    """
    out = []
    for d in detections:
        c = np.asarray(d.centroid, dtype=np.float64)
        best, best_id = radius_m, -1
        for o in objects:
            if o.class_id == d.class_id:
                dist = float(np.linalg.norm(np.asarray(o.centroid) - c))
                if dist <= best:
                    best, best_id = dist, o.object_id
        out.append(DetectionRecord(int(d.class_id), c, int(d.n_voxels), best_id))
    return tuple(out)
