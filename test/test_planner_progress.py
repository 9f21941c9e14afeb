"""Nothing loops without progress: failed-goal memory, the watchdog, stop reasons."""

import dataclasses
import math

import numpy as np
import pytest

from ap_msgs_py.occupancy import GridMap
from ap_planner import planner as planner_mod
from ap_planner.baselines import BaselinePlanner, ObservedSlice
from ap_planner.config import InformationConfig, PlannerConfig, SamplingConfig
from ap_planner.errors import PlannerError
from ap_planner.information import ViewEntropies
from ap_planner.planner import PIPlanner
from ap_planner.progress import GoalMemory, ProgressConfig, ProgressGuard


def _replace(cfg, **parts):
    """``cfg`` with fields of its nested configs replaced: ``_replace(cfg, information={...})``."""
    return dataclasses.replace(
        cfg, **{k: dataclasses.replace(getattr(cfg, k), **v) for k, v in parts.items()}
    )


def _room(n=30, res=0.2):
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return GridMap(data, res, np.array([-3.0, -3.0, 1.5]))


def _flat_entropies(T):
    n = len(T)
    return ViewEntropies(np.full((n, 4), 1.0), np.full((n, 4), 0.5))


def test_goal_memory_blocks_nearby_goals_and_forgets():
    mem = GoalMemory(radius=0.4, memory=3)
    mem.fail([1.0, 1.0, 1.5], iteration=2, reason="no")
    blocked = mem.blocked(np.array([[1.0, 1.3], [1.0, 1.5], [5.0, 5.0]]))
    assert blocked.tolist() == [True, False, False]
    mem.forget_old(4)
    assert mem.blocked([[1.0, 1.0]]).tolist() == [True]
    mem.forget_old(5)
    assert mem.blocked([[1.0, 1.0]]).tolist() == [False]
    assert GoalMemory(0.4, 0).fail([0, 0], 1, "x") is None  # memory 0 remembers nothing


def test_watchdog_counts_iterations_without_progress():
    guard = ProgressGuard(ProgressConfig(stuck_iterations=2, progress_distance=0.2,
                                         progress_cells=3))
    guard.begin(1, [0, 0, 1.5], 100)
    assert guard.idle == 0
    guard.begin(2, [0.1, 0, 1.5], 102)  # moved 0.1 m, 2 new cells: no progress
    guard.begin(3, [0.1, 0, 1.5], 101)
    assert guard.idle == 2 and guard.stalled and not guard.hopeless
    assert "no progress for 2 iterations" in guard.stall_message()
    guard.begin(4, [0.1, 0, 1.5], 103)  # 3 cells above the most ever known: progress
    assert guard.idle == 0 and not guard.stalled
    guard.begin(5, [0.4, 0, 1.5], 103)  # moved 0.3 m: progress
    assert guard.idle == 0
    with pytest.raises(PlannerError, match="stuck_iterations"):
        ProgressConfig(stuck_iterations=0)


def test_failed_goals_are_not_proposed_again(monkeypatch):
    cfg = PlannerConfig(
        seed=1,
        sampling=SamplingConfig(n_candidates=3, n_views=3, goal_sampling="uniform"),
        information=InformationConfig(reference_views=0),
    )
    pi = PIPlanner(cfg)
    real = planner_mod.candidate_to_goal
    failed: list[np.ndarray] = []

    def flaky(builder, grid, paths, start, yaw0, goal_cell, *args):
        xy = grid.cell_to_world(np.asarray(goal_cell))
        if xy[0] > 1.5:  # every goal in a strip on the right fails
            failed.append(xy)
            raise PlannerError("test: goal fails")
        return real(builder, grid, paths, start, yaw0, goal_cell, *args)

    monkeypatch.setattr(planner_mod, "candidate_to_goal", flaky)
    start = np.array([-2.0, -2.0, 1.5])
    first = pi.propose(_room(), start, 0.0)
    assert len(first.candidates) == 3  # failures were replaced by other goals
    assert failed and "candidate(s) failed" in first.warning
    n_failed = len(failed)
    second = pi.propose(_room(), start + [1.0, 0, 0], 0.0)
    # No goal near an earlier failure was tried again.
    for xy in failed[n_failed:]:
        d = np.linalg.norm(np.asarray(failed[:n_failed]) - xy, axis=1)
        assert d.min() > cfg.progress.failed_goal_radius
    assert len(second.candidates) == 3


def test_pi_planner_ends_stuck_instead_of_spinning_forever(monkeypatch):
    def always_fails(*_args, **_kwargs):
        raise PlannerError("min-snap QP solve not accurate (test)")

    monkeypatch.setattr(planner_mod, "candidate_to_goal", always_fails)
    cfg = PlannerConfig(
        seed=0,
        sampling=SamplingConfig(n_candidates=4, n_views=3),
        progress=ProgressConfig(
            stuck_iterations=3, failed_goal_radius=0.1, failed_goal_memory=100
        ),
    )
    pi = PIPlanner(cfg)
    start = np.array([0.0, 0.0, 1.5])
    records = []
    for _ in range(20):
        rec = pi.plan(_room(), start, 0.0, _flat_entropies)
        records.append(rec)
        if rec.terminated:
            break
    assert rec.terminated and rec.stop_reason == "stuck"
    assert rec.spin_only and "stuck: no progress for 3 iterations" in rec.warning
    assert len(records) == 4  # first planning time, then 3 without progress
    assert all(r.spin_only and not r.terminated for r in records[:-1])
    # Before the stall at most 2 N goals were tried per iteration; when stalled, every
    # remaining goal (hundreds of cells of the room) was.
    assert len(pi.guard.memory.goals) > 3 * 2 * cfg.sampling.n_candidates + 100


def test_pi_planner_with_nothing_reachable_ends_stuck():
    data = np.full((20, 20), -1, dtype=np.int8)  # nothing known
    grid = GridMap(data, 0.2, np.array([-2.0, -2.0, 1.5]))
    pi = PIPlanner(
        PlannerConfig(
            sampling=SamplingConfig(n_candidates=2, n_views=3),
            progress=ProgressConfig(stuck_iterations=2),
        )
    )
    recs = [pi.plan(grid, np.array([0.0, 0.0, 1.5]), 0.0, _flat_entropies) for _ in range(3)]
    assert [r.stop_reason for r in recs] == ["", "", "stuck"]
    assert recs[-1].terminated and not recs[0].terminated


def test_pi_planner_that_moves_is_never_stuck():
    pi = PIPlanner(
        PlannerConfig(
            seed=3,
            sampling=SamplingConfig(n_candidates=3, n_views=3, min_goal_distance=1.0),
            progress=ProgressConfig(stuck_iterations=2),
            information=InformationConfig(threshold=0.0),
        )
    )
    start = np.array([0.0, 0.0, 1.5])
    for _ in range(8):
        rec = pi.plan(_room(), start, 0.0, _flat_entropies)
        assert not rec.spin_only and rec.no_progress == 0 and rec.stop_reason == ""
        start = rec.chosen_candidate.goal


def test_aborted_trajectory_blocks_its_goal():
    pi = PIPlanner(
        PlannerConfig(
            seed=0,
            sampling=SamplingConfig(n_candidates=1, n_views=3),
            progress=ProgressConfig(failed_goal_radius=0.5),
        )
    )
    rec = pi.plan(_room(), np.array([0.0, 0.0, 1.5]), 0.0, _flat_entropies)
    goal = rec.chosen_candidate.goal
    pi.guard.trajectory_failed(rec.iteration, "collision")
    assert pi.guard.blocked(goal[None, :2]).tolist() == [True]
    for _ in range(5):
        prop = pi.propose(_room(), np.array([0.0, 0.0, 1.5]), 0.0)
        assert np.linalg.norm(prop.candidates[0].goal[:2] - goal[:2]) > 0.5


def _known_box(n=12, res=0.2):
    og = ObservedSlice((n, n), res, [0.0, 0.0], 1.5)
    og.passes[1:-1, 1:-1] = 1
    og.hits[0, :] = og.hits[-1, :] = og.hits[:, 0] = og.hits[:, -1] = 1
    og.seen[:] = og.passes + og.hits
    return og


@pytest.mark.parametrize("mode", ["frontier", "frequency"])
def test_baselines_end_stuck_when_every_goal_fails(monkeypatch, mode):
    import ap_planner.baselines as baselines_mod

    def always_fails(*_args, **_kwargs):
        raise PlannerError("test: every goal fails")

    monkeypatch.setattr(baselines_mod, "candidate_to_goal", always_fails)
    og = _known_box()
    og.passes[5:7, -2] = 0  # a frontier at the right wall: unknown cells beside free ones
    og.hits[5:7, -1] = 0
    cfg = PlannerConfig(
        planner=mode,
        sampling=SamplingConfig(n_views=3, n_candidates=2),
        progress=ProgressConfig(
            stuck_iterations=2, failed_goal_memory=100, failed_goal_radius=0.05
        ),
        information=InformationConfig(patience=50),
    )
    planner = BaselinePlanner(mode, og, cfg)
    recs = []
    for _ in range(10):
        recs.append(planner.plan(np.array([1.2, 1.2, 1.5]), 0.0))
        if recs[-1].terminated:
            break
    assert recs[-1].stop_reason == "stuck" and len(recs) == 3
    assert "goal failed" in recs[-1].warning


def test_frontier_without_frontiers_ends_by_its_rule_not_stuck():
    og = _known_box()
    cfg = PlannerConfig(
        planner="frontier",
        sampling=SamplingConfig(n_views=3),
        information=InformationConfig(patience=6),
        progress=ProgressConfig(stuck_iterations=2),
    )
    planner = BaselinePlanner("frontier", og, cfg)
    recs = [planner.plan(np.array([1.2, 1.2, 1.5]), 0.0) for _ in range(6)]
    assert [r.stop_reason for r in recs] == [""] * 5 + ["rule"]


def test_missing_reference_reply_leaves_the_termination_count():
    cfg = PlannerConfig(
        seed=0,
        sampling=SamplingConfig(n_candidates=2, n_views=3),
        information=InformationConfig(reference_views=4, threshold=10.0),
    )
    pi = PIPlanner(cfg)
    start = np.array([0.0, 0.0, 1.5])
    low = _flat_entropies
    for _ in range(2):  # two low iterations (the first has no reference to ask for)
        prop = pi.propose(_room(), start, 0.0)
        ref = low(prop.reference) if len(prop.reference) else None
        pi.choose(prop, low(prop.all_views()), ref)
    assert pi.termination.low_count == 2
    prop = pi.propose(_room(), start, 0.0)
    assert len(prop.reference) > 0
    rec = pi.choose(prop, low(prop.all_views()), None)  # the reference reply never came
    assert rec.low_count == 2 and math.isnan(rec.reference_pi)
    # Without reference views configured, the raw best is tested as before.
    raw = PIPlanner(_replace(cfg, information={"reference_views": 0}))
    prop = raw.propose(_room(), start, 0.0)
    assert raw.choose(prop, low(prop.all_views()), None).low_count == 1
