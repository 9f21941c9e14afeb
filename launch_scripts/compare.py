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

The parts live in their own modules, and every name of them is importable from here:
:mod:`launch_scripts.compare_run` runs the grid, :mod:`launch_scripts.compare_stats` loads
and aggregates the runs and formats the tables, :mod:`launch_scripts.compare_plot` draws the
plot. This module holds the command line and :func:`write_comparison`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

# The comparison's parts, re-exported here (benchmarks/bench_explore.py and the tests import
# them from launch_scripts.compare).
from launch_scripts.compare_plot import plot_comparison
from launch_scripts.compare_run import RunSpec, RunStatus, explore_argv, grid_specs, run_grid
from launch_scripts.compare_stats import (
    CURVE_POINTS,
    PLANNER_ORDER,
    CompareError,
    Comparison,
    ObjectsCurve,
    PlannerSummary,
    RunResult,
    RunRow,
    Stat,
    collect,
    compare_runs,
    format_markdown,
    format_table,
    load_run,
    write_csv,
)

__all__ = [
    "CURVE_POINTS",
    "PLANNER_ORDER",
    "CompareError",
    "Comparison",
    "ComparisonFiles",
    "ObjectsCurve",
    "PlannerSummary",
    "RunResult",
    "RunRow",
    "RunSpec",
    "RunStatus",
    "Stat",
    "collect",
    "compare_runs",
    "explore_argv",
    "format_markdown",
    "format_table",
    "grid_specs",
    "load_run",
    "main",
    "plot_comparison",
    "run_grid",
    "write_comparison",
    "write_csv",
]


class ComparisonFiles(NamedTuple):
    """Paths written by :func:`write_comparison`."""

    plot: Path
    """``comparison.png``."""
    csv: Path
    """``comparison.csv``."""
    markdown: Path
    """``comparison.md``."""



def write_comparison(comparison: Comparison, out_dir: str | Path) -> ComparisonFiles:
    """Write ``comparison.png``, ``comparison.csv`` and ``comparison.md`` into ``out_dir``.

    Raises:
        CompareError: the directory cannot be written.
    """
    out = Path(out_dir)
    files = ComparisonFiles(out / "comparison.png", out / "comparison.csv", out / "comparison.md")
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_csv(comparison, files.csv)
        files.markdown.write_text(format_markdown(comparison))
        plot_comparison(comparison, files.plot)
    except OSError as err:
        raise CompareError(f"cannot write the comparison into '{out}': {err}") from err
    return files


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
