"""Planner comparison on synthetic run directories written with launch_scripts.report."""

from __future__ import annotations

import csv
import math
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

import launch_scripts.compare_run as compare_run
from launch_scripts.compare import (
    CompareError,
    RunSpec,
    compare_runs,
    explore_argv,
    format_table,
    load_run,
    main,
    run_grid,
    write_comparison,
)
from launch_scripts.report import (
    GroundTruthObject,
    IterationRow,
    ReconstructionMetrics,
    RunRecord,
    write_report,
)

# scene -> planner -> (distances, objects found, PSNR or None)
RUNS = {
    "0": {
        "pi": ([5.0, 10.0, 20.0], [2, 4, 6], 22.0),
        "frontier": ([5.0, 10.0, 15.0], [1, 2, 3], 18.0),
        "frequency": ([6.0, 12.0, 18.0], [1, 3, 5], None),
    },
    "1": {
        "pi": ([4.0, 8.0], [3, 5], 24.0),
        "frontier": ([4.0, 8.0, 12.0], [1, 1, 4], 20.0),
        "frequency": ([3.0, 9.0], [2, 2], 16.0),
    },
}
N_OBJECTS = {"0": 8, "1": 10}


def _write_run(out: Path, scene: str, planner: str, seed: int = 0) -> Path:
    dist, found, psnr = RUNS[scene][planner]
    rows = [IterationRow(iteration=i + 1, distance_m=d, objects_found=n, best_pi=0.1,
                         train_steps=100 * (i + 1), elapsed_s=10.0 * (i + 1))
            for i, (d, n) in enumerate(zip(dist, found, strict=True))]
    objects = [GroundTruthObject(k, 4, "chair", np.array([k, 0.0, 0.5]), k < found[-1])
               for k in range(N_OBJECTS[scene])]
    rec = None if psnr is None else ReconstructionMetrics(psnr, psnr / 100.0, 1.0 / psnr, 0.7,
                                                          8)
    record = RunRecord(planner=planner, scene=scene, seed=seed, iterations=tuple(rows),
                       path=np.zeros((0, 3)), objects=tuple(objects), reconstruction=rec,
                       stop_reason="rule" if planner == "pi" else "distance_budget")
    run_dir = out / RunSpec(scene, planner, seed).name
    write_report(record, run_dir)
    return run_dir


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    for scene, planners in RUNS.items():
        for planner in planners:
            _write_run(out, scene, planner)
    return out


def _runs(grid: Path):
    return [load_run(grid / RunSpec(s, p, 0).name) for s in RUNS for p in RUNS[s]]


def test_rows_use_the_matched_distance_of_each_scene(grid):
    cmp = compare_runs(_runs(grid))
    assert cmp.matched_distance_m == {"0": 15.0, "1": 8.0}
    rows = {(r.scene, r.planner): r for r in cmp.rows}
    # scene 0 at 15 m: pi's last row <= 15 m is 10 m (4), frontier ends at 15 m (3),
    # frequency's is 12 m (3); scene 1 at 8 m: pi 5, frontier 1, frequency (3 m) 2.
    assert {k: r.found_matched for k, r in rows.items()} == {
        ("0", "pi"): 4, ("0", "frontier"): 3, ("0", "frequency"): 3,
        ("1", "pi"): 5, ("1", "frontier"): 1, ("1", "frequency"): 2,
    }
    assert rows["0", "pi"].found_final == 6 and rows["0", "pi"].distance_m == 20.0
    assert rows["0", "pi"].terminated and not rows["0", "frontier"].terminated
    assert math.isnan(rows["0", "frequency"].psnr_db)
    assert [r.planner for r in cmp.rows[:3]] == ["pi", "frontier", "frequency"]


def test_planner_summaries_are_means_over_scenes(grid):
    cmp = compare_runs(_runs(grid))
    s = {x.planner: x for x in cmp.summaries}
    assert [x.planner for x in cmp.summaries] == ["pi", "frontier", "frequency"]
    assert s["pi"].runs == 2
    assert s["pi"].found_matched.mean == pytest.approx(4.5)
    assert s["pi"].found_matched.std == pytest.approx(0.5)
    assert s["pi"].found_fraction_matched.mean == pytest.approx((4 / 8 + 5 / 10) / 2)
    assert s["pi"].psnr_db.mean == pytest.approx(23.0)
    assert s["pi"].depth_mse_m2.mean == pytest.approx(0.23)
    assert s["frontier"].class_ce.mean == pytest.approx((1 / 18 + 1 / 20) / 2)
    # frequency has PSNR only on scene 1: the missing one is left out, not counted as 0
    assert s["frequency"].psnr_db.n == 1 and s["frequency"].psnr_db.mean == 16.0
    assert s["frequency"].found_matched.mean == pytest.approx(2.5)


def test_curves_hold_each_runs_step_function(grid):
    cmp = compare_runs(_runs(grid))
    c = {x.planner: x for x in cmp.curves}["pi"]
    assert c.runs == 2 and c.distance_m[0] == 0.0 and c.distance_m[-1] == 20.0
    at = {float(d): float(m) for d, m in zip(c.distance_m, c.mean, strict=True)}
    assert at[0.0] == 0.0
    assert at[20.0] == pytest.approx((6 + 5) / 2)  # scene 1 stopped at 8 m: keeps its 5
    i = int(np.searchsorted(c.distance_m, 9.0))  # first sample >= 9 m: scene 0 has 2, 1 has 5
    assert c.mean[i] == pytest.approx(3.5) and c.std[i] == pytest.approx(1.5)
    assert np.all(np.diff(c.mean) >= 0)


def test_files_and_table(grid, tmp_path):
    cmp = compare_runs(_runs(grid))
    files = write_comparison(cmp, tmp_path)
    assert imread(files.plot).shape[2] in (3, 4)
    with files.csv.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    assert {(r["scene"], r["planner"], r["found_matched"]) for r in rows} >= {
        ("0", "pi", "4"), ("1", "frequency", "2")}
    table = format_table(cmp)
    assert "| pi | 2 | 4.5 ± 0.5 |" in table
    assert "0: 15.0 m" in table and "1: 8.0 m" in table
    md = files.markdown.read_text()
    assert table in md and "| 0 | frequency | 0 | 18.0 | 3 | 5 | 8 | - |" in md


def test_errors_name_the_run(grid, tmp_path):
    with pytest.raises(CompareError, match="lacks metrics.json"):
        load_run(tmp_path)
    (tmp_path / "metrics.json").write_text("{}")
    (tmp_path / "iterations.csv").write_text("iteration\n1\n")
    with pytest.raises(CompareError, match="lacks columns"):
        load_run(tmp_path)
    run = load_run(grid / "0_pi_0")
    with pytest.raises(CompareError, match="compare each combination once"):
        compare_runs([run, run])
    with pytest.raises(CompareError, match="no finished runs"):
        compare_runs([])


def test_main_no_run_aggregates_and_prints(grid, capsys):
    code = main(["--scenes", "0", "1", "--out", str(grid), "--no-run"])
    out = capsys.readouterr().out
    assert code == 0
    assert "| frontier | 2 | 2.0 ± 1.0 |" in out
    assert (grid / "comparison.png").exists() and (grid / "comparison.md").exists()
    # a missing run is named and the others are still compared
    code = main(["--scenes", "0", "1", "--seeds", "0", "5", "--out", str(grid), "--no-run"])
    captured = capsys.readouterr()
    assert code == 1 and "0_pi_5" in captured.err and "| pi | 2 |" in captured.out


def test_explore_argv_and_names():
    spec = RunSpec("/data/replica/room_0/", "frontier", 2)
    assert spec.name == "room_0_frontier_2"
    assert RunSpec("3", "pi", 0).name == "3_pi_0"
    argv = explore_argv(spec, Path("out/x"), profile="tiny", distance_budget=12.5,
                        single_process=True)
    assert argv[:3] == ["python", "-m", "launch_scripts.explore"]
    for flag, value in (("--scene", "/data/replica/room_0/"), ("--planner", "frontier"),
                        ("--seed", "2"), ("--profile", "tiny"), ("--distance-budget", "12.5"),
                        ("--out", "out/x")):
        assert argv[argv.index(flag) + 1] == value
    assert "--single-process" in argv
    assert "--distance-budget" not in explore_argv(spec, Path("x"), profile="tiny",
                                                   distance_budget=None)


def test_run_grid_reuses_finished_runs_and_forwards_ctrl_c(grid, tmp_path, monkeypatch):
    marker = tmp_path / "got_sigint"
    script = (
        "import signal, sys, time\n"
        "def stop(*_):\n"
        f"    open({str(marker)!r}, 'w').write('stopped')\n"
        "    sys.exit(130)\n"
        "signal.signal(signal.SIGINT, stop)\n"
        "print('exploring', flush=True)\n"
        "time.sleep(30)\n"
    )
    started = []

    def fake_argv(spec, run_dir, **_kwargs):
        started.append(spec.name)
        return [sys.executable, "-c", script]

    monkeypatch.setattr(compare_run, "explore_argv", fake_argv)
    (tmp_path / "0_pi_0").mkdir()
    (tmp_path / "0_pi_0" / "metrics.json").write_text("{}")
    interrupted = threading.Event()
    timer = threading.Timer(1.5, interrupted.set)
    timer.start()
    try:
        statuses = run_grid(
            [RunSpec("0", "pi", 0), RunSpec("0", "frontier", 0), RunSpec("0", "frequency", 0)],
            tmp_path, profile="tiny", distance_budget=5.0, interrupted=interrupted,
        )
    finally:
        timer.cancel()
    assert [s.spec.planner for s in statuses] == ["pi", "frontier"]
    assert statuses[0].reused and not statuses[1].reused
    assert started == ["0_frontier_0"]  # frequency never started
    assert statuses[1].returncode == 130 and "interrupted" in statuses[1].message
    assert marker.read_text() == "stopped"
    assert "exploring" in (tmp_path / "logs" / "0_frontier_0.log").read_text()


def test_bench_explore_reports_budget_fractions_and_time_split(grid, capsys):
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_explore.py"
    spec = importlib.util.spec_from_file_location("bench_explore", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    run = load_run(grid / "0_frequency_0")
    assert bench.found_at_budget(run, 24.0) == {"25%": 1, "50%": 3, "100%": 5}
    t = bench.time_split(run)  # elapsed 10, 20, 30 s; no recorded parts
    assert t["total"] == pytest.approx(10.0) and t["other"] == pytest.approx(10.0)
    assert t["train_s"] == 0.0
    # Found 0 below 6 m, 1 from 6 m, 3 at 12 m: the mean over [0, 12] m of 8 objects.
    assert bench.auc_first_half(run, 24.0) == pytest.approx((50 * 1 + 3) / 101 / 8)
    assert bench.distance_to_fraction(run, 0.5) == 18.0  # 4 of 8: first reached at 18 m
    assert bench.distance_to_fraction(run, 0.8) == math.inf  # 7 of 8: never
    assert bench.found_at_end(run) == pytest.approx(5 / 8)  # the last iteration: 5 of 8
    assert bench.main(["--out", str(grid), "--no-run", "--overrun", "0.5"]) == 2
    code = bench.main(["--scenes", "0", "1", "--seeds", "0", "--distance-budget", "24",
                       "--out", str(grid), "--no-run", "--no-oracle"])
    out = capsys.readouterr().out
    assert code == 0
    assert "| 0 | frequency | 0 | 24.0 | 1 | 3 | 5 | 8 | 0.066 |" in out
    assert "| 1 | pi | 0 | 24.0 | 3 | 5 | 5 | 10 |" in out  # 6 m: the 4 m row
    assert "PI AUC½ / frontier AUC½ = " in out and "| pi | 2 |" in out
    assert (grid / "bench.json").exists() and (grid / "bench_explore.png").exists()


def test_bench_explore_replays_the_rule_and_the_information_trend():
    import importlib.util
    from types import SimpleNamespace

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_explore.py"
    spec = importlib.util.spec_from_file_location("bench_explore", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    best = [math.nan, 2.0, 1.2, 1.1, 1.3, 1.1, 1.05]
    ref = [math.nan, math.nan, 1.0, 1.0, 1.0, 1.0, 1.0]  # iteration 1: no flown views yet
    rows = tuple(
        SimpleNamespace(iteration=i, best_pi=b, reference_pi=r, distance_m=3.0 * i,
                        objects_found=2 * i)
        for i, (b, r) in enumerate(zip(best, ref, strict=True))
    )
    run = SimpleNamespace(iterations=rows, objects_total=20, planner="pi", scene="s", seed=0)
    # Excess 2.0 (raw best), 0.2, 0.1, 0.3, 0.1, 0.05: low twice in a row first at 3.
    fired = bench.replay_rule(run, threshold=0.25, patience=2)
    assert fired == {"iteration": 3.0, "distance_m": 9.0, "found_fraction": 0.3}
    assert math.isnan(bench.replay_rule(run, threshold=0.25, patience=3)["iteration"])
    assert bench.replay_rule(run, threshold=0.35, patience=3)["iteration"] == 4.0
    assert math.isnan(bench.replay_rule(run, threshold=0.05, patience=2)["iteration"])
    t = bench.information_trend(run)  # 5 rows with a reference: thirds of one row
    assert t["best_early"] == pytest.approx(1.2) and t["best_late"] == pytest.approx(1.05)
    assert t["excess_early"] == pytest.approx(0.2) and t["above"] == 1.0
    table = bench.rule_table([run], [0.05, 0.25], patience=2)
    assert "| s | 0 | 12/20 | never | 9.0 m, 30 % |" in table


def test_bench_explore_training_rates_and_real_time_factor():
    import importlib.util
    from types import SimpleNamespace

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_explore.py"
    spec = importlib.util.spec_from_file_location("bench_explore", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    # Iterations 30 s apart: 10 s of flight with 50 steps, 12 s of waiting with 120 steps.
    # The last flight's steps are unknown (0 in iterations.csv) and iteration 1's wait is the
    # initial training: both left out.
    rows = tuple(
        SimpleNamespace(iteration=i, elapsed_s=30.0 * i, train_s=12.0, render_s=3.0,
                        plan_s=1.0, flight_s=10.0, flight_steps=50 if i < 4 else 0,
                        wait_steps=120 if i > 1 else 999)
        for i in range(1, 5)
    )
    q = bench.training_rates(SimpleNamespace(iterations=rows), time_scale=2.0)
    assert q["flight_steps_per_s"] == pytest.approx(5.0)
    assert q["wait_steps_per_s"] == pytest.approx(10.0)
    assert q["flight_share"] == pytest.approx(0.5)
    assert q["wall_per_flight"] == pytest.approx(30.0 / 20.0)  # 10 s wall = 20 s simulated
    old = tuple(SimpleNamespace(**{**vars(r), "flight_steps": 0, "wait_steps": 0})
                for r in rows)
    q = bench.training_rates(SimpleNamespace(iterations=old))
    assert math.isnan(q["flight_steps_per_s"]) and math.isnan(q["flight_share"])
    assert "| steps/s in flight |" in bench.timing_table([])
