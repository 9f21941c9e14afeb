r"""Compare planners on the same scenes, seeds and distance budget (the paper's comparison).

Usage::

    python -m launch_scripts.compare --scenes 0 1 --planners pi frontier frequency \
        --seeds 0 --profile default --distance-budget 40 --out runs/compare

Runs ``python -m launch_scripts.explore`` once per (scene, planner, seed), one after the other,
into ``DIR/<scene>_<planner>_<seed>/`` (a directory that already holds a ``metrics.json`` is
reused, so an interrupted comparison resumes), forwards Ctrl-C to the running exploration,
then writes into ``DIR``:

- ``comparison.png``: objects found vs distance flown per planner, mean over scenes and seeds;
- ``comparison.csv``: one row per run;
- ``comparison.md``: the per-planner table (objects found at matched distance, PSNR, depth MSE,
  class CE) and the per-run table; the per-planner table is also printed.

The matched distance of a scene is the smallest final distance flown among its runs, so every
planner is credited with what it found within the same distance. The aggregation
(:func:`load_run`, :func:`compare_runs`, :func:`write_comparison`) is pure and needs no ROS.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from launch_scripts.report import (
    IterationRow,
    ReportError,
    RunRecord,
    objects_found_at,
    read_iterations,
)

__all__ = [
    "Comparison",
    "CompareError",
    "ComparisonFiles",
    "ObjectsCurve",
    "PlannerSummary",
    "RunResult",
    "RunRow",
    "RunSpec",
    "RunStatus",
    "compare_runs",
    "explore_argv",
    "format_table",
    "load_run",
    "main",
    "run_grid",
    "write_comparison",
]

PLANNER_ORDER = ("pi", "frontier", "frequency")
"""Planners in the order tables and plots list them (others follow alphabetically)."""
CURVE_POINTS = 200
"""Distance samples of the mean objects-vs-distance curves."""


class CompareError(ValueError):
    """A run directory cannot be read or the comparison cannot be written."""


# ---------------------------------------------------------------------------- loading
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


# ---------------------------------------------------------------------------- aggregation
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


# ---------------------------------------------------------------------------- output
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


class ComparisonFiles(NamedTuple):
    """Paths written by :func:`write_comparison`."""

    plot: Path
    """``comparison.png``."""
    csv: Path
    """``comparison.csv``."""
    markdown: Path
    """``comparison.md``."""


def _plot(comparison: Comparison, path: Path) -> None:
    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for c in comparison.curves:
        (line,) = ax.step(c.distance_m, c.mean, where="post", lw=1.8,
                          label=f"{c.planner} ({c.runs} run{'s' if c.runs > 1 else ''})")
        if c.runs > 1:
            ax.fill_between(c.distance_m, c.mean - c.std, c.mean + c.std, step="post",
                            color=line.get_color(), alpha=0.15, lw=0)
    for scene, d in sorted(comparison.matched_distance_m.items()):
        ax.axvline(d, color="0.5", ls=":", lw=1)
        ax.annotate(f"matched ({scene})", (d, 0), xytext=(2, 2), textcoords="offset points",
                    fontsize=6, color="0.4", rotation=90)
    ax.set_xlabel("distance flown (m)")
    ax.set_ylabel("objects localized (mean over scenes and seeds)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("objects found vs distance")
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)


def write_comparison(comparison: Comparison, out_dir: str | Path) -> ComparisonFiles:
    """Write ``comparison.png``, ``comparison.csv`` and ``comparison.md`` into ``out_dir``.

    Raises:
        CompareError: the directory cannot be written.
    """
    out = Path(out_dir)
    files = ComparisonFiles(out / "comparison.png", out / "comparison.csv", out / "comparison.md")
    try:
        out.mkdir(parents=True, exist_ok=True)
        names = [f.name for f in fields(RunRow)]
        with files.csv.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            for row in comparison.rows:
                writer.writerow([getattr(row, n) for n in names])
        files.markdown.write_text(
            "# Planner comparison\n\n" + format_table(comparison)
            + "\n\nReconstruction figures are those of each run's final NeRF at the "
            "ground-truth test views; objects are counted at the scene's matched distance.\n\n"
            "## Runs\n\n" + _run_table(comparison) + "\n"
        )
        _plot(comparison, files.plot)
    except OSError as err:
        raise CompareError(f"cannot write the comparison into '{out}': {err}") from err
    return files


# ---------------------------------------------------------------------------- running
@dataclass(frozen=True)
class RunSpec:
    """One exploration of the grid."""

    scene: str
    """Scene spec (generator seed or path)."""
    planner: str
    """Planner."""
    seed: int
    """Seed."""

    @property
    def name(self) -> str:
        """Run directory name ``<scene>_<planner>_<seed>`` (a path scene by its last part)."""
        scene = self.scene if re.fullmatch(r"\d+", self.scene) else Path(self.scene).name
        scene = re.sub(r"[^A-Za-z0-9_.-]+", "-", scene) or "scene"
        return f"{scene}_{self.planner}_{self.seed}"


class RunStatus(NamedTuple):
    """How one exploration of the grid ended."""

    spec: RunSpec
    """Which run."""
    run_dir: Path
    """Its directory."""
    returncode: int
    """explore's exit status (0 = evaluated; -1 = not started, reused when ``reused``)."""
    reused: bool
    """The directory already held a finished run, so it was not run again."""
    message: str
    """One line for people."""


def explore_argv(
    spec: RunSpec,
    run_dir: Path,
    *,
    profile: str,
    distance_budget: float | None,
    single_process: bool = False,
    extra: Sequence[str] = (),
) -> list[str]:
    """The ``python -m launch_scripts.explore`` command line of one run."""
    argv = ["python", "-m", "launch_scripts.explore", "--profile", profile, "--scene",
            spec.scene, "--planner", spec.planner, "--seed", str(spec.seed), "--out",
            str(run_dir)]
    if distance_budget is not None:
        argv += ["--distance-budget", str(distance_budget)]
    if single_process:
        argv.append("--single-process")
    return argv + list(extra)


def run_grid(
    specs: Sequence[RunSpec],
    out_dir: Path,
    *,
    profile: str,
    distance_budget: float | None,
    single_process: bool = False,
    extra: Sequence[str] = (),
    interrupted: threading.Event | None = None,
    verbose: bool = False,
) -> list[RunStatus]:
    """Run the explorations one after the other (each on its own ROS domain).

    A run directory that already holds ``metrics.json`` is reused. Each exploration's output
    goes to ``out_dir/logs/<run>.log`` (to the terminal with ``verbose``). When
    ``interrupted`` is set, the running exploration gets SIGINT (it stops its nodes) and no
    further run starts.

    Returns:
        One status per run started or reused, in order.
    """
    from launch_scripts.supervisor import Supervisor

    interrupted = interrupted or threading.Event()
    statuses: list[RunStatus] = []
    for i, spec in enumerate(specs):
        if interrupted.is_set():
            break
        run_dir = out_dir / spec.name
        head = f"[{i + 1}/{len(specs)}] {spec.name}"
        if _finished(run_dir):
            statuses.append(RunStatus(spec, run_dir, 0, True, f"{head}: reused finished run"))
            print(statuses[-1].message, flush=True)
            continue
        if run_dir.exists():  # an interrupted or failed run: start it again
            shutil.rmtree(run_dir)
        print(f"{head}: exploring ...", flush=True)
        sup = Supervisor(log_dir=None if verbose else out_dir / "logs")
        argv = explore_argv(spec, run_dir, profile=profile, distance_budget=distance_budget,
                            single_process=single_process, extra=extra)
        t0 = time.monotonic()
        sup.start(spec.name, argv)
        while sup.poll() is None and not interrupted.is_set():
            time.sleep(0.2)
        stopped = interrupted.is_set() and sup.poll() is None
        code = sup.stop_all(timeout_s=60.0)[spec.name]
        wall = time.monotonic() - t0
        if stopped:
            message = f"{head}: interrupted after {wall:.0f} s"
        elif code == 0:
            message = f"{head}: done in {wall:.0f} s{_summary(run_dir)}"
        else:
            tail = "" if verbose else "\n" + sup.log_tail(spec.name, 8)
            message = (
                f"{head}: explore exited with status {code} after {wall:.0f} s (log: "
                f"{out_dir / 'logs' / (spec.name + '.log') if not verbose else 'terminal'})"
                f"{tail}"
            )
        statuses.append(RunStatus(spec, run_dir, code, False, message))
        print(message, flush=True)
    return statuses


def _finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that ended on its own (not interrupted, no node died).

    Failed and interrupted runs write ``metrics.json`` too (nothing they found is lost), but
    a rerun of the grid runs them again.
    """
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return m.get("stop_reason") not in ("interrupted", "node_died")


def _summary(run_dir: Path) -> str:
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return ""
    rec = m.get("reconstruction") or {}
    psnr = rec.get("psnr_db")
    return (
        f": {m.get('objects_found')}/{m.get('objects_total')} objects, "
        f"{float(m.get('distance_m', 0.0)):.1f} m"
        + (f", PSNR {psnr:.2f} dB" if isinstance(psnr, int | float) else "")
    )


def grid_specs(
    scenes: Sequence[str], planners: Sequence[str], seeds: Sequence[int]
) -> list[RunSpec]:
    """Every (scene, planner, seed), scene-major."""
    return [RunSpec(str(s), p, int(k)) for s in scenes for k in seeds for p in planners]


def collect(dirs: Sequence[Path]) -> tuple[list[RunResult], list[str]]:
    """Load the finished runs among ``dirs``; why the others could not be read, for people."""
    runs, problems = [], []
    for d in dirs:
        try:
            runs.append(load_run(d))
        except CompareError as err:
            problems.append(str(err))
    return runs, problems


def _parser() -> argparse.ArgumentParser:
    from launch_scripts.explore import PLANNERS

    p = argparse.ArgumentParser(
        prog="python -m launch_scripts.compare", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--scenes", nargs="+", default=["0"],
                   help="scene specs (family:seed, seeds or paths)")
    p.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--profile", default="default", help="tiny | default | paper | path.yaml")
    p.add_argument("--distance-budget", type=float, default=None,
                   help="metres, the same for every run (default: the profile's)")
    p.add_argument("--out", type=Path, required=True, help="comparison directory")
    p.add_argument("--single-process", action="store_true", help="each run in one process")
    p.add_argument("--max-wall", type=float, default=None, help="seconds per run (explore's)")
    p.add_argument("--no-run", action="store_true",
                   help="only aggregate the run directories already in --out")
    p.add_argument("--verbose", action="store_true", help="explore output to the terminal")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status.

    0: every run finished and the comparison was written; 1: some run failed (the comparison
    covers the others); 130: interrupted by Ctrl-C; 2: bad arguments.
    """
    args = _parser().parse_args(argv)
    if args.distance_budget is not None and not args.distance_budget > 0:
        print("compare: error: --distance-budget must be > 0 metres", file=sys.stderr)
        return 2
    specs = grid_specs(args.scenes, args.planners, args.seeds)
    out: Path = args.out
    interrupted = threading.Event()
    failed = 0
    if not args.no_run:
        out.mkdir(parents=True, exist_ok=True)
        extra = ["--max-wall", str(args.max_wall)] if args.max_wall is not None else []

        def _on_signal(_signum: int, _frame: Any) -> None:
            interrupted.set()

        previous = signal.signal(signal.SIGINT, _on_signal)
        previous_term = signal.signal(signal.SIGTERM, _on_signal)
        try:
            statuses = run_grid(
                specs, out, profile=args.profile, distance_budget=args.distance_budget,
                single_process=args.single_process, extra=extra, interrupted=interrupted,
                verbose=args.verbose,
            )
        finally:
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, previous_term)
        failed = sum(s.returncode != 0 for s in statuses)
    runs, problems = collect([out / s.name for s in specs])
    for problem in problems:
        print(f"compare: skipped: {problem}", file=sys.stderr)
    try:
        comparison = compare_runs(runs)
        files = write_comparison(comparison, out)
    except CompareError as err:
        print(f"compare: error: {err}", file=sys.stderr)
        return 130 if interrupted.is_set() else 1
    print(format_table(comparison))
    print(f"compare: wrote {files.plot}, {files.csv}, {files.markdown}")
    if interrupted.is_set():
        print("compare: interrupted; the comparison covers the finished runs", file=sys.stderr)
        return 130
    return 1 if failed or problems else 0


if __name__ == "__main__":
    sys.exit(main())
