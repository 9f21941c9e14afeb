"""Report: a synthetic run record -> metrics.json, iterations.csv, PNG plots."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from launch_scripts.report import (
    GroundTruthObject,
    IterationRow,
    ReconstructionMetrics,
    ReportError,
    RunRecord,
    TopDownGrid,
    ViewComparison,
    detections_from_core,
    objects_found_at,
    read_iterations,
    write_report,
)


class _Det:  # shaped like ap_mapper.objects.Detection
    def __init__(self, class_id, centroid, n_voxels):
        self.class_id, self.centroid, self.n_voxels = class_id, np.asarray(centroid), n_voxels


def make_record(with_views=True):
    rows = tuple(
        IterationRow(iteration=i, distance_m=2.5 * i, objects_found=min(i, 3),
                     best_pi=1.0 / (i + 1), pi_rgb=0.1 * i, pi_depth=0.2, pi_semantic=0.3,
                     pi_occupancy=0.05, reference_pi=0.4 / i, max_occupancy=0.06,
                     ref_occupancy=0.01 * i, max_rgb=0.2, ref_rgb=0.1, max_depth=0.3,
                     ref_depth=0.2, max_semantic=0.4, ref_semantic=0.3, train_steps=100 * (i + 1),
                     elapsed_s=10.0 * i, train_s=1.0, render_s=2.0, plan_s=0.5, flight_s=3.0)
        for i in range(1, 6)
    )
    objects = (
        GroundTruthObject(1, 2, "chair", np.array([1.0, 1.0, 0.5]), True, 0.12),
        GroundTruthObject(2, 2, "chair", np.array([3.0, 1.0, 0.5]), True, 0.2),
        GroundTruthObject(3, 4, "lamp", np.array([1.0, 4.0, 1.5]), True, 0.3),
        GroundTruthObject(4, 5, "tv", np.array([4.0, 4.0, 1.2]), False),
    )
    dets = detections_from_core(
        [_Det(2, [1.1, 1.05, 0.5], 30), _Det(2, [3.1, 0.9, 0.6], 22), _Det(4, [1.2, 4.2, 1.4], 9),
         _Det(7, [0.0, 0.0, 0.0], 5)],
        objects, radius_m=0.5,
    )
    grid = np.zeros((50, 50), np.int8)
    grid[0, :] = 100
    grid[30:, 30:] = -1
    views = ()
    if with_views:
        rng = np.random.default_rng(0)
        depth = rng.uniform(0.5, 4.0, (24, 32)).astype(np.float32)
        depth[0, 0] = np.inf
        sem = rng.integers(0, 6, (24, 32)).astype(np.uint16)
        views = tuple(
            ViewComparison(f"room{k}/view0", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
                           depth, sem, rng.uniform(0, 1, (24, 32, 3)), depth + 0.1, sem)
            for k in range(2)
        )
    return RunRecord(
        planner="pi", scene="seed:3", seed=7, iterations=rows,
        path=np.array([[0.0, 0, 1.5], [1, 0, 1.5], [2, 1, 1.5], [2, 3, 1.5]]),
        objects=objects, detections=dets,
        reconstruction=ReconstructionMetrics(21.5, 0.04, 0.6, 0.7, n_views=8),
        views=views, free_space=TopDownGrid(grid, 0.1, (0.0, 0.0)),
        class_names=("none", "wall", "chair", "bed", "lamp", "tv", "sofa", "plant"),
        wall_time_s=123.0, stop_reason="rule", collisions=2,
        extra={"steps_per_s": 12.5, "bad": math.nan},
    )


def test_write_report_files_parse_and_hold_the_values(tmp_path):
    rec = make_record()
    files = write_report(rec, tmp_path / "run")
    m = json.loads(files.metrics.read_text())
    assert m["planner"] == "pi" and m["seed"] == 7 and m["terminated"] is True
    assert m["stop_reason"] == "rule" and m["collisions"] == 2
    assert m["objects_total"] == 4 and m["objects_found"] == 3
    assert m["found_fraction"] == pytest.approx(0.75)
    assert m["distance_m"] == pytest.approx(12.5)
    assert m["iterations"] == 5 and m["train_steps"] == 600
    assert m["reconstruction"]["psnr_db"] == pytest.approx(21.5)
    assert m["reconstruction"]["n_views"] == 8
    assert m["time_split_s"] == {"train_s": 5.0, "render_s": 10.0, "plan_s": 2.5,
                                 "flight_s": 15.0}
    # distance 12.5: 25 % = 3.125 m -> iteration 1 (1 found); 50 % -> iteration 2; 100 % -> 3
    assert m["objects_found_at_distance_fraction"] == {"25%": 1, "50%": 2, "100%": 3}
    assert [o["found"] for o in m["objects"]] == [True, True, True, False]
    assert m["objects"][3]["error_m"] is None
    assert [d["matched_object"] for d in m["detected"]] == [1, 2, 3, -1]
    assert m["false_positives"] == 1 and m["detected"][0]["class_name"] == "chair"
    assert m["extra"] == {"steps_per_s": 12.5, "bad": None}

    with files.iterations.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 and float(rows[2]["distance_m"]) == pytest.approx(7.5)
    assert int(rows[4]["objects_found"]) == 3 and float(rows[0]["best_pi"]) == 0.5
    assert read_iterations(files.iterations) == list(rec.iterations)
    assert float(rows[1]["ref_occupancy"]) == pytest.approx(0.02)
    for png in (files.objects_vs_distance, files.information, files.map, files.views):
        img = imread(png)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].std() > 0.01  # something was drawn
    # The views figure has one row per view: taller with more views.
    assert imread(files.views).shape[0] > imread(files.information).shape[0]


def test_iterations_csv_from_before_the_per_modality_columns_reads_them_as_nan(tmp_path):
    files = write_report(make_record(with_views=False), tmp_path)
    with files.iterations.open() as f:
        table = list(csv.reader(f))
    keep = [i for i, name in enumerate(table[0])
            if not name.startswith(("max_", "ref_"))]
    old = tmp_path / "old.csv"
    old.write_text("\n".join(",".join(r[i] for i in keep) for r in table) + "\n")
    rows = read_iterations(old)
    assert len(rows) == 5 and rows[0].best_pi == 0.5
    assert math.isnan(rows[0].ref_occupancy) and math.isnan(rows[4].max_rgb)
    # A column that was always there is still required.
    drop = [i for i in keep if table[0][i] != "reference_pi"]
    (tmp_path / "bad.csv").write_text(
        "\n".join(",".join(r[i] for i in drop) for r in table) + "\n")
    with pytest.raises(ReportError, match="reference_pi"):
        read_iterations(tmp_path / "bad.csv")


def test_report_without_views_or_reconstruction(tmp_path):
    rec = make_record(with_views=False)
    rec = RunRecord(planner="frontier", scene="s", seed=0, iterations=rec.iterations,
                    path=rec.path, objects=rec.objects)
    files = write_report(rec, tmp_path)
    assert files.views is None and not (tmp_path / "views.png").exists()
    m = json.loads(files.metrics.read_text())
    assert m["reconstruction"] is None and m["detections"] == 0


def test_objects_found_at_is_a_step_function():
    rec = make_record(with_views=False)
    assert objects_found_at(rec, 0.0) == 0
    assert objects_found_at(rec, 2.49) == 0
    assert objects_found_at(rec, 2.5) == 1
    assert objects_found_at(rec, 100.0) == 3


def test_record_validation():
    rec = make_record(with_views=False)
    with pytest.raises(ReportError, match="path"):
        RunRecord(planner="pi", scene="s", seed=0, iterations=(), path=np.zeros((3, 2)),
                  objects=())
    with pytest.raises(ReportError, match="increasing"):
        RunRecord(planner="pi", scene="s", seed=0, iterations=rec.iterations[::-1],
                  path=rec.path, objects=())
    with pytest.raises(ReportError, match="must be >= 0"):
        IterationRow(iteration=0, distance_m=-1.0, objects_found=0, best_pi=0.0)
    with pytest.raises(ReportError, match="shape"):
        ViewComparison("v", np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4)),
                       np.zeros((4, 4)), np.zeros((4, 5, 3)), np.zeros((4, 4)),
                       np.zeros((4, 4)))


def test_report_does_not_import_rclpy():
    code = "import sys, launch_scripts.report; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
