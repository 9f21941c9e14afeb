"""Exploration benchmark: the three planners on two generated scenes, same distance budget.

For each (scene, planner) it runs ``python -m launch_scripts.explore`` (through
:func:`launch_scripts.compare.run_grid`, so Ctrl-C stops the running exploration cleanly) and
prints:

1. objects found at 25 / 50 / 100 % of the distance budget (a run that terminated earlier
   keeps its final count);
2. wall time per planning iteration, split into waiting for training (``train_s``), rendering
   for the planner (``render_s``), planning (``plan_s``), flight (``flight_s``) and the rest
   (``other``: waiting for odometry and the occupancy slice, diagnostics latency), from each
   run's ``iterations.csv``;
3. the planner comparison table of :mod:`launch_scripts.compare`.

Run::

    .venv/bin/python benchmarks/bench_explore.py --profile tiny --distance-budget 4
    .venv/bin/python benchmarks/bench_explore.py --profile default --distance-budget 30

Results (run directories, comparison.*, bench.json) go to ``--out`` (default
``runs/bench_explore-<time>``); an existing ``--out`` reuses its finished runs.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from launch_scripts.compare import (
    RunResult,
    collect,
    compare_runs,
    format_table,
    grid_specs,
    run_grid,
    write_comparison,
)

FRACTIONS = (0.25, 0.5, 1.0)
"""Fractions of the distance budget at which objects found are reported."""
PARTS = ("train_s", "render_s", "plan_s", "flight_s")
"""Per-iteration wall-time columns of iterations.csv."""


def found_at_budget(run: RunResult, budget_m: float) -> dict[str, int]:
    """Objects found by ``run`` at each fraction of the distance budget."""
    return {f"{int(f * 100)}%": run.found_at(f * budget_m) for f in FRACTIONS}


def time_split(run: RunResult) -> dict[str, float]:
    """Mean wall time per iteration, seconds: each part, ``other`` and ``total``.

    ``total`` is the mean gap between consecutive planning times (``elapsed_s``); the gap
    after iteration k holds its flight and iteration k+1's wait for training, rendering and
    planning, and the parts are averaged over the same iterations. Row 0 (the start) is left
    out; a run with one planned iteration reports that iteration alone.
    """
    rows = [r for r in run.iterations if r.iteration > 0]  # row 0: the start (spin)
    if not rows:
        return {k: math.nan for k in (*PARTS, "other", "total")}
    elapsed = np.array([r.elapsed_s for r in rows], dtype=np.float64)
    if len(rows) > 1:
        before, after = rows[1:], rows[:-1]
        total = float(np.mean(np.diff(elapsed)))
    else:
        before = after = rows
        total = float(elapsed[0] + rows[0].flight_s)
    out = {k: float(np.mean([getattr(r, k) for r in before])) for k in PARTS[:3]}
    out["flight_s"] = float(np.mean([r.flight_s for r in after]))
    out["other"] = max(0.0, total - sum(out.values()))
    out["total"] = total
    return out


def _tables(runs: Sequence[RunResult], budget_m: float) -> tuple[str, str]:
    order = {"pi": 0, "frontier": 1, "frequency": 2}
    runs = sorted(runs, key=lambda r: (r.scene, order.get(r.planner, 3), r.seed))
    heads = [f"@{int(f * 100)}% ({f * budget_m:.1f} m)" for f in FRACTIONS]
    found = [
        "| scene | planner | seed | " + " | ".join(heads)
        + " | objects | distance (m) | iterations | wall (s) | stop reason | collisions |",
        "|---|---|---|" + "---|" * len(heads) + "---|---|---|---|---|---|",
    ]
    timing = [
        "| scene | planner | seed | train (s) | render (s) | plan (s) | flight (s) | other (s) "
        "| per iteration (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        at = found_at_budget(r, budget_m)
        found.append(
            f"| {r.scene} | {r.planner} | {r.seed} | " + " | ".join(str(v) for v in at.values())
            + f" | {r.objects_total} | {r.distance_m:.1f} | {len(r.iterations)} | "
            f"{r.wall_time_s:.0f} | {r.stop_reason or '-'} | {r.collisions} |"
        )
        t = time_split(r)
        timing.append(
            f"| {r.scene} | {r.planner} | {r.seed} | "
            + " | ".join(f"{t[k]:.2f}" for k in (*PARTS, "other", "total")) + " |"
        )
    return "\n".join(found), "\n".join(timing)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profile", default="default", help="tiny | default | paper | path.yaml")
    p.add_argument("--distance-budget", type=float, default=30.0, help="metres per run")
    p.add_argument("--scenes", nargs="+", default=["0", "1"], help="generator seeds")
    p.add_argument("--planners", nargs="+", default=["pi", "frontier", "frequency"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="default runs/bench_explore-<time>")
    p.add_argument("--single-process", action="store_true")
    p.add_argument("--max-wall", type=float, default=None, help="seconds per run")
    p.add_argument("--no-run", action="store_true", help="only report the runs in --out")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; returns 0 when every run finished."""
    args = _parser().parse_args(argv)
    if not args.distance_budget > 0:
        print("bench_explore: --distance-budget must be > 0 metres", file=sys.stderr)
        return 2
    out: Path = args.out or Path("runs") / time.strftime("bench_explore-%Y%m%d-%H%M%S")
    specs = grid_specs(args.scenes, args.planners, [args.seed])
    interrupted = threading.Event()
    failed = 0
    t0 = time.monotonic()
    if not args.no_run:
        out.mkdir(parents=True, exist_ok=True)

        def _on_signal(_signum: int, _frame: Any) -> None:
            interrupted.set()

        previous = signal.signal(signal.SIGINT, _on_signal)
        try:
            statuses = run_grid(
                specs, out, profile=args.profile, distance_budget=args.distance_budget,
                single_process=args.single_process, interrupted=interrupted,
                extra=["--max-wall", str(args.max_wall)] if args.max_wall else [],
            )
        finally:
            signal.signal(signal.SIGINT, previous)
        failed = sum(s.returncode != 0 for s in statuses)
    runs, problems = collect([out / s.name for s in specs])
    for problem in problems:
        print(f"bench_explore: skipped: {problem}", file=sys.stderr)
    if not runs:
        print("bench_explore: no finished runs", file=sys.stderr)
        return 1
    found, timing = _tables(runs, args.distance_budget)
    comparison = compare_runs(runs)
    write_comparison(comparison, out)
    print(f"\nprofile {args.profile}, distance budget {args.distance_budget:.1f} m, "
          f"{len(runs)} runs, {time.monotonic() - t0:.0f} s\n")
    print("Objects found at fractions of the distance budget\n\n" + found + "\n")
    print("Wall time per planning iteration (mean)\n\n" + timing + "\n")
    print("Planner comparison\n\n" + format_table(comparison) + "\n")
    stops: dict[str, int] = {}
    for r in runs:
        stops[r.stop_reason or "-"] = stops.get(r.stop_reason or "-", 0) + 1
    print("Stop reasons: " + ", ".join(f"{k} {v}" for k, v in sorted(stops.items()))
          + f"; collisions {sum(r.collisions for r in runs)} (goal 0); runs stuck "
          f"{stops.get('stuck', 0)} (goal 0)\n")
    (out / "bench.json").write_text(json.dumps({
        "profile": args.profile, "distance_budget_m": args.distance_budget,
        "runs": [
            {"scene": r.scene, "planner": r.planner, "seed": r.seed,
             "found_at_budget": found_at_budget(r, args.distance_budget),
             "objects_total": r.objects_total, "distance_m": r.distance_m,
             "iterations": len(r.iterations), "wall_time_s": r.wall_time_s,
             "stop_reason": r.stop_reason, "collisions": r.collisions,
             "time_per_iteration_s": {k: (v if math.isfinite(v) else None)
                                      for k, v in time_split(r).items()}}
            for r in runs
        ],
    }, indent=1) + "\n")
    print(f"bench_explore: results in {out}")
    if interrupted.is_set():
        return 130
    return 1 if failed or problems else 0


if __name__ == "__main__":
    sys.exit(main())
