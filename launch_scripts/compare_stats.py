"""Aggregate finished runs into the planner comparison, and its tables (no ROS).

:func:`load_run` reads a run directory (``metrics.json``, ``iterations.csv``) into a
:class:`RunResult`; :func:`compare_runs` turns runs into the per-run rows, the per-planner
summaries and the objects-vs-distance curves, counting each run's objects at its scene's
matched distance (the smallest final distance flown among the scene's runs);
:func:`format_table` and :func:`format_markdown` are the tables, :func:`write_csv` the
per-run CSV. The plot is :mod:`launch_scripts.compare_plot`'s, running the explorations
:mod:`launch_scripts.compare_run`'s, the command line :mod:`launch_scripts.compare`'s.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from launch_scripts.report import (
    IterationRow,
    ReportError,
    RunRecord,
    objects_found_at,
    read_iterations,
)

__all__ = [
    "CURVE_POINTS",
    "PLANNER_ORDER",
    "CompareError",
    "Comparison",
    "ObjectsCurve",
    "PlannerSummary",
    "RunResult",
    "RunRow",
    "Stat",
    "collect",
    "compare_runs",
    "format_markdown",
    "format_table",
    "load_run",
    "write_csv",
]

PLANNER_ORDER = ("pi", "frontier", "frequency")
"""Planners in the order tables and plots list them (others follow alphabetically)."""
CURVE_POINTS = 200
"""Distance samples of the mean objects-vs-distance curves."""


class CompareError(ValueError):
    """A run directory cannot be read or the comparison cannot be written."""


@dataclass(frozen=True)
class RunResult:
    """One finished run, read back from its run directory."""

    run_dir: Path
    """The run directory."""
    planner: str
    """``pi``, ``frontier`` or ``frequency``."""
    scene: str
    """Scene spec."""
    seed: int
    """Run seed."""
    iterations: tuple[IterationRow, ...]
    """Rows of ``iterations.csv``."""
    objects_total: int
    """Ground-truth objects in the scene."""
    objects_found: int
    """Objects found by the end of the run."""
    distance_m: float
    """Distance flown by the end of the run, metres."""
    psnr_db: float
    """Final NeRF colour PSNR at the test views, dB (nan: not evaluated)."""
    depth_mse_m2: float
    """Final depth MSE, m^2 (nan: not evaluated)."""
    class_ce: float
    """Final class cross-entropy, nats (nan: not evaluated)."""
    coverage_1sigma: float
    """Final depth 1-sigma coverage (nan: not evaluated)."""
    stop_reason: str
    """Why the run ended (``launch_scripts.session.STOP_REASONS``)."""
    collisions: int
    """Trajectories the simulator stopped at a surface."""
    wall_time_s: float
    """Wall time of the run, seconds."""

    @property
    def terminated(self) -> bool:
        """Whether the planner's termination rule ended the run."""
        return self.stop_reason == "rule"

    def found_at(self, distance_m: float) -> int:
        """Objects found by the last iteration at or under ``distance_m`` metres."""
        record = RunRecord(
            planner=self.planner, scene=self.scene, seed=self.seed,
            iterations=self.iterations, path=np.zeros((0, 3)), objects=(),
        )
        return objects_found_at(record, distance_m)


def _nan(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and x is not None else math.nan


def load_run(run_dir: str | Path) -> RunResult:
    """Read a run directory's ``metrics.json`` and ``iterations.csv``.

    Raises:
        CompareError: a file is missing or malformed (the message names it).
    """
    run_dir = Path(run_dir)
    metrics_path = run_dir / "metrics.json"
    try:
        m = json.loads(metrics_path.read_text())
        rows = tuple(read_iterations(run_dir / "iterations.csv"))
        rec = m.get("reconstruction") or {}
        return RunResult(
            run_dir=run_dir,
            planner=str(m["planner"]),
            scene=str(m["scene"]),
            seed=int(m["seed"]),
            iterations=rows,
            objects_total=int(m["objects_total"]),
            objects_found=int(m["objects_found"]),
            distance_m=float(m["distance_m"]),
            psnr_db=_nan(rec.get("psnr_db")),
            depth_mse_m2=_nan(rec.get("depth_mse_m2")),
            class_ce=_nan(rec.get("class_ce")),
            coverage_1sigma=_nan(rec.get("coverage_1sigma")),
            stop_reason=str(m.get("stop_reason") or ("rule" if m.get("terminated") else "")),
            collisions=int(m.get("collisions", 0) or 0),
            wall_time_s=float(m.get("wall_time_s", 0.0) or 0.0),
        )
    except FileNotFoundError as err:
        raise CompareError(f"run directory '{run_dir}' lacks {Path(err.filename).name}") from err
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        if isinstance(err, ReportError):
            raise CompareError(str(err)) from err
        raise CompareError(
            f"'{metrics_path}' is not a run report (metrics.json of launch_scripts.report): "
            f"{type(err).__name__}: {err}"
        ) from err


def collect(dirs: Sequence[Path]) -> tuple[list[RunResult], list[str]]:
    """Load the finished runs among ``dirs``; why the others could not be read, for people."""
    runs, problems = [], []
    for d in dirs:
        try:
            runs.append(load_run(d))
        except CompareError as err:
            problems.append(str(err))
    return runs, problems


@dataclass(frozen=True)
class RunRow:
    """One run in the comparison (one row of ``comparison.csv``)."""

    scene: str
    """Scene spec."""
    planner: str
    """Planner."""
    seed: int
    """Run seed."""
    distance_m: float
    """Final distance flown, metres."""
    matched_distance_m: float
    """The scene's matched distance: the smallest final distance among its runs, metres."""
    objects_total: int
    """Ground-truth objects in the scene."""
    found_matched: int
    """Objects found within the matched distance."""
    found_final: int
    """Objects found by the end of the run."""
    psnr_db: float
    """Final colour PSNR, dB."""
    depth_mse_m2: float
    """Final depth MSE, m^2."""
    class_ce: float
    """Final class cross-entropy, nats."""
    coverage_1sigma: float
    """Final depth 1-sigma coverage."""
    iterations: int
    """Planning iterations."""
    stop_reason: str
    """Why the run ended (rule, distance_budget, wall_budget, max_iterations, stuck, ...)."""
    collisions: int
    """Trajectories the simulator stopped at a surface."""
    wall_time_s: float
    """Wall time, seconds."""

    @property
    def terminated(self) -> bool:
        """Termination rule fired (False: a budget or a failure ended the run)."""
        return self.stop_reason == "rule"


class Stat(NamedTuple):
    """Mean and population standard deviation over runs (nan-aware; nan if none finite)."""

    mean: float
    std: float
    n: int
    """Runs with a finite value."""


def _stat(values: Sequence[float]) -> Stat:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return Stat(math.nan, math.nan, 0)
    return Stat(float(v.mean()), float(v.std()), int(v.size))


@dataclass(frozen=True)
class PlannerSummary:
    """One planner over all its runs (one row of the printed table)."""

    planner: str
    """Planner."""
    runs: int
    """Runs aggregated."""
    found_matched: Stat
    """Objects found at matched distance."""
    found_fraction_matched: Stat
    """Objects found at matched distance / objects in the scene."""
    found_final: Stat
    """Objects found by the end of the run."""
    psnr_db: Stat
    """Final colour PSNR, dB."""
    depth_mse_m2: Stat
    """Final depth MSE, m^2."""
    class_ce: Stat
    """Final class cross-entropy, nats."""
    distance_m: Stat
    """Final distance flown, metres."""


@dataclass(frozen=True)
class ObjectsCurve:
    """Mean objects found vs distance flown of one planner."""

    planner: str
    """Planner."""
    distance_m: np.ndarray
    """(K,) distance samples, metres, from 0 to the planner's longest run."""
    mean: np.ndarray
    """(K,) mean objects found over the runs (one that stopped earlier keeps its final count)."""
    std: np.ndarray
    """(K,) their standard deviation."""
    runs: int
    """Runs averaged."""


@dataclass(frozen=True)
class Comparison:
    """The planner comparison over a set of runs."""

    rows: tuple[RunRow, ...]
    """One per run, ordered by scene, planner, seed."""
    summaries: tuple[PlannerSummary, ...]
    """One per planner."""
    curves: tuple[ObjectsCurve, ...]
    """One per planner."""
    matched_distance_m: dict[str, float]
    """Scene -> matched distance, metres."""


def _planner_key(name: str) -> tuple[int, str]:
    return (PLANNER_ORDER.index(name) if name in PLANNER_ORDER else len(PLANNER_ORDER), name)


def compare_runs(runs: Sequence[RunResult]) -> Comparison:
    """Aggregate runs into the per-run rows, the per-planner table and the curves.

    Args:
        runs: finished runs (any mix of scenes, planners, seeds).

    Returns:
        The comparison.

    Raises:
        CompareError: no runs, or two runs of the same (scene, planner, seed).
    """
    if not runs:
        raise CompareError("no finished runs to compare")
    seen: dict[tuple[str, str, int], Path] = {}
    for r in runs:
        key = (r.scene, r.planner, r.seed)
        if key in seen:
            raise CompareError(
                f"runs '{seen[key]}' and '{r.run_dir}' are both scene {r.scene}, planner "
                f"{r.planner}, seed {r.seed}; compare each combination once"
            )
        seen[key] = r.run_dir
    matched: dict[str, float] = {}
    for r in runs:
        matched[r.scene] = min(matched.get(r.scene, math.inf), r.distance_m)
    ordered = sorted(runs, key=lambda r: (r.scene, _planner_key(r.planner), r.seed))
    rows = tuple(
        RunRow(
            scene=r.scene, planner=r.planner, seed=r.seed, distance_m=r.distance_m,
            matched_distance_m=matched[r.scene], objects_total=r.objects_total,
            found_matched=r.found_at(matched[r.scene]), found_final=r.objects_found,
            psnr_db=r.psnr_db, depth_mse_m2=r.depth_mse_m2, class_ce=r.class_ce,
            coverage_1sigma=r.coverage_1sigma, iterations=len(r.iterations),
            stop_reason=r.stop_reason, collisions=r.collisions, wall_time_s=r.wall_time_s,
        )
        for r in ordered
    )
    planners = sorted({r.planner for r in runs}, key=_planner_key)
    summaries = []
    curves = []
    for p in planners:
        mine = [row for row in rows if row.planner == p]
        summaries.append(
            PlannerSummary(
                planner=p,
                runs=len(mine),
                found_matched=_stat([row.found_matched for row in mine]),
                found_fraction_matched=_stat(
                    [row.found_matched / row.objects_total if row.objects_total else math.nan
                     for row in mine]
                ),
                found_final=_stat([row.found_final for row in mine]),
                psnr_db=_stat([row.psnr_db for row in mine]),
                depth_mse_m2=_stat([row.depth_mse_m2 for row in mine]),
                class_ce=_stat([row.class_ce for row in mine]),
                distance_m=_stat([row.distance_m for row in mine]),
            )
        )
        curves.append(_curve(p, [r for r in runs if r.planner == p]))
    return Comparison(rows, tuple(summaries), tuple(curves), matched)


def _curve(planner: str, runs: Sequence[RunResult]) -> ObjectsCurve:
    longest = max(r.distance_m for r in runs)
    d = np.linspace(0.0, longest, CURVE_POINTS) if longest > 0 else np.zeros(1)
    values = np.array([[r.found_at(x) for x in d] for r in runs], dtype=np.float64)
    return ObjectsCurve(planner, d, values.mean(axis=0), values.std(axis=0), len(runs))


# ---------------------------------------------------------------------------- tables
def _fmt(s: Stat, digits: int = 2) -> str:
    if s.n == 0:
        return "-"
    if s.n == 1:
        return f"{s.mean:.{digits}f}"
    return f"{s.mean:.{digits}f} ± {s.std:.{digits}f}"


def format_table(comparison: Comparison) -> str:
    """The per-planner table as Markdown (mean ± std over scenes and seeds)."""
    matched = ", ".join(
        f"{s}: {d:.1f} m" for s, d in sorted(comparison.matched_distance_m.items())
    )
    lines = [
        f"Matched distance per scene (smallest final distance among its runs): {matched}",
        "",
        "| planner | runs | objects found @ matched distance | fraction found | objects found "
        "(final) | PSNR (dB) | depth MSE (m²) | class CE (nats) | distance flown (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in comparison.summaries:
        lines.append(
            f"| {s.planner} | {s.runs} | {_fmt(s.found_matched, 1)} | "
            f"{_fmt(s.found_fraction_matched)} | {_fmt(s.found_final, 1)} | {_fmt(s.psnr_db)} | "
            f"{_fmt(s.depth_mse_m2, 4)} | {_fmt(s.class_ce, 3)} | {_fmt(s.distance_m, 1)} |"
        )
    return "\n".join(lines)


def _run_table(comparison: Comparison) -> str:
    lines = [
        "| scene | planner | seed | distance (m) | found @ matched | found (final) | objects | "
        "PSNR (dB) | depth MSE (m²) | class CE | iterations | stop reason | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(x: float, digits: int) -> str:
        return f"{x:.{digits}f}" if math.isfinite(x) else "-"

    for r in comparison.rows:
        lines.append(
            f"| {r.scene} | {r.planner} | {r.seed} | {r.distance_m:.1f} | {r.found_matched} | "
            f"{r.found_final} | {r.objects_total} | {f(r.psnr_db, 2)} | "
            f"{f(r.depth_mse_m2, 4)} | {f(r.class_ce, 3)} | {r.iterations} | "
            f"{r.stop_reason or '-'} | {r.collisions} |"
        )
    return "\n".join(lines)


def format_markdown(comparison: Comparison) -> str:
    """The text of ``comparison.md``: the per-planner table, then the per-run table."""
    return (
        "# Planner comparison\n\n" + format_table(comparison)
        + "\n\nReconstruction figures are those of each run's final NeRF at the "
        "ground-truth test views; objects are counted at the scene's matched distance.\n\n"
        "## Runs\n\n" + _run_table(comparison) + "\n"
    )


def write_csv(comparison: Comparison, path: Path) -> None:
    """Write ``comparison.csv``: a header of :class:`RunRow`'s fields, then one row per run.

    Raises:
        OSError: the file cannot be written.
    """
    names = [f.name for f in fields(RunRow)]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        for row in comparison.rows:
            writer.writerow([getattr(row, n) for n in names])
