"""End-of-run evaluation on a fake session: small scene, tiny checkpoint, placed detections."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ap_mapper.checkpoint import save_checkpoint
from ap_mapper.config import MapperConfig
from ap_mapper.keyframes import Frame
from ap_mapper.objects import Detection
from ap_mapper.trainer import Trainer
from ap_sim.camera import RaycastCamera
from ap_sim.generator import ApartmentConfig, generate_apartment
from ap_sim.ground_truth import ground_truth_objects, test_viewpoints
from launch_scripts.evaluate import (
    RunEnd,
    build_record,
    evaluate_session,
    flight_height,
    hfov_deg,
    iteration_rows,
)
from launch_scripts.explore import RunSettings
from launch_scripts.report import read_iterations

torch.set_num_threads(2)

HEIGHT = 1.2
HFOV = 70.0


@pytest.fixture(scope="module")
def scene():
    return generate_apartment(0, ApartmentConfig(width=7.0, depth=7.0))


@pytest.fixture(scope="module")
def checkpoint(scene, tmp_path_factory) -> Path:
    """A tiny trainer fed ground-truth frames, trained a few steps; its density field is made
    to vary strongly so the mesh extraction has a level set to find."""
    lo, hi = scene.bounds
    cfg = MapperConfig(
        bounds_min=tuple(float(v) for v in lo), bounds_max=tuple(float(v) for v in hi),
        num_classes=len(scene.class_names), train_width=32, train_height=24,
        hash_log2_table=12, density_hidden=16, head_hidden=16, train_rays=128,
        train_samples=12, render_samples=12, occ_warmup_steps=0, device="cpu",
    )
    trainer = Trainer(cfg)
    cam = RaycastCamera.from_hfov(scene, 32, 24, HFOV)
    for T in test_viewpoints(scene, HEIGHT).poses[::3]:
        f = cam.render(T)
        trainer.add_frame(Frame(f.rgb, f.depth, f.semantic, cam.K, T))
    trainer.train(8)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for m in trainer.ensemble.members:
            m.encoding.table.copy_(torch.randn(m.encoding.table.shape, generator=gen) * 3.0)
            m.density_mlp[-1].weight[0] *= 30.0
    return save_checkpoint(trainer, tmp_path_factory.mktemp("ckpt") / "checkpoint.pt")


def _placed_detections(scene):
    """Detections at four isolated GT objects (one 0.3 m off) and one false positive."""
    gt = ground_truth_objects(scene)
    isolated = [
        g for g in gt
        if all(o.id == g.id or o.class_id != g.class_id
               or np.linalg.norm(o.centroid - g.centroid) > 1.2 for o in gt)
    ]
    assert len(isolated) >= 4
    chosen = isolated[:4]
    dets = [Detection(g.class_id, g.centroid.copy(), 20) for g in chosen[:3]]
    dets.append(Detection(chosen[3].class_id, chosen[3].centroid + [0.3, 0.0, 0.0], 12))
    dets.append(Detection(chosen[0].class_id, chosen[0].centroid + [0.0, 0.0, 5.0], 7))
    return gt, chosen, dets


def _events():
    first = SimpleNamespace(
        iteration=1, elapsed_s=10.0, distance_m=2.0, train_steps=100,
        planner={"best_pi": "0.5", "reference_pi": "0.3", "pi_rgb": "0.1", "pi_depth": "0.2",
                 "pi_semantic": "0.05",
                 "pi_occupancy": "0.02", "objects_found": "2", "train_wait_s": "1.5",
                 "render_s": "0.7", "plan_s": "0.2", "flight_s": "9.9", "flight_steps": "7",
                 "wait_steps": "93", "terminated": "false"},
        mapper={"steps_per_s": "12.5"}, sim={},  # flight 9.9 s, 7 steps: the spin, before it
    )
    second = SimpleNamespace(
        iteration=2, elapsed_s=20.0, distance_m=4.5, train_steps=210,
        planner={"best_pi": "0.05", "pi_rgb": "nan", "objects_found": "3", "render_s": "x",
                 "flight_s": "4.0", "flight_steps": "20", "wait_steps": "90",
                 "terminated": "true"},
        mapper={}, sim={},
    )
    return [first, second]


class _FakeMonitor:
    """Shaped like launch_scripts.monitor.RunMonitor after the run."""

    def __init__(self, dets):
        self.dets, self.frames, self.dropped = list(dets), 9, 1
        self.figures = {"ap_sim": {"distance_flown": "6.0", "flight_s": "3.0"},
                        "ap_mapper": {"train_steps": "400"}}

    def detections(self, ignore_classes=()):
        return list(self.dets)

    def figure(self, node, key, default=float("nan")):
        try:
            return float(self.figures[node][key])
        except KeyError:
            return default


def _session(scene, run_dir, checkpoint, dets, mesh_resolution=0.2):
    path = np.column_stack([np.arange(5.0), np.linspace(1, 3, 5), np.full(5, 2.0),
                            np.full(5, HEIGHT)])
    return SimpleNamespace(
        scene=scene,
        run_dir=run_dir,
        params={"ap_sim": {"scene": "0", "hfov_deg": HFOV}, "ap_mapper": {"seed": 3},
                "ap_planner": {"seed": 3, "flight_height": HEIGHT}},
        settings=RunSettings(eval_width=32, eval_height=24, eval_views_per_room=2,
                             mesh_resolution=mesh_resolution),
        planner="pi",
        progress=False,
        ignore_classes=(1, 2, 3),
        data=SimpleNamespace(
            events=_events(), path=path,
            monitor=_FakeMonitor(dets),
        ),
        outcome=SimpleNamespace(checkpoint=checkpoint, wall_s=42.0,
                                reason="planner terminated (predictive information stayed low)"),
    )


@pytest.mark.slow
def test_report_with_checkpoint(scene, checkpoint, tmp_path):
    gt, chosen, dets = _placed_detections(scene)
    metrics = evaluate_session(_session(scene, tmp_path, checkpoint, dets))
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == metrics
    assert metrics["objects_total"] == len(gt)
    assert metrics["objects_found"] == 4
    assert metrics["false_positives"] == 1
    assert metrics["detections"] == 5
    found = {o["object_id"]: o for o in metrics["objects"] if o["found"]}
    assert set(found) == {g.id for g in chosen}
    assert found[chosen[3].id]["error_m"] == pytest.approx(0.3, abs=1e-6)
    assert found[chosen[0].id]["error_m"] == pytest.approx(0.0, abs=1e-9)
    matched = [d["matched_object"] for d in metrics["detected"]]
    assert matched == [g.id for g in chosen] + [-1]
    rec = metrics["reconstruction"]
    assert rec is not None
    assert math.isfinite(rec["psnr_db"]) and rec["psnr_db"] > 0
    assert rec["depth_mse_m2"] >= 0 and rec["class_ce"] > 0
    assert 0.0 <= rec["coverage_1sigma"] <= 1.0
    assert rec["n_views"] == 2 * len(scene.rooms)
    assert metrics["terminated"] is True and metrics["stop_reason"] == "rule"
    assert metrics["wall_time_s"] == 42.0
    assert metrics["seed"] == 3 and metrics["scene"] == "0" and metrics["planner"] == "pi"
    assert metrics["distance_m"] == 6.0  # the sim's at the end, after the last flight
    assert metrics["time_split_s"] == pytest.approx(
        {"train_s": 1.5, "render_s": 0.7, "plan_s": 0.2, "flight_s": 9.9 + 4.0 + 3.0})
    assert metrics["extra"]["planning_iterations"] == 2
    assert metrics["extra"]["checkpoint_train_steps"] == 8
    assert metrics["extra"]["mesh_vertices"] > 0
    assert metrics["extra"]["object_map_frames"] == 9
    assert metrics["notes"] == []
    for name in ("iterations.csv", "objects_vs_distance.png", "information.png", "map.png",
                 "views.png", "mesh.ply"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "mesh.ply").read_bytes().startswith(b"ply\n")
    rows = read_iterations(tmp_path / "iterations.csv")
    # each row: the chosen path's information, then the state after flying it; row 0 is the
    # start (the initial spin), with what iteration 1 saw before its flight
    assert [r.iteration for r in rows] == [0, 1, 2]
    assert math.isnan(rows[0].best_pi) and [r.best_pi for r in rows[1:]] == [0.5, 0.05]
    assert rows[1].reference_pi == 0.3 and math.isnan(rows[2].reference_pi)
    assert [r.distance_m for r in rows] == [2.0, 4.5, 6.0]
    assert [r.objects_found for r in rows] == [2, 3, 4]
    assert [r.train_steps for r in rows] == [100, 210, 400]
    assert [r.flight_s for r in rows] == [9.9, 4.0, 3.0]
    # a flight's steps go with its time (the next planner measured both); the last flight's
    # are unknown; the waiting steps are those of the row's own wait (train_s)
    assert [r.flight_steps for r in rows] == [7, 20, 0]
    assert [r.wait_steps for r in rows[1:]] == [93, 90]
    assert [r.elapsed_s for r in rows] == [0.0, 10.0, 20.0]


@pytest.mark.slow
def test_views_are_ground_truth_at_the_sim_camera(scene, checkpoint, tmp_path):
    _, _, dets = _placed_detections(scene)
    record, notes = build_record(_session(scene, tmp_path, checkpoint, dets, 0.0))
    assert notes == ()
    assert "mesh_vertices" in record.extra and record.extra["mesh_vertices"] == 0
    assert not (tmp_path / "mesh.ply").exists()
    tv = test_viewpoints(scene, HEIGHT)
    cam = RaycastCamera.from_hfov(scene, 32, 24, HFOV)
    assert 1 <= len(record.views) <= 3
    for view in record.views:
        room, k = view.name.split("/view")
        pose = tv.poses[[i for i, r in enumerate(tv.rooms) if r == room][int(k)]]
        frame = cam.render(pose)
        np.testing.assert_array_equal(view.gt_rgb, frame.rgb)
        np.testing.assert_array_equal(view.gt_semantic, frame.semantic)
        assert view.depth.shape == (24, 32) and np.isfinite(view.depth).all()
    assert record.free_space is not None
    g = record.free_space
    assert set(np.unique(g.data)) <= {0, 100} and (g.data == 0).any()
    np.testing.assert_allclose(record.path[:, 0], np.linspace(1, 3, 5))


def test_report_without_checkpoint(scene, tmp_path):
    _, _, dets = _placed_detections(scene)
    metrics = evaluate_session(_session(scene, tmp_path, None, dets))
    assert metrics["reconstruction"] is None
    assert metrics["objects_found"] == 4
    assert any("no checkpoint" in n for n in metrics["notes"])
    assert not (tmp_path / "views.png").exists()
    assert (tmp_path / "map.png").exists() and (tmp_path / "metrics.json").exists()


@pytest.mark.slow
def test_unreadable_checkpoint_still_gives_a_report(scene, tmp_path):
    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"not a checkpoint")
    session = _session(scene, tmp_path, bad, [])
    session.data.monitor = None
    metrics = evaluate_session(session)
    assert metrics["reconstruction"] is None
    assert metrics["objects_found"] == 0 and metrics["detections"] == 0
    assert any("could not be read" in n for n in metrics["notes"])


def test_iteration_rows_are_parsed_defensively():
    events = _events()
    events.insert(1, SimpleNamespace(iteration=1, elapsed_s=11.0, distance_m=9.0,
                                     train_steps=0, planner={}, mapper={}, sim={}))
    events.append(SimpleNamespace(iteration=3, elapsed_s=30.0, distance_m=4.0,
                                  train_steps="bad", planner=None, mapper={}, sim=None))
    rows = iteration_rows(events)[1:]  # row 0: the start
    assert [r.iteration for r in rows] == [1, 2, 3]  # the repeated iteration 1 is dropped
    assert [r.distance_m for r in rows] == [4.5, 4.5, 4.5]  # never decreasing
    assert [r.objects_found for r in rows] == [3, 0, 0]
    assert [r.train_steps for r in rows] == [210, 0, 0]
    assert rows[0].train_s == 1.5 and rows[0].flight_s == 4.0 and rows[0].pi_depth == 0.2
    assert rows[0].elapsed_s == 10.0
    assert math.isnan(rows[1].pi_rgb) and math.isnan(rows[1].pi_depth)
    assert rows[1].render_s == 0.0 and rows[1].flight_s == 0.0
    assert math.isnan(rows[2].best_pi)
    end = RunEnd(distance_m=7.0, objects_found=5, train_steps=300, flight_s=2.0)
    last = iteration_rows(events, end)[-1]
    assert (last.distance_m, last.objects_found, last.train_steps, last.flight_s) == (
        7.0, 5, 300, 2.0)
    assert iteration_rows([]) == ()
    # nothing planned: one row 0 with the end state, so the objects seen still count
    (only,) = iteration_rows([], end)
    assert (only.iteration, only.distance_m, only.objects_found) == (0, 7.0, 5)
    # a recorded iteration 0 (the planner's diagnostics before its first plan) is kept as is
    zero = SimpleNamespace(iteration=0, elapsed_s=3.0, distance_m=0.0, train_steps=0,
                           planner={"objects_found": "1"}, mapper={}, sim={})
    with_zero = iteration_rows([zero, *_events()])
    assert [r.iteration for r in with_zero] == [0, 1, 2]
    assert with_zero[0].elapsed_s == 3.0 and with_zero[0].objects_found == 2
    # the sim's flight_s counts when the planner publishes none
    sim_only = [SimpleNamespace(iteration=i, elapsed_s=i, distance_m=i, train_steps=0,
                                planner={}, mapper={}, sim={"flight_s": str(i)})
                for i in (1, 2)]
    assert [r.flight_s for r in iteration_rows(sim_only)] == [1.0, 2.0, 0.0]


def test_parameter_lookups():
    assert hfov_deg({"hfov_deg": 60}) == 60.0
    assert hfov_deg({"hfov": "75"}) == 75.0
    assert hfov_deg({"hfov_deg": 500, "fov_deg": 80}) == 80.0
    assert hfov_deg(None) == 90.0
    assert flight_height({"ap_planner": {"flight_height": 1.1}}) == 1.1
    assert flight_height({"ap_mapper": {"flight_height": "1.3"}, "ap_planner": {}}) == 1.3
    assert flight_height({"ap_sim": {"flight_height": 1.4}}) == 1.4
    assert flight_height({}) == 1.5
