import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.ros

MODS = ("rgb", "depth", "semantic", "occupancy")
START = np.array([-1.0, 0.0, 1.5])


def _room_grid():
    from ap_msgs_py.occupancy import GridMap

    data = np.zeros((30, 30), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return GridMap(data, 0.2, np.array([-3.0, -3.0, 1.5]))


class FakeSim:
    """Odometry at START, 'succeeded' for the initial spin (id 0) and each trajectory it gets."""

    def __init__(self, node, auto_succeed=True, repeat_initial=True):
        from action_msgs.msg import GoalStatus
        from nav_msgs.msg import Odometry
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from ap_msgs_py import topics
        from ap_msgs_py.geometry import BodyState, state_to_odometry
        from ap_msgs_py.runtime import qos
        from ap_msgs_py.status import STATUS_SUCCEEDED, make_goal_status
        from ap_msgs_py.trajectory import trajectory_id, trajectory_to_states

        self.trajectories = []
        self.status_pub = node.create_publisher(
            GoalStatus, topics.TRAJECTORY_STATUS, qos("latched")
        )
        odom_pub = node.create_publisher(Odometry, topics.ODOMETRY, qos("sensor"))
        state = BodyState(START, np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3))
        self.succeed = lambda tid: self.status_pub.publish(make_goal_status(tid, STATUS_SUCCEEDED))

        def on_traj(msg):
            self.trajectories.append((trajectory_id(msg), trajectory_to_states(msg)))
            if auto_succeed:
                self.succeed(trajectory_id(msg))

        node.create_subscription(
            MultiDOFJointTrajectory, topics.TRAJECTORY, on_traj, qos("reliable")
        )
        node.create_timer(
            0.05, lambda: odom_pub.publish(state_to_odometry(state, 0, "map", "base_link"))
        )
        if repeat_initial:
            node.create_timer(0.2, lambda: None if self.trajectories else self.succeed(0))
        else:
            self.succeed(0)  # once: a planner that joins later gets it from the latched topic


class FakeMapper:
    """Latched occupancy, diagnostics, and render replies (info grows with x of the view)."""

    def __init__(self, node, reply=True, spread=1.0):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from nav_msgs.msg import OccupancyGrid
        from sensor_msgs.msg import PointCloud2

        from ap_msgs_py import topics
        from ap_msgs_py.diagnostics import diagnostics_to_figures, figures_to_diagnostics
        from ap_msgs_py.geometry import pose_array_to_matrices
        from ap_msgs_py.occupancy import grid_to_occupancy
        from ap_msgs_py.point_cloud import array_to_cloud
        from ap_msgs_py.runtime import qos

        self.requests = []
        self.sizes = []
        self.planner_diag = []
        self.steps = 10_000
        self.total = 1  # train_steps in all
        self.frames = None  # frames received in all (None: not reported)
        occ = node.create_publisher(OccupancyGrid, topics.OCCUPANCY, qos("latched"))
        occ.publish(grid_to_occupancy(_room_grid(), 0))
        info_pub = node.create_publisher(PointCloud2, topics.RENDER_INFO, qos("reliable"))
        diag_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos("reliable"))
        fields = [(c, "f4") for c in "xyz"] + [
            (f"{m}_{k}", "f4") for m in MODS for k in ("marginal", "conditional")
        ]

        def on_views(msg):
            self.requests.append(msg.header.stamp)
            self.sizes.append(len(msg.poses))
            if not reply:
                return
            T = pose_array_to_matrices(msg)
            arr = np.zeros(len(T), dtype=fields)
            for i, c in enumerate("xyz"):
                arr[c] = T[:, i, 3]
            for m in MODS:
                arr[f"{m}_conditional"] = 1.0
                arr[f"{m}_marginal"] = 1.0 + spread * np.maximum(T[:, 0, 3] + 3.0, 0.0)
            info_pub.publish(array_to_cloud(arr, msg.header.stamp, "map"))

        def on_diag(msg):
            figs = diagnostics_to_figures(msg)
            if "ap_planner" in figs:
                self.planner_diag.append(figs["ap_planner"])

        node.create_subscription(PoseArray, topics.RENDER_VIEWS, on_views, qos("reliable"))
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos("reliable"))
        node.create_timer(
            0.1,
            lambda: diag_pub.publish(
                figures_to_diagnostics(
                    "ap_mapper",
                    {"steps_since_last_frame": self.steps, "train_steps": self.total,
                     **({} if self.frames is None else {"frames": self.frames})},
                )
            ),
        )


def _setup(ros_ctx, **params):
    from rclpy.node import Node

    from ap_msgs_py.runtime import parameters_from_dict
    from ap_planner.node import PlannerNode

    context, executor = ros_ctx
    base = {"sampling.n_candidates": 3, "sampling.n_views": 4, "tick_period_s": 0.05, "seed": 1}
    base.update(params)
    planner = PlannerNode(context=context, parameter_overrides=parameters_from_dict(base))
    helper = Node("fakes", context=context)
    executor.add_node(planner)
    executor.add_node(helper)
    return planner, helper, executor


@pytest.mark.slow
def test_pi_planner_publishes_valid_trajectory_after_success(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    no_cost = {"information.distance_discount": 0.0, "information.distance_cost": 0.0}
    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, **no_cost)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper)
    mapper.steps = 10  # not trained enough yet: the planner must wait
    assert not spin_until(ex, lambda: len(sim.trajectories) > 0, 1.5)
    mapper.steps = 100
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, 20.0)
    tid, states = sim.trajectories[0]
    # One request per round: every candidate's views (the first round has nothing flown yet
    # to take reference views from), the second round with the 8 reference views too.
    assert tid > 0 and mapper.sizes[:2] == [3 * 4, 3 * 4 + 4]
    np.testing.assert_allclose(states.position[0], START, atol=1e-6)
    np.testing.assert_allclose(states.velocity[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(states.velocity[-1], 0.0, atol=1e-6)
    assert np.linalg.norm(states.velocity, axis=1).max() <= 0.5 * 1.01
    assert states.yaw[-1] - states.yaw[0] == pytest.approx(4 * np.pi, abs=1e-6)
    rec = planner.pi.history[0]
    assert not rec.fallback and rec.chosen == int(np.argmax(rec.totals))
    # The fake's information is spread * (x + 3) per view and modality; weights sum to 7.
    truth = [7.0 * np.maximum(c.views[:, 0, 3] + 3.0, 0.0).mean() for c in rec.candidates]
    np.testing.assert_allclose(rec.totals, truth, rtol=1e-5)
    assert sim.trajectories[1][0] > tid
    assert spin_until(ex, lambda: any(d["iteration"] == "2" for d in mapper.planner_diag), 3.0)
    d = mapper.planner_diag[-1]
    assert d["planner"] == "pi" and d["terminated"] == "false" and float(d["best_pi"]) > 0


def test_render_round_splits_into_requests_of_views_per_request(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    no_cost = {"information.distance_discount": 0.0, "information.distance_cost": 0.0}
    planner, helper, ex = _setup(ros_ctx, views_per_request=5, **no_cost)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper)
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 20.0)
    assert mapper.sizes[:3] == [5, 5, 2]  # 12 candidate views in requests of at most 5
    rec = planner.pi.history[0]
    truth = [7.0 * np.maximum(c.views[:, 0, 3] + 3.0, 0.0).mean() for c in rec.candidates]
    np.testing.assert_allclose(rec.totals, truth, rtol=1e-5)


@pytest.mark.slow
def test_missing_trajectory_status_times_out_and_plans_again(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    fast = {"timing.cruise_speed": 3.0, "timing.acceleration": 6.0, "timing.deceleration": 6.0,
            "timing.yaw_rate": 6.0, "timing.yaw_acceleration": 30.0, "status_timeout_s": 0.3}
    planner, helper, ex = _setup(ros_ctx, **fast)
    sim = FakeSim(helper, auto_succeed=False)  # the vehicle never reports the trajectory
    FakeMapper(helper)
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 15.0)
    first = planner.pi.history[0]
    duration = first.trajectory.duration
    assert duration < 6.0
    # After the trajectory's duration plus the timeout it counts as aborted: goal avoided,
    # a new plan published, the timeout counted on /diagnostics.
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, duration + 10.0)
    assert planner.status_timeouts >= 1
    assert planner.pi.guard.blocked(first.chosen_candidate.goal[None, :2]).tolist() == [True]


def test_render_timeout_retries_then_falls_back(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, render_timeout_s=0.3, render_retries=1)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper, reply=False)
    assert spin_until(ex, lambda: len(sim.trajectories) > 0, 15.0)
    assert len(mapper.requests) == 2  # first try + one retry, then fallback
    rec = planner.pi.history[0]
    assert rec.fallback and "random" in rec.warning
    assert planner.fallbacks == 1


def test_terminates_and_stops_publishing(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    low = {"information.patience": 2, "information.threshold": 0.15}
    planner, helper, ex = _setup(ros_ctx, **low)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper, spread=0.0)  # identical members: zero information
    assert spin_until(ex, lambda: planner.terminated, 20.0)
    assert spin_until(ex, lambda: any(d["terminated"] == "true" for d in mapper.planner_diag), 3.0)
    n = len(sim.trajectories)
    assert n == 1  # iteration 1 low (flown), iteration 2 low -> terminated, not published
    spin_until(ex, lambda: False, 0.5)
    assert len(sim.trajectories) == n
    assert mapper.planner_diag[-1]["low_count"] == "2"


def test_frontier_mode_plans_from_depth_images(ros_ctx):
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image

    from ap_msgs_py import topics
    from ap_msgs_py.camera import CameraModel, model_to_camera_info
    from ap_msgs_py.geometry import matrix_to_pose_stamped
    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.runtime import qos, spin_until
    from ap_planner.planner import camera_poses

    planner, helper, ex = _setup(ros_ctx, planner="frontier", **{"baseline.max_range": 2.5})
    info_pub = helper.create_publisher(CameraInfo, topics.CAMERA_INFO, qos("latched"))
    depth_pub = helper.create_publisher(Image, topics.DEPTH, qos("sensor"))
    pose_pub = helper.create_publisher(PoseStamped, topics.CAMERA_POSE, qos("sensor"))
    model = CameraModel.from_hfov(32, 24, np.pi / 2)
    info_pub.publish(model_to_camera_info(model, 0, "camera"))
    mapper = FakeMapper(helper)
    spin_until(ex, lambda: planner.camera is not None and planner.baseline is not None, 5.0)
    # An initial spin: 8 views, nothing hit within range (free up to 2.5 m).
    for k in range(8):
        stamp = 1_000 + k
        T = camera_poses(START[None], [k * np.pi / 4])[0]
        depth_pub.publish(array_to_image(np.full((24, 32), np.inf, np.float32), "32FC1", stamp))
        pose_pub.publish(matrix_to_pose_stamped(T, stamp, "map"))
    assert spin_until(ex, lambda: planner.baseline.observed.frames >= 8, 5.0)
    sim = FakeSim(helper)
    assert spin_until(ex, lambda: len(sim.trajectories) > 0, 15.0)
    _, states = sim.trajectories[0]
    goal = states.position[-1]
    assert 1.5 < np.linalg.norm(goal[:2] - START[:2]) < 2.6  # at the edge of the seen disc
    assert mapper.requests == []  # no rendering in the baselines


@pytest.mark.slow
def test_python_m_ap_planner_rejects_bad_parameter(ros_env, tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("ap_planner:\n  ros__parameters:\n    planner: nope\n")
    proc = subprocess.run(
        [sys.executable, "-m", "ap_planner", "--ros-args", "--params-file", str(params)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 1 and "planner must be one of" in proc.stderr


@pytest.mark.slow
def test_python_m_ap_planner_exits_cleanly_on_sigint(ros_env):
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "ap_planner", "--ros-args", "-p", "planner:=frequency"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20
        line = ""
        while time.monotonic() < deadline and "ap_planner ready" not in line:
            line = proc.stderr.readline()
        assert "planner=frequency" in line
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
def test_first_iteration_waits_for_initial_steps_and_reports_timing(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=10, initial_train_steps=500)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper)
    mapper.steps = 100  # enough for later iterations, not for the first one
    assert not spin_until(ex, lambda: len(sim.trajectories) > 0, 1.5)
    mapper.steps = 600
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 20.0)
    mapper.steps = 20  # later iterations only need wait_train_steps
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, 20.0)
    assert spin_until(ex, lambda: any(d["iteration"] == "2" for d in mapper.planner_diag), 3.0)
    d = next(d for d in mapper.planner_diag if d["iteration"] == "1")
    # The first plan waited (most of the 1.5 s above) for the initial training steps.
    assert float(d["train_wait_s"]) >= 0.8
    assert float(d["plan_s"]) > 0 and float(d["render_s"]) >= 0


def test_planner_that_joins_late_still_sees_the_initial_spin_succeeded(ros_ctx):
    from rclpy.node import Node

    from ap_msgs_py.runtime import parameters_from_dict, spin_until
    from ap_planner.node import PlannerNode

    context, executor = ros_ctx
    helper = Node("fakes_early", context=context)
    executor.add_node(helper)
    sim = FakeSim(helper, repeat_initial=False)
    mapper = FakeMapper(helper)
    spin_until(executor, lambda: False, 1.0)  # the spin "succeeded" before the planner exists
    params = {"sampling.n_candidates": 2, "sampling.n_views": 3, "tick_period_s": 0.05, "seed": 2}
    planner = PlannerNode(context=context, parameter_overrides=parameters_from_dict(params))
    executor.add_node(planner)
    assert spin_until(executor, lambda: len(sim.trajectories) >= 1, 20.0)
    assert mapper.requests


def test_per_modality_figures_take_column_maxima_and_ignore_unscored_candidates():
    from ap_planner.node import _per_modality

    nan = float("nan")
    scores = np.array([[0.1, 0.5, nan, 0.02], [0.3, 0.2, nan, 0.07], [nan] * 4])
    f = _per_modality("max", scores)
    assert f["max_rgb"] == pytest.approx(0.3) and f["max_depth"] == pytest.approx(0.5)
    assert f["max_occupancy"] == pytest.approx(0.07) and np.isnan(f["max_semantic"])
    assert _per_modality("ref", np.array([1.0, 2.0, 3.0, 4.0]))["ref_semantic"] == 3.0
    assert all(np.isnan(v) for v in _per_modality("ref", None).values())
    assert all(np.isnan(v) for v in _per_modality("ref", np.zeros(3)).values())


def test_wait_counts_flight_counts_the_steps_trained_during_the_flight(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, wait_counts_flight=True)
    sim = FakeSim(helper, auto_succeed=False)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total = 100, 100
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 20.0)
    # No step since the last frame, but 60 during the flight: enough with the option.
    mapper.steps = 0
    spin_until(ex, lambda: planner._steps_published == 100, 2.0)
    mapper.total = 160
    spin_until(ex, lambda: planner.mapper_total_steps == 160, 2.0)
    sim.succeed(sim.trajectories[0][0])
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, 20.0)
    assert spin_until(ex, lambda: any(d["iteration"] == "2" for d in mapper.planner_diag), 3.0)
    d = next(d for d in mapper.planner_diag if d["iteration"] == "2")
    assert float(d["flight_steps"]) == 60 and float(d["wait_steps"]) == 0
    # 30 steps in the next flight are not enough: it waits until 50 are reached.
    spin_until(ex, lambda: planner._steps_published == 160, 2.0)
    mapper.total = 190
    spin_until(ex, lambda: planner.mapper_total_steps == 190, 2.0)
    sim.succeed(sim.trajectories[1][0])
    assert not spin_until(ex, lambda: len(sim.trajectories) >= 3, 1.5)
    mapper.total = 215
    assert spin_until(ex, lambda: len(sim.trajectories) >= 3, 20.0)


def test_wait_counts_flight_falls_back_when_the_mapper_total_went_back(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, wait_counts_flight=True)
    sim = FakeSim(helper, auto_succeed=False)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total = 100, 500
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 20.0)
    spin_until(ex, lambda: planner._steps_published == 500, 2.0)
    # A restarted mapper reports fewer steps in all than when the trajectory was sent: the
    # count from the trajectory's start is meaningless, the steps since its last frame decide.
    mapper.steps, mapper.total = 10, 20
    spin_until(ex, lambda: planner.mapper_total_steps == 20, 2.0)
    sim.succeed(sim.trajectories[0][0])
    assert not spin_until(ex, lambda: len(sim.trajectories) >= 2, 1.5)
    mapper.steps = 60
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, 20.0)


def test_a_wait_without_progress_warns_then_ends_the_exploration_as_stalled(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, wait_stall_s=0.4,
                                 wait_stall_limit=3)
    FakeSim(helper)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total = 10, 10  # a mapper that trained a little, then stopped
    assert spin_until(ex, lambda: planner.stalls >= 1 and not planner.terminated, 5.0)
    assert "mapper's training (10 of 50 steps" in planner._waiting_for()
    assert spin_until(ex, lambda: any(int(d["stall_warnings"]) >= 1
                                      for d in mapper.planner_diag), 3.0)
    # Progress (a new step count) resets the count of warnings in a row.
    mapper.steps, mapper.total = 20, 20
    assert spin_until(ex, lambda: planner._stall[2] == 0, 3.0)
    assert not planner.terminated
    assert spin_until(ex, lambda: planner.terminated, 5.0)
    assert planner.stop_reason == "stalled" and planner.state == "terminated"
    assert planner.stalls >= 4  # 1+ before the progress, 3 in a row after it
    assert spin_until(ex, lambda: any(d["stop_reason"] == "stalled"
                                      for d in mapper.planner_diag), 3.0)


def test_a_mapper_without_frames_gets_the_spin_again_a_bounded_number_of_times(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, respin_after_s=0.3,
                                 max_respins=2, wait_stall_s=30.0)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total, mapper.frames = 0, 0, 0  # up, but every frame was lost
    assert spin_until(ex, lambda: len(sim.trajectories) >= 2, 10.0)
    assert not spin_until(ex, lambda: len(sim.trajectories) > 2, 1.5)  # at most max_respins
    assert planner.respins == 2 and planner.iteration == 0
    for _, states in sim.trajectories:  # spins in place from where the body is
        np.testing.assert_allclose(states.position, np.broadcast_to(START, states.position.shape),
                                   atol=1e-6)
        assert states.yaw[-1] - states.yaw[0] > np.pi
    assert spin_until(ex, lambda: any(d.get("respins") == "2" for d in mapper.planner_diag), 3.0)
    # Frames arrive and the mapper trains: the planner plans its first iteration.
    mapper.steps, mapper.total, mapper.frames = 100, 100, 16
    assert spin_until(ex, lambda: planner.iteration >= 1, 20.0)
    assert planner.respins == 2


def test_an_aborted_respin_is_not_remembered_as_a_failed_goal(ros_ctx):
    from ap_msgs_py.runtime import spin_until
    from ap_msgs_py.status import STATUS_ABORTED, make_goal_status

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, respin_after_s=0.3,
                                 max_respins=1, wait_stall_s=30.0)
    sim = FakeSim(helper, auto_succeed=False)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total, mapper.frames = 0, 0, 0
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 10.0)
    tid = sim.trajectories[0][0]
    sim.status_pub.publish(make_goal_status(tid, STATUS_ABORTED))
    assert spin_until(ex, lambda: planner.sim_done, 3.0)
    assert planner.respins == 1 and planner.aborted == 0
    assert len(planner.pi.guard.memory.goals) == 0


def test_a_mapper_with_frames_is_not_given_the_spin_again(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_train_steps=50, respin_after_s=0.2)
    sim = FakeSim(helper)
    mapper = FakeMapper(helper)
    mapper.steps, mapper.total, mapper.frames = 10, 10, 16  # frames, still training
    assert not spin_until(ex, lambda: len(sim.trajectories) > 0, 1.5)
    assert planner.respins == 0


def test_a_flight_is_not_a_stall(ros_ctx):
    from ap_msgs_py.runtime import spin_until

    planner, helper, ex = _setup(ros_ctx, wait_stall_s=0.2, wait_stall_limit=1)
    sim = FakeSim(helper, auto_succeed=False)
    mapper = FakeMapper(helper)
    assert spin_until(ex, lambda: len(sim.trajectories) >= 1, 20.0)
    mapper.total = 5  # the mapper's count stands still during the flight
    assert not spin_until(ex, lambda: planner.terminated, 1.5)
    assert planner._waiting_for() == "" and planner.stalls == 0
