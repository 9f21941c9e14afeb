import math

import numpy as np
import pytest

from ap_msgs_py.occupancy import GridMap
from ap_planner.baselines import (
    BaselinePlanner,
    ObservedSlice,
    frequency_distribution,
    frontier_clusters,
    frontier_mask,
)
from ap_planner.config import (
    BaselineConfig,
    GridConfig,
    InformationConfig,
    PlannerConfig,
    SamplingConfig,
)
from ap_planner.planner import camera_poses

U, F, O = -1, 0, 100
K = np.array([[16.0, 0, 16.0], [0, 16.0, 12.0], [0, 0, 1]])  # 32 x 24, 90 deg hfov


def test_frontier_mask_on_hand_made_grid():
    data = np.array(
        [
            [F, F, F, U, U],
            [F, O, F, U, U],
            [F, F, F, F, U],
            [U, F, F, F, F],
        ]
    )
    expected = np.array(
        [
            [0, 0, 1, 0, 0],
            [0, 0, 1, 0, 0],
            [1, 0, 0, 1, 0],
            [0, 1, 0, 0, 1],
        ],
        dtype=bool,
    )
    np.testing.assert_array_equal(frontier_mask(data), expected)


def test_frontier_clusters_and_minimum_size():
    mask = np.zeros((6, 6), dtype=bool)
    mask[0, 0:3] = True  # cluster of 3
    mask[4, 4] = mask[5, 5] = True  # diagonal pair: one 8-connected cluster
    mask[3, 0] = True  # single cell
    labels, n = frontier_clusters(mask, min_cells=1)
    assert n == 3 and labels[4, 4] == labels[5, 5] != 0
    labels2, n2 = frontier_clusters(mask, min_cells=2)
    assert n2 == 2 and labels2[3, 0] == 0


def test_frequency_distribution_formula():
    p = frequency_distribution([3, 4, 5, 3], beta=1.0)
    assert p.sum() == pytest.approx(1.0)
    assert p[0] / p[1] == pytest.approx(math.e) and p[0] == pytest.approx(p[3])
    assert p[1] / p[2] == pytest.approx(math.e)
    flat = frequency_distribution([1, 7, 2], beta=0.0)
    np.testing.assert_allclose(flat, 1 / 3)


def _wall_depth(distance):
    """Depth image of a wall perpendicular to the optical axis at ``distance`` m."""
    return np.full((24, 32), distance, dtype=np.float32)


def test_ray_casting_marks_free_then_occupied():
    og = ObservedSlice((20, 40), 0.1, [0.0, -1.0], 1.5, BaselineConfig(band=0.1, max_range=4.0))
    T = camera_poses(np.array([[0.05, 0.0, 1.5]]), np.array([0.0]))[0]
    n = og.integrate(_wall_depth(2.0), K, T)
    assert n > 0
    occ = og.occupancy()
    row = 10  # y in [0, 0.1)
    assert (occ[row, 0:19] == F).all()  # free from the camera to the wall
    assert occ[row, 20] == O  # the wall at x = 2.0 .. 2.1
    assert (occ[row, 22:] == U).all()  # behind the wall: never seen
    assert occ[0, 30] == U  # outside the 90 deg field of view near the camera's side
    assert og.seen[row, 5] == 1 and og.seen[row, 30] == 0
    # Nothing hit (+inf) clears up to the range limit and marks nothing occupied.
    og2 = ObservedSlice((20, 60), 0.1, [0.0, -1.0], 1.5, BaselineConfig(band=0.1, max_range=3.0))
    og2.integrate(np.full((24, 32), np.inf, np.float32), K, T)
    occ2 = og2.occupancy()
    assert (occ2 != O).all() and (occ2[row, 1:29] == F).all() and (occ2[row, 31:] == U).all()


def _box_observed(n=30, res=0.2):
    """An observed grid: left half of a room seen, right half unknown."""
    og = ObservedSlice((n, n), res, [-3.0, -3.0], 1.5)
    og.passes[1:-1, 1 : n // 2] = 1
    og.hits[0, :] = og.hits[-1, :] = og.hits[:, 0] = 1
    og.seen[:] = og.passes + og.hits
    return og


def test_frontier_planner_goes_to_closest_unvisited_frontier():
    og = _box_observed()
    cfg = PlannerConfig(planner="frontier", seed=0, sampling=SamplingConfig(n_views=6))
    planner = BaselinePlanner("frontier", og, cfg)
    start = np.array([-2.0, 0.0, 1.5])
    rec = planner.plan(start, 0.0)
    goal = rec.chosen_candidate.goal
    # Frontier column: the last known free column (col 14, x in [-0.2, 0.0)); goals are the
    # traversable cells within two cells of it (the planning grid keeps a cell of margin
    # from unknown space), the nearest of them from the start.
    assert goal[0] == pytest.approx(-0.5)
    assert abs(goal[1] - start[1]) < 0.3  # the nearest frontier cell, straight ahead
    assert not rec.spin_only and rec.trajectory.duration > rec.trajectory.path_duration
    rec2 = planner.plan(start, 0.0)
    assert np.linalg.norm(rec2.chosen_candidate.goal[:2] - goal[:2]) > 0.5  # visited skipped


def test_frontier_planner_spins_and_terminates_without_frontiers():
    og = ObservedSlice((10, 10), 0.2, [0.0, 0.0], 1.5)
    og.passes[1:-1, 1:-1] = 1
    og.hits[0, :] = og.hits[-1, :] = og.hits[:, 0] = og.hits[:, -1] = 1
    cfg = PlannerConfig(
        planner="frontier",
        sampling=SamplingConfig(n_views=4),
        information=InformationConfig(patience=2),
    )
    planner = BaselinePlanner("frontier", og, cfg)
    recs = [planner.plan(np.array([1.0, 1.0, 1.5]), 0.0) for _ in range(2)]
    assert all(r.spin_only and "frontier" in r.warning for r in recs)
    assert [r.terminated for r in recs] == [False, True]


def test_frequency_planner_prefers_rarely_seen_cells():
    og = ObservedSlice((8, 8), 0.25, [0.0, 0.0], 1.5)
    og.passes[:, :] = 1
    og.seen[:, :] = 10
    og.seen[1, 6] = 0  # one rarely seen cell
    cfg = PlannerConfig(
        planner="frequency",
        seed=5,
        sampling=SamplingConfig(n_views=3),
        baseline=BaselineConfig(beta=2.0),
        grid=GridConfig(dilation_cells=0),
    )
    planner = BaselinePlanner("frequency", og, cfg)
    goals = [planner.plan(np.array([0.3, 0.3, 1.5]), 0.0).chosen_candidate.goal for _ in range(6)]
    hits = sum(np.allclose(g[:2], [1.625, 0.375]) for g in goals)
    # p(rare cell) = 1 / (1 + 62 exp(-20)) ~ 1.
    assert hits == 6
    # With beta = 0 the draw is uniform: goals spread over many cells.
    planner0 = BaselinePlanner(
        "frequency",
        og,
        PlannerConfig(
            planner="frequency",
            baseline=BaselineConfig(beta=0.0),
            sampling=SamplingConfig(n_views=3),
            grid=GridConfig(dilation_cells=0),
        ),
    )
    spread = {
        tuple(np.round(planner0.plan(np.array([0.3, 0.3, 1.5]), 0.0).chosen_candidate.goal[:2], 3))
        for _ in range(6)
    }
    assert len(spread) >= 4


def test_observed_grid_like_mapper_grid():
    grid = GridMap(np.zeros((5, 7), np.int8), 0.3, np.array([1.0, 2.0, 1.5]))
    og = ObservedSlice.like(grid, 1.5)
    assert og.shape == (5, 7) and og.resolution == 0.3
    gm = og.to_grid_map()
    assert (gm.data == U).all() and gm.origin[2] == 1.5


def test_frequency_order_survives_underflowing_probabilities():
    from ap_planner.baselines import weighted_order

    og = ObservedSlice((8, 8), 0.25, [0.0, 0.0], 1.5)
    og.passes[:, :] = 1
    og.seen[:, :] = 5000  # exp(-beta * 5000) underflows to 0 for all but one cell
    og.seen[1, 6] = 0
    cfg = PlannerConfig(
        planner="frequency",
        seed=5,
        sampling=SamplingConfig(n_views=3),
        baseline=BaselineConfig(beta=1.0),
        grid=GridConfig(dilation_cells=0),
    )
    planner = BaselinePlanner("frequency", og, cfg)
    rec = planner.plan(np.array([0.3, 0.3, 1.5]), 0.0)  # rng.choice(p=...) raised ValueError
    assert np.allclose(rec.chosen_candidate.goal[:2], [1.625, 0.375])
    order = weighted_order(np.array([0.0, 1.0, 0.0, 3.0]), np.random.default_rng(0))
    assert sorted(order.tolist()) == [0, 1, 2, 3] and set(order[:2].tolist()) == {1, 3}
