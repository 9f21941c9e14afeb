import math

import numpy as np
import pytest

from ap_msgs_py.occupancy import GridMap
from ap_planner.config import GridConfig, PlannerConfig
from ap_planner.errors import PlannerError
from ap_planner.grid import build_planning_grid, plan_path, shortest_paths, supercover_cells

S2 = math.sqrt(2.0)


def _grid(data, res=1.0):
    return GridMap(np.asarray(data, dtype=np.int8), res, np.array([0.0, 0.0, 1.5]))


def _center(cell, res=1.0):
    return np.array([(cell[1] + 0.5) * res, (cell[0] + 0.5) * res])


def _dense_cells(waypoints, res):
    """Cells of densely sampled points on the waypoint polyline (independent of supercover)."""
    out = []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        s = np.linspace(0, 1, 2000)[:, None]
        p = a[None] + s * (b - a)[None]
        out.append(np.floor(p[:, ::-1] / res).astype(int))
    return np.unique(np.concatenate(out), axis=0)


@pytest.mark.parametrize(
    "goal, expected", [((4, 4), 4 * S2), ((0, 4), 4.0), ((2, 4), 2 * S2 + 2), ((3, 0), 3.0)]
)
def test_dijkstra_open_grid_known_lengths(goal, expected):
    pg = build_planning_grid(_grid(np.zeros((5, 5))), GridConfig(dilation_cells=0, margin_cells=0))
    sp = shortest_paths(pg, _center((0, 0)))
    assert sp.distance[goal] == pytest.approx(expected)
    cells = sp.cell_path(goal)
    steps = np.linalg.norm(np.diff(cells, axis=0), axis=1)
    assert steps.sum() == pytest.approx(expected)


def test_dijkstra_detour_around_wall_without_corner_cutting():
    data = np.zeros((5, 5))
    data[0:4, 2] = 100  # wall with one opening at row 4
    pg = build_planning_grid(_grid(data), GridConfig(dilation_cells=0, margin_cells=0))
    sp = shortest_paths(pg, _center((0, 0)))
    # Down to (4, 1), through the opening (4, 2) to (4, 3), diagonal, up to (0, 4).
    assert sp.distance[4, 2] == pytest.approx(4 + S2)
    assert sp.distance[0, 4] == pytest.approx(8 + 2 * S2)
    assert not np.isfinite(sp.distance[0, 2])


def test_dilation_blocks_neighbours_and_paths_avoid_it():
    data = np.zeros((9, 9))
    data[4, 4] = 100
    pg = build_planning_grid(_grid(data, 0.1), GridConfig(margin_cells=0))
    assert not pg.traversable[4, 4]
    assert not pg.traversable[3, 4] and not pg.traversable[4, 5]
    assert pg.traversable[3, 3]  # one-cell disk: diagonal neighbour stays free
    pg2 = build_planning_grid(_grid(data, 0.1), GridConfig(dilation_radius=0.25))
    assert not pg2.traversable[2, 4] and not pg2.traversable[3, 3]
    sp = shortest_paths(pg2, _center((4, 0), 0.1))
    path = plan_path(pg2, sp, _center((4, 0), 0.1), (4, 8))
    cells = _dense_cells(path.waypoints, 0.1)
    assert pg2.traversable[cells[:, 0], cells[:, 1]].all()
    assert path.length <= path.dijkstra_length + 1e-9
    assert path.length > 0.8  # had to go round


def test_margin_keeps_goals_and_paths_a_cell_from_unknown_space():
    data = np.zeros((7, 9))
    data[:, 6:] = -1  # unknown right part
    data[0, :] = data[-1, :] = 100
    pg = build_planning_grid(_grid(data), GridConfig(dilation_cells=0))
    assert pg.free[3, 5] and not pg.traversable[3, 5]  # free, but next to unknown
    assert pg.traversable[3, 4] and not pg.traversable[1, 2]  # row 1: next to the wall
    assert not build_planning_grid(_grid(data), GridConfig(dilation_cells=0,
                                                          margin_cells=2)).traversable[3, 4]
    assert build_planning_grid(
        _grid(data), GridConfig(dilation_cells=0, margin_cells=0)
    ).traversable[3, 5]


def test_unknown_is_neither_goal_nor_passage():
    data = np.zeros((7, 7))
    data[1:6, 3] = -1  # unknown strip: the straight line would cross it
    pg = build_planning_grid(_grid(data), GridConfig(dilation_cells=0, margin_cells=0))
    sp = shortest_paths(pg, _center((3, 0)))
    assert not np.isfinite(sp.distance[3, 3])
    with pytest.raises(PlannerError):
        sp.cell_path((3, 3))
    path = plan_path(pg, sp, _center((3, 0)), (3, 6))
    cells = _dense_cells(path.waypoints, 1.0)
    assert pg.traversable[cells[:, 0], cells[:, 1]].all()
    # Round the strip through row 0 (or 6), never diagonally past its end cell.
    assert path.dijkstra_length == pytest.approx(4 + 4 * S2)


def test_random_grids_paths_stay_in_traversable_space():
    rng = np.random.default_rng(7)
    for trial in range(6):
        data = rng.choice([0, 100, -1], p=[0.8, 0.12, 0.08], size=(25, 25)).astype(np.int8)
        data[12, 12] = 0
        pg = build_planning_grid(_grid(data, 0.2), GridConfig(dilation_cells=trial % 2))
        if not pg.traversable[12, 12]:
            continue
        start = _center((12, 12), 0.2)
        sp = shortest_paths(pg, start)
        reach = np.argwhere(sp.reachable)
        for goal in reach[rng.choice(len(reach), size=min(5, len(reach)), replace=False)]:
            path = plan_path(pg, sp, start, (int(goal[0]), int(goal[1])))
            cells = _dense_cells(path.waypoints, 0.2)
            assert pg.traversable[cells[:, 0], cells[:, 1]].all()
            assert path.length <= path.dijkstra_length + 1e-9


def test_supercover_includes_corner_neighbours():
    cells = {tuple(c) for c in supercover_cells([0.5, 0.5], [2.5, 2.5])}
    assert {(0, 0), (1, 1), (2, 2), (0, 1), (1, 0), (1, 2), (2, 1)} <= cells
    straight = {tuple(c) for c in supercover_cells([0.5, 0.5], [0.5, 3.5])}
    assert straight == {(0, 0), (0, 1), (0, 2), (0, 3)}


def test_start_outside_or_far_from_free_space_raises():
    pg = build_planning_grid(_grid(np.zeros((4, 4))), GridConfig(dilation_cells=0, margin_cells=0))
    with pytest.raises(PlannerError, match="outside"):
        shortest_paths(pg, [10.0, 10.0])
    data = np.full((6, 6), 100)
    data[0, 0] = 0
    pg2 = build_planning_grid(_grid(data), GridConfig(dilation_cells=0, margin_cells=0))
    with pytest.raises(PlannerError, match="from known free space"):
        shortest_paths(pg2, _center((5, 5)), snap_radius=1.0)


def test_candidate_trajectories_stay_in_traversable_cells_through_a_doorway():
    """An L-shaped route through a narrow door: the min-snap curve must not cut the corner."""
    from ap_planner.grid import build_planning_grid
    from ap_planner.grid import shortest_paths as dijkstra_paths
    from ap_planner.planner import TrajectoryBuilder, candidate_to_goal, first_untraversable

    res = 0.2
    data = np.zeros((30, 30), np.int8)
    data[15, :] = 100  # a wall along y = 3 m ...
    data[15, 6:11] = 0  # ... with a 1 m door at x = 1.2..2.2 m
    grid = build_planning_grid(_grid(data, res), GridConfig(dilation_radius=0.3))
    start = np.array([0.5, 1.0, 1.5])
    paths = dijkstra_paths(grid, start[:2], snap_radius=0.6)
    cfg = PlannerConfig()
    builder = TrajectoryBuilder(cfg.timing, cfg.yaw)
    goal = (25, 27)  # far side, to the right: the route turns at the door
    cand = candidate_to_goal(builder, grid, paths, start, 0.0, goal, 1.5, 6)
    assert first_untraversable(cand.trajectory, grid, start[:2], 0.0) is None
    xy = cand.trajectory.sample(np.linspace(0, cand.trajectory.path_duration, 400)).position
    # The waypoints are split to at most max_segment_length (1 m) before the solve, and the
    # trajectory's segments are the candidate's waypoints, so a refinement splits the
    # segment that left the free cells and not another.
    assert np.linalg.norm(np.diff(cand.waypoints, axis=0), axis=1).max() <= 1.0 + 1e-9
    assert len(cand.trajectory.position.breaks) == len(cand.waypoints)
    rc = grid.world_to_cell(xy[:, :2])
    assert grid.traversable[rc[:, 0], rc[:, 1]].all()
    # The check itself does find a violation: a straight shot through the wall.
    straight = builder.build(np.array([[0.5, 1.0, 1.5], [5.0, 5.0, 1.5]]), 0.0)
    bad = first_untraversable(straight, grid, start[:2], 0.0)
    assert bad is not None and 2.4 <= bad[1] <= 3.6


def test_start_exemption_does_not_cover_a_curve_into_a_wall():
    from ap_planner.planner import TrajectoryBuilder, untraversable_times

    data = np.zeros((20, 20))
    data[:, 12] = 100  # a wall at x in [1.2, 1.3)
    grid = build_planning_grid(_grid(data, 0.1), GridConfig(dilation_cells=2))
    start = np.array([1.0, 1.0, 1.5])  # inside the inflation, 0.2 m from the wall
    builder = TrajectoryBuilder()
    away = builder.build(np.array([start, [0.4, 1.0, 1.5]]), 0.0)
    assert len(untraversable_times(away, grid, start[:2], 0.6)) == 0  # leaving is allowed
    into = builder.build(np.array([start, [1.25, 1.0, 1.5]]), 0.0)
    # Every sample of this curve is within 0.6 m of the start; the old exemption let it
    # run into the wall.
    assert len(untraversable_times(into, grid, start[:2], 0.6)) > 0
