"""Planner timings: min-snap build + solve, and one planning iteration without rendering.

Goals (issue 5): min-snap under 10 ms all-in at 30 waypoints; one iteration of 20
candidates x 20 views under 0.5 s (rendering excluded: the entropies are synthetic).
"""

from __future__ import annotations

import time

import numpy as np

from ap_msgs_py.occupancy import GridMap
from ap_planner.config import PlannerConfig, SamplingConfig
from ap_planner.information import ViewEntropies
from ap_planner.minsnap import solve_min_snap
from ap_planner.planner import PIPlanner
from ap_planner.timing import segment_times
from ap_planner.yaw import ballerina_yaw


def _median_ms(fn, repeats):
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


def bench_min_snap() -> None:
    rng = np.random.default_rng(0)
    for k in (10, 20, 30):
        wp = np.cumsum(rng.uniform(-1.0, 1.0, size=(k, 3)), axis=0)

        def run(wp=wp):
            times = segment_times(wp)
            yaw = ballerina_yaw(times, 0.0)
            solve_min_snap(wp, times, yaw.waypoints, yaw.times)

        med, best = _median_ms(run, 30)
        n_seg = k - 1 + 4
        print(
            f"min-snap {k:2d} waypoints (+4 spin segments, {8 * (3 * (k - 1) + n_seg)} vars): "
            f"median {med:6.2f} ms, best {best:6.2f} ms  (goal < 10 ms at 30)"
        )


def _apartment() -> GridMap:
    data = np.zeros((60, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 40] = 100
    data[25:35, 40] = 0  # door
    data[30, 10:30] = 100
    data[45:, 60:] = -1  # unseen corner
    return GridMap(data, 0.1, np.array([-4.0, -3.0, 1.5]))


def bench_iteration() -> None:
    grid = _apartment()
    cfg = PlannerConfig(sampling=SamplingConfig(n_candidates=20, n_views=20), seed=0)
    start = np.array([-3.0, -2.0, 1.5])

    def fake(T):
        x = T[:, 0, 3]
        m = np.repeat((1.0 + 0.1 * x)[:, None], 4, axis=1)
        return ViewEntropies(m, np.ones_like(m))

    def run():
        PIPlanner(cfg).plan(grid, start, 0.0, fake)

    med, best = _median_ms(run, 5)
    print(
        f"planning iteration 20 candidates x 20 views (no rendering): median {med:6.1f} ms, "
        f"best {best:6.1f} ms  (goal < 500 ms)"
    )


if __name__ == "__main__":
    bench_min_snap()
    bench_iteration()
