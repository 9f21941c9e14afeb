"""Exploration benchmark: the three planners over several scenes and seeds, per-scene budgets.

For each scene it first builds the ground-truth **oracle tour** (:mod:`ap_sim.oracle`: greedy
360-degree panoramas at flight height joined by grid shortest paths) and sets the scene's
distance budget to ``--budget-factor`` times the oracle's distance to see every visible object
(or ``--distance-budget`` for all). Then for each (scene, seed, planner) it runs
``python -m launch_scripts.explore`` (through :func:`launch_scripts.compare.run_grid`, so
Ctrl-C stops the running exploration cleanly) and prints:

1. objects found at 25 / 50 / 100 % of the budget, the stop reason and collisions per run;
2. per planner (mean ± std over scenes and seeds): the area under the found-fraction vs
   distance curve over the first half of the budget (``AUC½``: the mean fraction of the
   scene's objects found over [0, budget / 2]), found fractions at 25 / 50 / 100 %, PSNR and
   depth MSE of the final NeRF with the mean distance flown (a planner that stops early by
   its rule has seen less: not a matched-distance comparison), the runs that ended by the
   rule, stuck runs and collisions; PI's AUC½ as a multiple of each baseline's;
3. per scene: the oracle's distance to 80 % of the objects and each run's 80 %-distance as a
   multiple of it (inf: never reached 80 %);
4. PI's information early vs late in each run (best candidate, and its excess over the best
   already-flown group of views) and the termination rule replayed on each PI run's recorded
   information for the profile's threshold and ``--replay-thresholds`` (where it would have
   fired, with the share of objects found by then; the rule never changes a choice, so a run
   with the rule switched off (``threshold: 0``, large ``patience``) flies its whole budget
   and the replay tells what each threshold would have done);
5. wall time per planning iteration split into training wait, rendering, planning, flight;
6. the planner comparison table of :mod:`launch_scripts.compare`.

Run::

    .venv/bin/python benchmarks/bench_explore.py --profile tiny --scenes 0 --seeds 0 \
        --distance-budget 4
    .venv/bin/python benchmarks/bench_explore.py   # default: 3 scenes of 2+ families x 2 seeds
    # PI may fly on to twice each budget, so its termination rule can fire (the figures
    # at the budget are the same; the summary counts the rule endings after >= 95 %):
    .venv/bin/python benchmarks/bench_explore.py --planners pi --overrun 2

Results (run directories, oracle.json, comparison.*, bench.json, bench_explore.png) go to
``--out`` (default ``runs/bench_explore-<time>``); an existing ``--out`` reuses its finished
runs.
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
    RunSpec,
    collect,
    compare_runs,
    format_table,
    run_grid,
    write_comparison,
)

FRACTIONS = (0.25, 0.5, 1.0)
"""Fractions of the distance budget at which objects found are reported."""
PARTS = ("train_s", "render_s", "plan_s", "flight_s")
"""Per-iteration wall-time columns of iterations.csv."""
DEFAULT_SCENES = ("apartment:0", "loft:1", "ring:2")
"""Three scenes of three generator families (ap_sim.families.FAMILIES; the office family
is about twice the size and needs about twice the budget and time)."""
AUC_POINTS = 101
"""Samples of the found-fraction curve over the first half of the budget."""


def found_at_budget(run: RunResult, budget_m: float) -> dict[str, int]:
    """Objects found by ``run`` at each fraction of the distance budget."""
    return {f"{int(f * 100)}%": run.found_at(f * budget_m) for f in FRACTIONS}


RULE_GOAL = 0.95
"""Share of the objects the termination rule should have found when it fires (issue 11)."""


def found_at_end(run: RunResult) -> float:
    """Share of the scene's objects found when the run ended (0 for no iterations)."""
    end = run.iterations[-1].objects_found if run.iterations else 0
    return end / max(1, run.objects_total)


def auc_first_half(run: RunResult, budget_m: float) -> float:
    """Mean fraction of the scene's objects found over distances [0, budget / 2]."""
    if run.objects_total == 0:
        return math.nan
    d = np.linspace(0.0, 0.5 * budget_m, AUC_POINTS)
    return float(np.mean([run.found_at(x) for x in d]) / run.objects_total)


def oracle_auc_half(oracle: dict[str, Any], budget_m: float) -> float:
    """The oracle tour's :func:`auc_first_half` (objects count once its panorama is taken).

    Not an upper bound (the tour is greedy and counts nothing seen between panoramas), but the
    scale of what is reachable: a planner's AUC½ cannot exceed 1 and starts from what the
    spawn sees.
    """
    curve = oracle.get("curve")
    if not curve or not oracle.get("objects_total"):
        return math.nan
    dist, seen = np.asarray(curve["distance_m"]), np.asarray(curve["seen"])
    d = np.linspace(0.0, 0.5 * budget_m, AUC_POINTS)
    idx = np.searchsorted(dist, d, side="right") - 1
    return float(np.mean(seen[np.clip(idx, 0, None)]) / oracle["objects_total"])


SNAPSHOT_FRACTION = 0.5
"""The matched distance for reconstruction metrics, as a fraction of the scene's budget."""


def matched_metrics(run: RunResult, budget_m: float) -> dict[str, float]:
    """PSNR and depth MSE of the map at ``SNAPSHOT_FRACTION`` of the budget (nan: none).

    From ``metrics.json``'s ``at_distance`` (``--snapshot-at``): a run that stopped sooner
    is scored by its final map, which is the map it had at that distance.
    """
    target = round(SNAPSHOT_FRACTION * budget_m, 1)
    try:
        entries = json.loads((run.run_dir / "metrics.json").read_text()).get("at_distance", [])
    except (OSError, ValueError):
        entries = []
    for e in entries:
        if abs(float(e.get("target_m", -1)) - target) < 0.05:
            return {"psnr_db": float(e.get("psnr_db", math.nan)),
                    "depth_mse_m2": float(e.get("depth_mse_m2", math.nan)),
                    "reached": bool(e.get("reached", False))}
    return {"psnr_db": math.nan, "depth_mse_m2": math.nan, "reached": False}


def distance_to_fraction(run: RunResult, fraction: float) -> float:
    """Distance flown when ``fraction`` of the objects were first found (inf: never)."""
    need = math.ceil(fraction * run.objects_total - 1e-9)
    for row in run.iterations:
        if row.objects_found >= need:
            return float(row.distance_m)
    return math.inf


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


def _ms(values: Sequence[float], digits: int = 2) -> str:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def _order(runs: Sequence[RunResult]) -> list[RunResult]:
    order = {"pi": 0, "frontier": 1, "frequency": 2}
    return sorted(runs, key=lambda r: (r.scene, order.get(r.planner, 3), r.seed))


def run_table(runs: Sequence[RunResult], budgets: dict[str, float],
              oracle: dict[str, dict[str, float]]) -> str:
    """Per run: objects found at the budget fractions, 80 %-distance vs the oracle, ending."""
    lines = [
        "| scene | planner | seed | budget (m) | @25% | @50% | @100% | objects | AUC½ | "
        "80 % at (m) | × oracle | distance (m) | found at the end | iterations | stop reason "
        "| collisions | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in _order(runs):
        b = budgets[r.scene]
        at = found_at_budget(r, b)
        d80 = distance_to_fraction(r, 0.8)
        o80 = oracle.get(r.scene, {}).get("distance_80_m", math.nan)
        lines.append(
            f"| {r.scene} | {r.planner} | {r.seed} | {b:.1f} | "
            + " | ".join(str(v) for v in at.values())
            + f" | {r.objects_total} | {auc_first_half(r, b):.3f} | {d80:.1f} | "
            f"{d80 / o80 if o80 > 0 else math.nan:.2f} | {r.distance_m:.1f} | "
            f"{100 * found_at_end(r):.0f} % | {len(r.iterations)} | {r.stop_reason or '-'} | "
            f"{r.collisions} | {r.wall_time_s:.0f} |"
        )
    return "\n".join(lines)


def planner_summary(
    runs: Sequence[RunResult], budgets: dict[str, float],
    oracle: dict[str, dict[str, Any]] | None = None,
) -> tuple[str, dict]:
    """Per planner over scenes and seeds: the figures of the issue's goals, and the ratios.

    With ``oracle``, a last row gives the oracle tour's AUC½ over the same scenes and seeds.
    """
    comparison = compare_runs(runs)
    rows = {(r.scene, r.planner, r.seed): r for r in comparison.rows}
    planners = [p for p in ("pi", "frontier", "frequency") if any(r.planner == p for r in runs)]
    planners += sorted({r.planner for r in runs} - set(planners))
    lines = [
        "| planner | runs | AUC½ | found @25% | found @50% | found @100% | final PSNR (dB) "
        "| final depth MSE (m²) | PSNR @½ budget (dB) | depth MSE @½ (m²) "
        "| distance flown (m) | ended by rule (≥ 95 % found) | stuck | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    summary: dict[str, dict[str, Any]] = {}
    for p in planners:
        mine = [r for r in runs if r.planner == p]
        auc = [auc_first_half(r, budgets[r.scene]) for r in mine]
        frac = {f: [r.found_at(f * budgets[r.scene]) / max(1, r.objects_total) for r in mine]
                for f in FRACTIONS}
        psnr = [rows[r.scene, r.planner, r.seed].psnr_db for r in mine]
        dmse = [rows[r.scene, r.planner, r.seed].depth_mse_m2 for r in mine]
        matched = [matched_metrics(r, budgets[r.scene]) for r in mine]
        m_psnr = [m["psnr_db"] for m in matched]
        m_dmse = [m["depth_mse_m2"] for m in matched]
        rule = sum(r.stop_reason == "rule" for r in mine)
        rule95 = sum(r.stop_reason == "rule" and found_at_end(r) >= RULE_GOAL for r in mine)
        stuck = sum(r.stop_reason == "stuck" for r in mine)
        coll = sum(r.collisions for r in mine)
        lines.append(
            f"| {p} | {len(mine)} | {_ms(auc, 3)} | " + " | ".join(_ms(frac[f]) for f in FRACTIONS)
            + f" | {_ms(psnr)} | {_ms(dmse, 4)} | {_ms(m_psnr)} | {_ms(m_dmse, 4)} | "
            f"{_ms([r.distance_m for r in mine], 1)} | "
            f"{rule}/{len(mine)} ({rule95}) | {stuck} | {coll} |"
        )
        summary[p] = {
            "runs": len(mine), "auc_half": float(np.nanmean(auc)) if mine else math.nan,
            "auc_half_std": float(np.nanstd(auc)) if mine else math.nan,
            "psnr_db": float(np.nanmean(psnr)) if mine else math.nan,
            "depth_mse_m2": float(np.nanmean(dmse)) if mine else math.nan,
            "psnr_half_db": _nanmean(m_psnr), "depth_mse_half_m2": _nanmean(m_dmse),
            "ended_by_rule": rule, "ended_by_rule_after_95": rule95, "stuck": stuck,
            "collisions": coll,
        }
    if oracle:
        cells = sorted({(r.scene, r.seed) for r in runs})
        auc = [oracle_auc_half(oracle.get(sc, {}), budgets[sc]) for sc, _ in cells]
        lines.append(f"| oracle tour | {len(cells)} | {_ms(auc, 3)} |" + " |" * 11)
        summary["oracle"] = {"auc_half": _nanmean(auc)}
    text = "\n".join(lines)
    if "pi" in summary:
        for base in ("frontier", "frequency"):
            if base in summary and summary[base]["auc_half"] > 0:
                ratio = summary["pi"]["auc_half"] / summary[base]["auc_half"]
                summary["pi"][f"auc_half_vs_{base}"] = ratio
                text += f"\n\nPI AUC½ / {base} AUC½ = {ratio:.3f}"
                if "oracle" in summary and math.isfinite(summary["oracle"]["auc_half"]):
                    text += (f" (oracle tour / {base}: "
                             f"{summary['oracle']['auc_half'] / summary[base]['auc_half']:.3f})")
    return text, summary


def _nanmean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def information_trend(run: RunResult) -> dict[str, float]:
    """The chosen candidate's information and the flown reference's, early and late.

    ``early``/``late``: means over the first and last third of the planned iterations (at
    least one each) of ``best_pi`` and of ``best_pi - reference_pi``; ``above``: the share of
    iterations whose best candidate scored above the best flown group.
    """
    rows = [r for r in run.iterations
            if r.iteration > 0 and math.isfinite(r.best_pi) and math.isfinite(r.reference_pi)]
    if not rows:
        return {k: math.nan for k in ("best_early", "best_late", "excess_early",
                                      "excess_late", "above")}
    k = max(1, len(rows) // 3)
    best = np.array([r.best_pi for r in rows])
    excess = best - np.array([r.reference_pi for r in rows])
    return {"best_early": float(best[:k].mean()), "best_late": float(best[-k:].mean()),
            "excess_early": float(excess[:k].mean()), "excess_late": float(excess[-k:].mean()),
            "above": float(np.mean(excess > 0))}


def information_table(runs: Sequence[RunResult]) -> str:
    """Per PI run: does the chosen information fall, and do flown views score below it?"""
    lines = [
        "| scene | seed | best early | best late | excess early | excess late | "
        "best > flown |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in _order(runs):
        if r.planner != "pi":
            continue
        t = information_trend(r)
        lines.append(
            f"| {r.scene} | {r.seed} | {t['best_early']:.2f} | {t['best_late']:.2f} | "
            f"{t['excess_early']:.2f} | {t['excess_late']:.2f} | {100 * t['above']:.0f} % |"
        )
    return "\n".join(lines)


def replay_rule(run: RunResult, threshold: float, patience: int,
                relative: float = 0.0, window: int = 0) -> dict[str, float]:
    """Where the termination rule would have fired on a run's recorded information.

    The rule only stops a run (it never changes the choice), so replaying
    :class:`ap_planner.information.Termination` on the recorded sequence of ``best_pi -
    reference_pi`` (``best_pi`` where no reference was scored) is what a run with that rule
    would have done, up to the runs' nondeterminism. ``window`` (0: in a row) is the
    rule's look-back (a window shorter than ``patience`` counts as ``patience``). Returns
    the firing ``iteration``, ``distance_m`` and ``found_fraction`` (nan: it never fired).
    """
    from ap_planner.information import Termination

    rule = Termination(threshold, patience, relative, max(window, patience) if window else 0)
    for r in run.iterations:
        if r.iteration == 0 or not math.isfinite(r.best_pi):
            continue
        excess = r.best_pi - r.reference_pi if math.isfinite(r.reference_pi) else r.best_pi
        if rule.update(excess):
            return {"iteration": float(r.iteration), "distance_m": float(r.distance_m),
                    "found_fraction": r.objects_found / max(1, run.objects_total)}
    return {"iteration": math.nan, "distance_m": math.nan, "found_fraction": math.nan}


def rule_table(runs: Sequence[RunResult], thresholds: Sequence[float], patience: int,
               relative: float = 0.0, window: int = 0) -> str:
    """Per PI run: the rule's firing distance and found fraction for each threshold."""
    head = " | ".join(f"threshold {t:g}" for t in thresholds)
    lines = [f"| scene | seed | objects at the end | {head} |",
             "|---|---|---|" + "---|" * len(thresholds)]
    for r in _order(runs):
        if r.planner != "pi":
            continue
        cells = []
        for t in thresholds:
            f = replay_rule(r, t, patience, relative, window)
            cells.append("never" if not math.isfinite(f["iteration"]) else
                         f"{f['distance_m']:.1f} m, {100 * f['found_fraction']:.0f} %")
        end = r.iterations[-1].objects_found if r.iterations else 0
        lines.append(f"| {r.scene} | {r.seed} | {end}/{r.objects_total} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def training_rates(run: RunResult, time_scale: float = 1.0) -> dict[str, float]:
    """Training while frames arrive against training while the planner waits, and real time.

    ``flight_steps_per_s``: mapper steps during the flights per wall second of flight (frames
    arriving, the simulator rendering them on the same cores); ``wait_steps_per_s``: steps
    while the planner waited after a flight (no frames: the idle rate); ``flight_share``:
    their ratio; ``wall_per_flight``: wall time per iteration over the simulated flight time
    (flight wall time x ``time_scale``), 1 = real time. A row's flight and its steps are the
    same flight (iterations.csv); the last row's flight steps are not measured (the run ended
    before the next plan) and the start's spin is not a planned flight, so the flight rate
    is over rows 1 .. n-1. Iteration 1 waited for the initial training and is left out of
    the waiting rate. nan where nothing was recorded (older runs).
    """
    rows = list(run.iterations)
    flights = [r for r in rows[:-1] if r.iteration > 0]
    waits = [r for r in rows if r.iteration > 1]
    fs = sum(r.flight_steps for r in flights)
    ft = sum(r.flight_s for r in flights)
    ws = sum(r.wait_steps for r in waits)
    wt = sum(r.train_s for r in waits)
    flight = fs / ft if ft > 0 and fs > 0 else math.nan
    wait = ws / wt if wt > 0 and ws > 0 else math.nan
    t = time_split(run)
    sim_flight = t["flight_s"] * time_scale
    return {
        "flight_steps_per_s": flight,
        "wait_steps_per_s": wait,
        "flight_share": flight / wait if math.isfinite(flight) and math.isfinite(wait)
        else math.nan,
        "wall_per_flight": t["total"] / sim_flight if sim_flight > 0 else math.nan,
    }


def timing_table(runs: Sequence[RunResult], time_scale: float = 1.0) -> str:
    """Mean wall time per planning iteration, split; training rates and real-time factor."""
    lines = [
        "| scene | planner | seed | train (s) | render (s) | plan (s) | flight (s) | other (s) "
        "| per iteration (s) | steps/s in flight | steps/s waiting | in flight / waiting "
        "| wall / flight time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in _order(runs):
        t = time_split(r)
        q = training_rates(r, time_scale)
        lines.append(
            f"| {r.scene} | {r.planner} | {r.seed} | "
            + " | ".join(f"{t[k]:.2f}" for k in (*PARTS, "other", "total")) + " | "
            + " | ".join(f"{q[k]:.2f}" for k in ("flight_steps_per_s", "wait_steps_per_s",
                                                  "flight_share", "wall_per_flight")) + " |"
        )
    return "\n".join(lines)


def scene_oracles(
    scenes: Sequence[str], out: Path, *, flight_height: float, clearance: float
) -> dict[str, dict[str, float]]:
    """The oracle tour of each scene (cached in ``out/oracle.json``)."""
    from ap_sim.loaders import load_scene
    from ap_sim.oracle import OracleConfig, oracle_tour

    path = out / "oracle.json"
    cache: dict[str, dict[str, float]] = {}
    if path.exists():
        cache = json.loads(path.read_text())
    for spec in scenes:
        if spec in cache and "curve" in cache[spec]:
            continue
        t0 = time.monotonic()
        tour = oracle_tour(load_scene(spec),
                           OracleConfig(flight_height=flight_height, clearance=clearance))
        cache[spec] = {
            "objects_total": tour.objects_total, "objects_visible": tour.objects_visible,
            "distance_80_m": tour.distance_to(0.8),
            "distance_visible_m": float(tour.distance_m[-1]),
            "panoramas": len(tour.positions), "seconds": time.monotonic() - t0,
            "curve": {"distance_m": [float(d) for d in tour.distance_m],
                      "seen": [int(n) for n in tour.seen]},
        }
    path.write_text(json.dumps(cache, indent=1) + "\n")
    return cache


def plot_curves(runs: Sequence[RunResult], budgets: dict[str, float], path: Path) -> None:
    """Found fraction vs distance as a fraction of the scene's budget, mean ± std per planner."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    x = np.linspace(0.0, 1.0, 101)
    for p in ("pi", "frontier", "frequency"):
        mine = [r for r in runs if r.planner == p]
        if not mine:
            continue
        y = np.array([[r.found_at(f * budgets[r.scene]) / max(1, r.objects_total) for f in x]
                      for r in mine])
        (line,) = ax.plot(x, y.mean(0), lw=1.8, label=f"{p} ({len(mine)} runs)")
        if len(mine) > 1:
            ax.fill_between(x, y.mean(0) - y.std(0), y.mean(0) + y.std(0),
                            color=line.get_color(), alpha=0.15, lw=0)
    ax.axvline(0.5, color="0.5", ls=":", lw=1)
    ax.set_xlabel("distance flown / scene budget")
    ax.set_ylabel("fraction of objects localized")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("objects found vs distance (mean ± std over scenes and seeds)")
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profile", default="default", help="tiny | default | paper | path.yaml")
    p.add_argument("--distance-budget", type=float, default=None,
                   help="metres for every scene (default: --budget-factor x the oracle's)")
    p.add_argument("--budget-factor", type=float, default=2.0,
                   help="scene budget = this x the oracle's distance to all visible objects")
    p.add_argument("--scenes", nargs="+", default=list(DEFAULT_SCENES),
                   help="scene specs (family:seed, a seed, or a path)")
    p.add_argument("--planners", nargs="+", default=["pi", "frontier", "frequency"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="run seeds")
    p.add_argument("--replay-thresholds", type=float, nargs="*", default=[0.1, 0.25, 0.5],
                   help="thresholds the termination rule is replayed with on the PI runs")
    p.add_argument("--replay-patience", type=int, nargs="*", default=[],
                   help="more patience values the rule is replayed with")
    p.add_argument("--rule-profile", default=None,
                   help="profile whose threshold/patience are replayed (default: --profile)")
    p.add_argument("--out", type=Path, default=None, help="default runs/bench_explore-<time>")
    p.add_argument("--single-process", action="store_true")
    p.add_argument("--max-wall", type=float, default=None, help="seconds per run")
    p.add_argument("--overrun", type=float, default=1.0, metavar="F",
                   help="let each run fly up to F x its scene budget so the termination "
                   "rule can fire; every figure at the budget is read off the curves as "
                   "before (default 1: the run stops at the budget)")
    p.add_argument("--no-run", action="store_true", help="only report the runs in --out")
    p.add_argument("--no-oracle", action="store_true",
                   help="skip the oracle tours (needs --distance-budget)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; returns 0 when every run finished."""
    args = _parser().parse_args(argv)
    if args.distance_budget is not None and not args.distance_budget > 0:
        print("bench_explore: --distance-budget must be > 0 metres", file=sys.stderr)
        return 2
    out: Path = args.out or Path("runs") / time.strftime("bench_explore-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    from ap_planner.config import PlannerConfig
    from launch_scripts.explore import load_profile

    profile = load_profile(args.profile)
    planner_cfg = PlannerConfig.from_dict(profile["planner"])
    sim_params = profile["sim"]
    height = float(profile["common"].get("flight_height", planner_cfg.flight_height))
    clearance = float(sim_params.get("collision_radius", 0.12)) + float(
        planner_cfg.grid.dilation_radius)
    if not (math.isfinite(args.overrun) and args.overrun >= 1.0):
        print("bench_explore: --overrun must be >= 1", file=sys.stderr)
        return 2
    if args.no_oracle and args.distance_budget is None:
        print("bench_explore: --no-oracle needs --distance-budget", file=sys.stderr)
        return 2
    oracle = {} if args.no_oracle else scene_oracles(
        args.scenes, out, flight_height=height,
        clearance=min(clearance, 0.5),
    )
    budgets = {
        s: float(args.distance_budget) if args.distance_budget is not None
        else round(args.budget_factor * oracle[s]["distance_visible_m"], 1)
        for s in args.scenes
    }
    specs = [RunSpec(s, p, k) for s in args.scenes for k in args.seeds for p in args.planners]
    interrupted = threading.Event()
    failed = 0
    if not args.no_run:

        def _on_signal(_signum: int, _frame: Any) -> None:
            interrupted.set()

        previous = signal.signal(signal.SIGINT, _on_signal)
        try:
            for scene in args.scenes:
                statuses = run_grid(
                    [s for s in specs if s.scene == scene], out, profile=args.profile,
                    distance_budget=round(args.overrun * budgets[scene], 1),
                    single_process=args.single_process,
                    interrupted=interrupted,
                    extra=[*(["--max-wall", str(args.max_wall)] if args.max_wall else []),
                           "--snapshot-at", str(round(SNAPSHOT_FRACTION * budgets[scene], 1))],
                )
                failed += sum(s.returncode != 0 for s in statuses)
        finally:
            signal.signal(signal.SIGINT, previous)
    runs, problems = collect([out / s.name for s in specs])
    for problem in problems:
        print(f"bench_explore: skipped: {problem}", file=sys.stderr)
    if not runs:
        print("bench_explore: no finished runs", file=sys.stderr)
        return 1
    comparison = compare_runs(runs)
    write_comparison(comparison, out)
    plot_curves(runs, budgets, out / "bench_explore.png")
    summary_text, summary = planner_summary(runs, budgets, oracle)
    print(f"\nprofile {args.profile}, {len(runs)} runs, {time.monotonic() - t0:.0f} s\n")
    print("Oracle per scene (ground-truth panorama tour)\n")
    for s in args.scenes if oracle else ():
        o = oracle[s]
        print(f"- {s}: {o['objects_visible']}/{o['objects_total']} objects visible from the "
              f"lattice, 80 % seen after {o['distance_80_m']:.1f} m, all visible after "
              f"{o['distance_visible_m']:.1f} m; budget {budgets[s]:.1f} m; AUC½ "
              f"{oracle_auc_half(o, budgets[s]):.3f}")
    print("\nRuns\n\n" + run_table(runs, budgets, oracle) + "\n")
    print("Per planner (mean ± std over scenes and seeds)\n\n" + summary_text + "\n")
    print("PI information, first vs last third of the iterations (nats; excess = best "
          "candidate minus best flown group)\n\n" + information_table(runs) + "\n")
    rule = PlannerConfig.from_dict(
        load_profile(args.rule_profile or args.profile)["planner"]).information
    thresholds = sorted({float(rule.threshold), *args.replay_thresholds})
    window = int(rule.window)
    for patience in sorted({int(rule.patience), *args.replay_patience}):
        look = (f"{patience} of the last {max(window, patience)}" if window > patience
                else f"patience {patience} in a row")
        print(f"Termination rule replayed on the PI runs ({look}; fired at: "
              "distance, objects found)\n\n"
              + rule_table(runs, thresholds, patience,
                           float(rule.threshold_relative), window) + "\n")
    time_scale = float(sim_params.get("time_scale", 1.0))
    print(f"Wall time per planning iteration (mean; flight time = wall x time_scale "
          f"{time_scale:g})\n\n" + timing_table(runs, time_scale) + "\n")
    print("Planner comparison (launch_scripts.compare)\n\n" + format_table(comparison) + "\n")
    (out / "bench.json").write_text(json.dumps({
        "profile": args.profile, "budgets_m": budgets, "overrun": args.overrun,
        "oracle": oracle, "planners": summary,
        "runs": [
            {"scene": r.scene, "planner": r.planner, "seed": r.seed,
             "found_at_budget": found_at_budget(r, budgets[r.scene]),
             "auc_half": auc_first_half(r, budgets[r.scene]),
             "at_half_budget": matched_metrics(r, budgets[r.scene]),
             "distance_80_m": distance_to_fraction(r, 0.8),
             "objects_total": r.objects_total, "distance_m": r.distance_m,
             "iterations": len(r.iterations), "wall_time_s": r.wall_time_s,
             "stop_reason": r.stop_reason, "found_at_end": found_at_end(r),
             "collisions": r.collisions,
             "information": information_trend(r),
             "time_per_iteration_s": {k: (v if math.isfinite(v) else None)
                                      for k, v in time_split(r).items()}}
            for r in runs
        ],
    }, indent=1, default=lambda x: None) + "\n")
    print(f"bench_explore: results in {out}")
    if interrupted.is_set():
        return 130
    return 1 if failed or problems else 0


if __name__ == "__main__":
    sys.exit(main())
