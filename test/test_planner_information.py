import dataclasses
import math

import numpy as np
import pytest

from ap_msgs_py.occupancy import GridMap
from ap_planner.config import GridConfig, InformationConfig, PlannerConfig, SamplingConfig
from ap_planner.errors import PlannerError
from ap_planner.information import (
    MODALITIES,
    Termination,
    ViewEntropies,
    gaussian_entropy,
    predictive_information,
    score_candidates,
    view_totals,
)
from ap_planner.planner import PIPlanner, camera_poses

SIGMA2 = 0.01


def _replace(cfg, **parts):
    """``cfg`` with fields of its nested configs replaced: ``_replace(cfg, information={...})``."""
    return dataclasses.replace(
        cfg, **{k: dataclasses.replace(getattr(cfg, k), **v) for k, v in parts.items()}
    )


def _room(n=30, res=0.2):
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return GridMap(data, res, np.array([-3.0, -3.0, 1.5]))


def _seen_region_fraction(T):
    """Fraction of points along each optical axis (0.3..3 m) with x > 1.5 (the unknown zone)."""
    d = np.linspace(0.3, 3.0, 10)
    pts = T[:, None, :3, 3] + d[None, :, None] * T[:, None, :3, 2]
    return (pts[..., 0] > 1.5).mean(axis=1)


class FakeEnsemble:
    """Two members that agree everywhere except, by ``spread``, in the zone x > 1.5."""

    def __init__(self, spread):
        self.spread = spread
        self.calls = 0

    def __call__(self, T):
        self.calls += 1
        f = _seen_region_fraction(T)
        mu1 = np.zeros_like(f)
        mu2 = self.spread * f
        mixture_var = SIGMA2 + ((mu1 - mu2) / 2) ** 2  # law of total variance, 2 members
        marg = np.repeat(gaussian_entropy(mixture_var)[:, None], 4, axis=1)
        cond = np.repeat(gaussian_entropy(np.full_like(f, SIGMA2))[:, None], 4, axis=1)
        return ViewEntropies(marg, cond)


def test_identical_members_give_zero_information():
    ent = FakeEnsemble(spread=0.0)(camera_poses(np.zeros((5, 3)), np.linspace(0, 6, 5)))
    np.testing.assert_allclose(predictive_information(ent), 0.0, atol=1e-12)
    sc = score_candidates(ent, 5)
    np.testing.assert_allclose(sc.total, 0.0, atol=1e-12)


def test_weights_and_aggregation():
    rng = np.random.default_rng(0)
    cond = rng.uniform(0, 1, (6, 4))
    info = rng.uniform(0, 1, (6, 4))
    ent = ViewEntropies(cond + info, cond)
    sc = score_candidates(ent, 2)
    per = info.reshape(2, 3, 4).mean(axis=1)
    np.testing.assert_allclose(sc.per_modality, per)
    np.testing.assert_allclose(sc.total, per @ [1, 1, 3, 2])
    summed = score_candidates(ent, 2, InformationConfig(aggregate="sum", w_semantic=0))
    np.testing.assert_allclose(summed.total, info.reshape(2, 3, 4).sum(axis=1) @ [1, 1, 0, 2])
    with pytest.raises(PlannerError):
        score_candidates(ent, 4)


def test_from_render_info_structured_array():
    names = [f"{m}_{k}" for m in MODALITIES for k in ("marginal", "conditional")]
    arr = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")] + [(n, "f4") for n in names])
    arr["semantic_marginal"] = [1.0, 2.0, 3.0]
    arr["semantic_conditional"] = 0.5
    ent = ViewEntropies.from_structured(arr)
    np.testing.assert_allclose(predictive_information(ent)[:, 2], [0.5, 1.5, 2.5])
    with pytest.raises(PlannerError, match="entropy fields"):
        ViewEntropies.from_structured(np.zeros(2, dtype=[("x", "f4")]))


def test_planner_prefers_views_into_disagreement():
    cfg = PlannerConfig(
        seed=3,
        sampling=SamplingConfig(n_candidates=8, n_views=10),
        information=InformationConfig(distance_discount=0.0, distance_cost=0.0),
    )
    planner = PIPlanner(cfg)
    fake = FakeEnsemble(spread=2.0)
    rec = planner.plan(_room(), np.array([-1.5, 0.0, 1.5]), 0.0, fake)
    assert len(rec.candidates) == 8 and not rec.fallback and not rec.spin_only
    # Ground truth score, computed here from the fake ensemble's definition.
    truth = []
    for c in rec.candidates:
        f = _seen_region_fraction(c.views)
        truth.append(np.mean(0.5 * np.log1p((f * 2.0 / 2) ** 2 / SIGMA2)) * 7.0)
    truth = np.asarray(truth)
    assert rec.chosen == int(np.argmax(truth))
    np.testing.assert_allclose(rec.totals, truth, rtol=1e-9)
    fractions = [_seen_region_fraction(c.views).mean() for c in rec.candidates]
    assert fractions[rec.chosen] > np.median(fractions)
    assert rec.best_pi == pytest.approx(truth.max())
    assert rec.modality_scores()["semantic"] == pytest.approx(truth.max() / 7.0)


def test_views_follow_trajectory_and_include_goal_spin():
    planner = PIPlanner(PlannerConfig(seed=1, sampling=SamplingConfig(n_candidates=3, n_views=20)))
    proposal = planner.propose(_room(), np.array([0.0, 0.0, 1.5]), 0.5)
    for c in proposal.candidates:
        assert c.views.shape == (20, 4, 4)
        assert c.view_times[-1] == pytest.approx(c.trajectory.duration)
        in_spin = c.view_times > c.trajectory.path_duration
        assert in_spin.sum() >= 2
        np.testing.assert_allclose(c.views[in_spin, :3, 3], np.tile(c.goal, (in_spin.sum(), 1)))
        R = c.views[:, :3, :3]
        np.testing.assert_allclose(np.linalg.det(R), 1.0)
        np.testing.assert_allclose(R[:, :, 1], np.tile([0, 0, -1.0], (20, 1)), atol=1e-12)
    assert proposal.all_views().shape == (60, 4, 4)


def test_camera_pose_convention():
    T = camera_poses(np.array([[1.0, 2.0, 1.5]]), np.array([math.pi / 2]))[0]
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0], atol=1e-12)  # looks along +y
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-12)  # right = +x
    np.testing.assert_allclose(T[:3, 3], [1, 2, 1.5])


def test_termination_after_exactly_five_low_iterations():
    term = Termination(threshold=0.15, patience=5)
    seq = [0.1] * 4 + [0.3] + [0.1] * 5
    fired = [term.update(v) for v in seq]
    assert fired == [False] * 9 + [True]
    assert term.low_count == 5
    planner = PIPlanner(PlannerConfig(seed=0, sampling=SamplingConfig(n_candidates=3, n_views=4)))
    fake = FakeEnsemble(spread=0.0)
    states = []
    for _ in range(6):
        rec = planner.plan(_room(), np.array([0.0, 0.0, 1.5]), 0.0, fake)
        states.append((rec.low_count, rec.terminated))
    assert states == [(1, False), (2, False), (3, False), (4, False), (5, True), (5, True)]


def test_fallback_uses_best_scored_or_random():
    planner = PIPlanner(PlannerConfig(seed=2, sampling=SamplingConfig(n_candidates=4, n_views=5)))
    proposal = planner.propose(_room(), np.array([0.0, 0.0, 1.5]), 0.0)
    fake = FakeEnsemble(spread=2.0)
    partial = [fake(c.views) for c in proposal.candidates[:2]]
    rec = planner.fallback(proposal, partial, "render timed out")
    assert rec.fallback and "timed out" in rec.warning
    assert rec.chosen in (0, 1) and np.isnan(rec.totals[2:]).all()
    assert rec.totals[rec.chosen] == np.nanmax(rec.totals)
    assert planner.termination.low_count == 0
    rec2 = planner.fallback(proposal, [], "render timed out")
    assert rec2.fallback and np.isnan(rec2.best_pi) and 0 <= rec2.chosen < 4


def test_no_free_reachable_goal_spins_in_place():
    data = np.full((10, 10), -1, dtype=np.int8)
    data[5, 5] = 0
    grid = GridMap(data, 0.2, np.array([0.0, 0.0, 1.5]))
    planner = PIPlanner(
        PlannerConfig(
            sampling=SamplingConfig(n_candidates=4, n_views=6), grid=GridConfig(dilation_cells=0)
        )
    )
    start = np.array([1.1, 1.1, 1.4])
    proposal = planner.propose(grid, start, 0.0)
    assert proposal.spin_only and "spinning in place" in proposal.warning
    rec = planner.spin_record(proposal)
    st = rec.trajectory.sample(np.linspace(0, rec.trajectory.duration, 20))
    np.testing.assert_allclose(st.position, np.tile(start, (20, 1)))
    assert st.yaw[-1] == pytest.approx(2 * math.pi)
    # Start outside the map: also a spin, not an exception.
    assert planner.propose(grid, np.array([50.0, 0.0, 1.5]), 0.0).spin_only


class FloorEnsemble(FakeEnsemble):
    """FakeEnsemble plus a disagreement ``floor`` on every view (members' model mismatch)."""

    def __init__(self, spread, floor):
        super().__init__(spread)
        self.floor = floor

    def __call__(self, T):
        ent = super().__call__(T)
        return ViewEntropies(ent.marginal + self.floor, ent.conditional)


def test_reference_views_come_from_flown_trajectories():
    planner = PIPlanner(
        PlannerConfig(
            seed=0,
            sampling=SamplingConfig(n_candidates=3, n_views=4),
            information=InformationConfig(reference_views=6),
        )
    )
    first = planner.propose(_room(), np.array([0.0, 0.0, 1.5]), 0.0)
    assert first.reference.shape == (0, 4, 4)  # nothing flown yet
    rec = planner.plan(_room(), np.array([0.0, 0.0, 1.5]), 0.0, FloorEnsemble(0.0, 0.1))
    assert math.isnan(rec.reference_pi)
    proposal = planner.propose(_room(), rec.chosen_candidate.goal, 0.0)
    assert proposal.reference.shape == (4, 4, 4)  # all 4 flown views (fewer than 6)
    flown = rec.chosen_candidate.views
    for T in proposal.reference:
        assert np.min(np.abs(flown - T).reshape(len(flown), -1).max(axis=1)) < 1e-12
    with pytest.raises(PlannerError, match="reference_views"):
        InformationConfig(reference_views=-1)


def test_termination_tests_excess_over_flown_views():
    # A floor of disagreement everywhere: the raw best never falls below the threshold...
    cfg = PlannerConfig(
        seed=0,
        sampling=SamplingConfig(n_candidates=3, n_views=4),
        information=InformationConfig(threshold=0.15),
    )
    raw = PIPlanner(_replace(cfg, information={"reference_views": 0}))
    calibrated = PIPlanner(_replace(cfg, information={"reference_views": 4}))
    floor = FloorEnsemble(spread=0.0, floor=0.2)  # 0.2 nats per modality: total 1.4
    start = np.array([0.0, 0.0, 1.5])
    for _ in range(6):
        r_raw = raw.plan(_room(), start, 0.0, floor)
        r_cal = calibrated.plan(_room(), start, 0.0, floor)
    assert r_raw.best_pi == pytest.approx(1.4) and not r_raw.terminated
    # ...but the excess over already-flown views is zero: five iterations after the first
    # (which has no reference) the calibrated rule fires.
    assert r_cal.reference_pi == pytest.approx(1.4) and r_cal.terminated
    # Per modality the reference side is recorded too (0.2 each), and absent without one.
    np.testing.assert_allclose(r_cal.reference_scores, [0.2] * 4)
    assert calibrated.history[0].reference_scores.shape == (4,)
    assert np.isnan(calibrated.history[0].reference_scores).all()
    assert np.isnan(r_raw.reference_scores).all()
    assert [h.terminated for h in calibrated.history] == [False] * 5 + [True]
    # A region the members disagree on until it is flown through keeps the excess high.
    explore = PIPlanner(
        _replace(cfg, information={"reference_views": 4}, sampling={"n_candidates": 8})
    )
    fake = LearningEnsemble(spread=2.0, floor=0.2, planner=explore)
    for _ in range(6):
        rec = explore.plan(_room(), np.array([-1.5, 0.0, 1.5]), 0.0, fake)
        if math.isfinite(rec.reference_pi):
            assert rec.reference_pi == pytest.approx(1.4)
            assert rec.best_pi - rec.reference_pi > 0.15
    assert not rec.terminated and rec.low_count == 0


class LearningEnsemble(FloorEnsemble):
    """FloorEnsemble whose extra disagreement is gone on views the planner has flown."""

    def __init__(self, spread, floor, planner):
        super().__init__(spread, floor)
        self.planner = planner

    def __call__(self, T):
        ent = super().__call__(T)
        if not self.planner.flown_views:
            return ent
        flown = np.concatenate(self.planner.flown_views)
        seen = np.array(
            [np.abs(flown - t).reshape(len(flown), -1).max(axis=1).min() < 1e-9 for t in T]
        )
        floor_only = FloorEnsemble(0.0, self.floor)(T)
        marg = np.where(seen[:, None], floor_only.marginal, ent.marginal)
        return ViewEntropies(marg, ent.conditional)


def test_distance_discount_trades_information_for_metres():
    start = np.array([-2.0, 0.0, 1.5])
    cfg = PlannerConfig(
        seed=2,
        sampling=SamplingConfig(n_candidates=6, n_views=5),
        information=InformationConfig(reference_views=0, distance_discount=0.0, distance_cost=0.0),
    )
    plain = PIPlanner(cfg)
    proposal = plain.propose(_room(), start, 0.0)
    lengths = np.array([c.length for c in proposal.candidates])
    assert (lengths > 0).all() and len(set(np.round(lengths, 3))) > 1
    # Information equal for every candidate: without a discount the first wins (argmax),
    # with one the shortest path does.
    n = len(proposal.candidates) * 5
    flat = ViewEntropies(np.full((n, 4), 2.0), np.full((n, 4), 1.0))
    rec = plain.choose(proposal, flat)
    np.testing.assert_allclose(rec.totals, 7.0)
    discounting = PIPlanner(_replace(cfg, information={"distance_discount": 0.2}))
    rec2 = discounting.choose(proposal, flat)
    assert rec2.chosen == int(np.argmin(lengths))
    np.testing.assert_allclose(rec2.totals, 7.0 * np.exp(-0.2 * lengths))
    assert rec2.best_pi == pytest.approx(7.0)  # termination sees the undiscounted best
    costing = PIPlanner(_replace(cfg, information={"distance_cost": 0.1}))
    rec3 = costing.choose(proposal, flat)
    assert rec3.chosen == int(np.argmin(lengths))
    np.testing.assert_allclose(rec3.totals, 7.0 - 0.1 * lengths)


def test_distance_cost_ignores_a_floor_of_disagreement_a_discount_does_not():
    # The farthest candidate adds 0.5 nats over the others; every view also carries a floor
    # of model mismatch (the same for every candidate). The additive cost picks the far one
    # whatever the floor; the multiplicative discount picks it only while the floor is small.
    start = np.array([-2.0, 0.0, 1.5])
    cfg = PlannerConfig(
        seed=2,
        sampling=SamplingConfig(n_candidates=6, n_views=5),
        information=InformationConfig(reference_views=0, distance_discount=0.0, distance_cost=0.0),
    )
    proposal = PIPlanner(cfg).propose(_room(), start, 0.0)
    lengths = np.array([c.length for c in proposal.candidates])
    far = int(np.argmax(lengths))
    n = len(proposal.candidates)
    extra = lengths[far] - np.min(lengths)
    assert 0.5 < extra < 4.0  # the gain outweighs 0.1 nats/m of extra path
    # exp(-0.1 * extra) takes more than the 0.5 gain off a floor f > 0.5 / (e^(0.1 extra) - 1)
    big = 2.0 * 0.5 / np.expm1(0.1 * extra)

    def ents(floor):
        gain = np.zeros((n, 5, 4))
        gain[far] = 0.5 / 7.0  # weighted total +0.5 nats (weights 1, 1, 3, 2)
        info = (floor / 7.0 + gain).reshape(n * 5, 4)
        return ViewEntropies(1.0 + info, np.ones((n * 5, 4)))

    costing = PIPlanner(_replace(cfg, information={"distance_cost": 0.1}))
    discounting = PIPlanner(_replace(cfg, information={"distance_discount": 0.1}))
    chosen_cost = [costing.choose(proposal, ents(f)).chosen for f in (0.0, big)]
    chosen_disc = [discounting.choose(proposal, ents(f)).chosen for f in (0.0, big)]
    assert chosen_cost == [far, far]
    assert chosen_disc[0] == far and chosen_disc[1] != far


def test_rate_choice_trades_gain_over_the_floor_against_flight_time():
    # Every view carries the same floor of disagreement; the longest candidate adds a little
    # more over it than the others' 0.2 nats. By the information alone the long one wins; by
    # information gained per second of flight the quickest of the others does, unless the
    # long one's gain is worth its extra seconds.
    start = np.array([-2.0, 0.0, 1.5])
    cfg = PlannerConfig(
        seed=2,
        sampling=SamplingConfig(n_candidates=6, n_views=5),
        information=InformationConfig(reference_views=5, distance_discount=0.0,
                                      distance_cost=0.0, choice="rate"),
    )
    planner = PIPlanner(cfg)
    proposal = planner.propose(_room(), start, 0.0)
    n = len(proposal.candidates)
    durations = np.array([c.trajectory.duration for c in proposal.candidates])
    far = int(np.argmax(durations))
    others = np.delete(np.arange(n), far)
    quick = int(others[np.argmin(durations[others])])
    floor = 0.7

    def ents(gains):
        info = np.repeat(((floor + np.asarray(gains)) / 7.0)[:, None, None], 5, 1)
        info = np.broadcast_to(info, (n, 5, 4)).reshape(n * 5, 4)
        return ViewEntropies(1.0 + info, np.ones((n * 5, 4)))

    reference = ViewEntropies(np.full((5, 4), 1.0 + floor / 7.0), np.ones((5, 4)))
    ratio = durations[far] / durations[quick]
    assert ratio > 1.02
    gains = np.full(n, 0.2)
    gains[far] = 0.2 * (1.0 + 0.5 * (ratio - 1.0))  # more information, less per second
    rec = planner.choose(proposal, ents(gains), reference)
    assert planner.floor == pytest.approx(floor)
    assert rec.chosen == quick and rec.per_second
    np.testing.assert_allclose(rec.totals, gains / durations, rtol=1e-9)
    assert rec.best_pi == pytest.approx(floor + gains[far])  # termination: the information
    gains[far] = 0.2 * (1.0 + 1.5 * (ratio - 1.0))  # now worth its seconds
    assert planner.choose(proposal, ents(gains), reference).chosen == far
    # Nothing above the floor: chosen as by the cost rule (here information alone).
    flat = np.full(n, -0.1)
    flat[far] = -0.05
    rec = planner.choose(proposal, ents(flat), reference)
    assert rec.chosen == far and not rec.per_second
    np.testing.assert_allclose(rec.totals, floor + flat, rtol=1e-9)


def test_rate_choice_takes_the_floor_in_the_aggregations_terms():
    # The same views scored with ``sum`` (M views' worth of floor) and ``excess`` (the floor
    # already off every view) give the same choice and rates proportional to ``mean``'s.
    start = np.array([-2.0, 0.0, 1.5])
    n_views, floor = 5, 0.7
    cfgs = {
        agg: PlannerConfig(
            seed=2,
            sampling=SamplingConfig(n_candidates=6, n_views=n_views),
            information=InformationConfig(reference_views=5, distance_cost=0.0, choice="rate",
                                          aggregate=agg),
        )
        for agg in ("mean", "sum", "excess")
    }
    proposal = PIPlanner(cfgs["mean"]).propose(_room(), start, 0.0)
    n = len(proposal.candidates)
    gains = np.linspace(0.05, 0.4, n)[::-1]
    info = np.repeat(((floor + gains) / 7.0)[:, None, None], n_views, 1)
    ents = ViewEntropies(1.0 + np.broadcast_to(info, (n, n_views, 4)).reshape(-1, 4),
                         np.ones((n * n_views, 4)))
    reference = ViewEntropies(np.full((5, 4), 1.0 + floor / 7.0), np.ones((5, 4)))
    recs = {agg: PIPlanner(cfg).choose(proposal, ents, reference) for agg, cfg in cfgs.items()}
    assert all(r.per_second for r in recs.values())
    assert len({r.chosen for r in recs.values()}) == 1
    np.testing.assert_allclose(recs["sum"].totals, n_views * recs["mean"].totals, rtol=1e-9)
    np.testing.assert_allclose(recs["excess"].totals, recs["mean"].totals, rtol=1e-9)


def test_rate_choice_is_validated():
    with pytest.raises(PlannerError, match="choice"):
        InformationConfig(choice="ratio")
    # Without reference views there is no floor, and the rule would quietly be the cost.
    with pytest.raises(PlannerError, match="reference_views > 0"):
        InformationConfig(choice="rate", reference_views=0)


def test_spread_boundary_goals_reach_every_stretch_of_unknown_space():
    # A long unknown band along the east (x > 1 m) and a small unknown pocket at the west
    # wall (a doorway's worth): random boundary goals mostly land along the band, spread ones
    # give the pocket a goal every time.
    data = np.zeros((30, 30), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 20:] = -1
    data[14:16, 1:3] = -1
    grid = GridMap(data, 0.2, np.array([-3.0, -3.0, 1.5]))
    start = np.array([-1.0, -2.0, 1.5])
    hits = {}
    for spread in (False, True):
        hits[spread] = 0
        for seed in range(10):
            cfg = PlannerConfig(
                seed=seed,
                sampling=SamplingConfig(
                    n_candidates=8, n_views=3, goal_sampling="mixed", boundary_fraction=0.5,
                    boundary_distance=0.6, boundary_spread=spread,
                ),
            )
            prop = PIPlanner(cfg).propose(grid, start, 0.0)
            goals = np.array([c.goal[:2] for c in prop.candidates])
            assert len(goals) == 8
            # within 0.6 m (plus a cell) of the pocket's cells at x -2.8..-2.4, y -0.2..0.2
            hits[spread] += bool(
                np.any((goals[:, 0] < -1.6) & (np.abs(goals[:, 1]) < 1.0))
            )
    assert hits[True] == 10
    assert hits[False] < 10


def test_mixed_goals_reach_for_unknown_space_and_avoid_earlier_goals():
    data = np.zeros((30, 30), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 20:] = -1  # x > 1.0 m unknown
    grid = GridMap(data, 0.2, np.array([-3.0, -3.0, 1.5]))
    start = np.array([-2.0, 0.0, 1.5])
    near_unknown = []
    for mode in ("uniform", "mixed"):
        cfg = PlannerConfig(
            seed=4,
            sampling=SamplingConfig(
                n_candidates=8,
                n_views=3,
                goal_sampling=mode,
                boundary_fraction=0.5,
                boundary_distance=0.6,
            ),
        )
        prop = PIPlanner(cfg).propose(grid, start, 0.0)
        x = np.array([c.goal[0] for c in prop.candidates])
        near_unknown.append(int(np.sum(x >= 0.4)))
    # Cells within 0.6 m of the unknown half are the columns centred at x = 0.5, 0.7, 0.9 m:
    # half the mixed sample is drawn there, a sixth of the uniform one on average.
    assert near_unknown[1] >= 4 and near_unknown[1] > near_unknown[0]
    # Earlier goals are not drawn again while others are left.
    cfg = PlannerConfig(
        seed=0,
        sampling=SamplingConfig(
            n_candidates=4, n_views=3, goal_sampling="mixed", revisit_radius=1.0
        ),
    )
    planner = PIPlanner(cfg)
    planner.chosen_goals = [np.array([0.0, 0.0, 1.5])]
    for _ in range(5):
        prop = planner.propose(_room(), start, 0.0)
        for c in prop.candidates:
            assert np.linalg.norm(c.goal[:2]) > 1.0
    with pytest.raises(PlannerError, match="goal_sampling"):
        PlannerConfig(sampling=SamplingConfig(goal_sampling="frontier"))


def test_relative_termination_follows_the_runs_own_scale():
    # Information ten times larger than the absolute threshold's scale: the absolute rule
    # never fires, the relative one fires once the excess stays below 30 % of its peak.
    term = Termination(threshold=0.0, patience=2, relative=0.3)
    fired = [term.update(x) for x in (5.0, 8.0, 3.0, 2.0, 2.3, 1.0)]
    assert term.peak == 8.0 and term.level == pytest.approx(2.4)
    # 3.0 is above 30 % of the peak 8.0; 2.0 and 2.3 are two low iterations in a row.
    assert fired == [False, False, False, False, True, True]
    assert not Termination(threshold=0.0, patience=2).update(2.0)  # absolute rule: never
    with pytest.raises(PlannerError, match="relative"):
        Termination(relative=1.0)


class NoisyFloorEnsemble:
    """Covered scene: every view's information is a floor plus independent per-view noise."""

    def __init__(self, floor, noise, seed=0):
        self.floor, self.noise = floor, noise
        self.rng = np.random.default_rng(seed)

    def __call__(self, T):
        n = len(T)
        cond = np.zeros((n, 4))
        info = self.floor + self.noise * self.rng.standard_normal((n, 4))
        return ViewEntropies(cond + np.maximum(info, 0.0), cond)


def test_reference_groups_cancel_the_best_of_n_bias():
    # No view is better than a flown one, but the best of 10 candidates of 4 noisy views
    # beats the mean of the flown views by the order statistic; against the best of 10
    # flown groups of 4 it does not.
    cfg = PlannerConfig(
        seed=3,
        sampling=SamplingConfig(n_candidates=10, n_views=4),
        information=InformationConfig(threshold=0.0),
    )
    grouped = PIPlanner(_replace(cfg, information={"reference_views": 40}))
    start = np.array([0.0, 0.0, 1.5])
    ens = NoisyFloorEnsemble(floor=0.3, noise=0.1)
    excess, versus_mean = [], []
    for _ in range(12):
        proposal = grouped.propose(_room(), start, 0.0)
        if sum(len(v) for v in grouped.flown_views) > 4:
            assert len(proposal.reference) == 40  # 10 windows of 4 consecutive views
        ref_ent = ens(proposal.reference) if len(proposal.reference) else None
        rec = grouped.choose(proposal, ens(proposal.all_views()), ref_ent)
        start = rec.chosen_candidate.goal
        if math.isfinite(rec.reference_pi):
            excess.append(rec.best_pi - rec.reference_pi)
            mean_ref = score_candidates(ref_ent, 1, grouped.information).total[0]
            versus_mean.append(rec.best_pi - mean_ref)
    assert len(excess) >= 10
    assert np.mean(versus_mean) > 0.15  # the old comparison: best of 10 against a mean
    assert abs(np.mean(excess)) < 0.1 * np.mean(versus_mean) + 0.02


def test_excess_aggregation_keeps_one_view_into_unknown_space():
    # A floor of 1.0 nats on every view (seen space), noise on top; candidate 0 has one view
    # of 8 into unknown space (+2 nats). The mean drowns it in the others' noise, the
    # excess over the flown views' median does not.
    rng = np.random.default_rng(5)
    n, m = 10, 8
    info = 1.0 / 7.0 + 0.04 * rng.standard_normal((n, m, 4))
    info[0, -1] += 2.0 / 7.0  # weighted (1, 1, 3, 2): +2 nats
    info[1:, :, 0] += 0.05  # the others: a little more colour disagreement on every view
    ent = ViewEntropies(1.0 + info.reshape(n * m, 4), np.ones((n * m, 4)))
    flown = ViewEntropies(np.full((16, 4), 1.0 + 1.0 / 7.0), np.ones((16, 4)))
    mean_cfg = InformationConfig(aggregate="mean")
    excess_cfg = InformationConfig(aggregate="excess")
    floor = float(np.median(view_totals(flown, excess_cfg)))
    assert floor == pytest.approx(1.0)
    assert score_candidates(ent, n, mean_cfg).best != 0
    sc = score_candidates(ent, n, excess_cfg, floor)
    assert sc.best == 0 and sc.total[0] > 0.2
    assert (sc.total >= 0).all()
    np.testing.assert_allclose(sc.per_modality, score_candidates(ent, n, mean_cfg).per_modality)
    with pytest.raises(PlannerError, match="aggregate"):
        InformationConfig(aggregate="max")


def test_planner_with_excess_aggregation_scores_against_the_flown_median():
    cfg = PlannerConfig(
        seed=0,
        sampling=SamplingConfig(n_candidates=3, n_views=4),
        information=InformationConfig(reference_views=8, aggregate="excess", distance_cost=0.0),
    )
    planner = PIPlanner(cfg)
    start = np.array([0.0, 0.0, 1.5])
    floor = FloorEnsemble(spread=0.0, floor=0.2)  # 1.4 nats on every view, nothing else
    for _ in range(3):
        rec = planner.plan(_room(), start, 0.0, floor)
        start = rec.chosen_candidate.goal
    assert planner.floor == pytest.approx(1.4)
    assert rec.best_pi == pytest.approx(0.0, abs=1e-9)  # nothing above the floor
    assert rec.reference_pi == pytest.approx(0.0, abs=1e-9)


def test_windowed_termination_lets_one_high_iteration_pass():
    """'patience of the last window' low iterations fire where 'patience in a row' does not:
    the demo run of session 14 had one iteration at 0.256 among lows at 0.25."""
    seq = [1.0, 0.2, 0.1, 0.15, 0.256, 0.1, 0.2, 0.05, 0.1]
    in_a_row = Termination(threshold=0.25, patience=6)
    windowed = Termination(threshold=0.25, patience=6, window=8)
    fired_row = [in_a_row.update(x) for x in seq]
    fired_win = [windowed.update(x) for x in seq]
    assert not any(fired_row) and in_a_row.low_count == 4
    # lows at indices 1-3 and 5-7 make six of the last eight at index 7
    assert fired_win == [False] * 7 + [True, True]
    assert windowed.low_count == 6
    # a window equal to the patience is the rule in a row, count included
    same = Termination(threshold=0.25, patience=3, window=3)
    plain = Termination(threshold=0.25, patience=3)
    for x in (0.1, 0.3, 0.1, 0.1, 0.2):
        assert same.update(x) == plain.update(x) and same.low_count == plain.low_count
    assert plain.terminated
    # old lows slide out of the window
    slide = Termination(threshold=0.25, patience=2, window=3)
    assert [slide.update(x) for x in (0.1, 0.9, 0.9, 0.1, 0.9)] == [False] * 5
    with pytest.raises(PlannerError, match="window"):
        Termination(patience=5, window=4)
    with pytest.raises(PlannerError, match="window"):
        PlannerConfig.from_dict({"information": {"patience": 8, "window": 6}})
