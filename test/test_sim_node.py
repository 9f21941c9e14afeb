"""ap_sim node in-process: initial spin, a flown trajectory, a rejected one."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def _setup(ros_ctx, **params):
    from action_msgs.msg import GoalStatus
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import CameraInfo, Image
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from visualization_msgs.msg import MarkerArray

    from ap_msgs_py import topics
    from ap_msgs_py.runtime import parameters_from_dict, qos
    from ap_sim.node import SimNode

    context, executor = ros_ctx
    probe = Node("probe", context=context)
    got: dict[str, list] = {k: [] for k in ("color", "depth", "semantic", "pose", "info",
                                             "status", "odom", "gt", "diag")}
    subs = [
        (Image, topics.COLOR, "color", "sensor"), (Image, topics.DEPTH, "depth", "sensor"),
        (Image, topics.SEMANTIC, "semantic", "sensor"),
        (PoseStamped, topics.CAMERA_POSE, "pose", "sensor"),
        (CameraInfo, topics.CAMERA_INFO, "info", "latched"),
        (GoalStatus, topics.TRAJECTORY_STATUS, "status", "reliable"),
        (Odometry, topics.ODOMETRY, "odom", "sensor"),
        (MarkerArray, topics.GT_OBJECTS, "gt", "latched"),
        (DiagnosticArray, topics.DIAGNOSTICS, "diag", "reliable"),
    ]
    for cls, name, key, kind in subs:
        probe.create_subscription(cls, name, lambda m, k=key: got[k].append(m),
                                  qos(kind, depth=200 if kind != "latched" else None))
    pub = probe.create_publisher(MultiDOFJointTrajectory, topics.TRAJECTORY, qos("reliable"))
    defaults = dict(scene="0", width=32, height=24, camera_rate_hz=10.0, time_scale=4.0,
                    spin_duration_s=1.0, wait_for_subscribers_s=3.0, diagnostics_period_s=0.2,
                    wait_for_node="")
    defaults.update(params)
    sim = SimNode(context=context, parameter_overrides=parameters_from_dict(defaults))
    executor.add_node(probe)
    executor.add_node(sim)
    return sim, probe, pub, got


def _statuses(got):
    from ap_msgs_py.status import goal_status_to_id

    return [tuple(goal_status_to_id(m)) for m in got["status"]]


def _frames_by_stamp(got):
    from ap_msgs_py.runtime import stamp_to_ns

    keys = ("color", "depth", "semantic", "pose")
    by = {k: {stamp_to_ns(m.header.stamp): m for m in got[k]} for k in keys}
    return by


def test_spin_then_trajectory_gives_synchronized_frames(ros_ctx):
    from ap_msgs_py.geometry import odometry_to_state, pose_stamped_to_matrix
    from ap_msgs_py.image import image_to_array
    from ap_msgs_py.runtime import spin_until
    from ap_msgs_py.status import STATUS_EXECUTING, STATUS_SUCCEEDED
    from ap_msgs_py.trajectory import SampledStates, states_to_trajectory

    _, executor = ros_ctx
    sim, probe, pub, got = _setup(ros_ctx)
    assert spin_until(executor, lambda: (0, STATUS_SUCCEEDED) in _statuses(got), 20.0)
    assert _statuses(got)[0] == (0, STATUS_EXECUTING)
    assert spin_until(executor, lambda: len(got["pose"]) == 11 and len(got["color"]) == 11, 5.0)
    assert got["gt"] and len(got["gt"][-1].markers) >= 50
    # Every observation stamp is shared by colour, depth, class and pose.
    by = _frames_by_stamp(got)
    stamps = set(by["color"])
    assert len(stamps) == 11
    assert all(set(by[k]) == stamps for k in by)
    img = image_to_array(by["color"][min(stamps)])
    assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    depth = image_to_array(by["depth"][min(stamps)])
    assert depth.dtype == np.float32 and np.all(np.isfinite(depth))
    sem = image_to_array(by["semantic"][min(stamps)])
    assert sem.dtype == np.uint16 and np.all(sem > 0)
    assert got["info"][-1].width == 32

    # Fly 0.3 m forward from where the body is.
    assert spin_until(executor, lambda: bool(got["odom"]), 5.0)
    p0 = odometry_to_state(got["odom"][-1]).position
    dirs = [np.array([np.cos(a), np.sin(a), 0.0]) for a in np.linspace(0, 2 * np.pi, 16)]
    clear = [d for d in dirs
             if np.all(sim.scene.distance.distance(p0 + np.outer(np.linspace(0, 0.4, 9), d))
                       > 0.25)]
    assert clear
    step = 0.3 * clear[0]
    n = 6
    t = np.linspace(0.0, 1.0, n)
    states = SampledStates(t=t, position=p0 + np.outer(t, step), velocity=np.tile(step, (n, 1)),
                           acceleration=np.zeros((n, 3)), yaw=np.zeros(n), yaw_rate=np.zeros(n))
    traj_stamp = 1_700_000_000_123_000_000
    got["pose"].clear()
    got["color"].clear()
    pub.publish(states_to_trajectory(states, traj_stamp))
    assert spin_until(executor, lambda: (traj_stamp, STATUS_SUCCEEDED) in _statuses(got), 20.0)
    assert (traj_stamp, STATUS_EXECUTING) in _statuses(got)
    assert spin_until(executor, lambda: len(got["pose"]) == 11 and len(got["color"]) == 11, 5.0)
    by = _frames_by_stamp(got)
    last = max(by["pose"])
    T = pose_stamped_to_matrix(by["pose"][last])
    np.testing.assert_allclose(T[:3, 3], p0 + step, atol=1e-6)
    assert spin_until(executor, lambda: sim.trajectories == 1 and sim.frames == 22, 2.0)
    assert sim.distance_flown == pytest.approx(0.3, abs=1e-6)


def test_malformed_trajectory_is_aborted_and_the_node_keeps_running(ros_ctx):
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from ap_msgs_py.diagnostics import diagnostics_to_figures
    from ap_msgs_py.geometry import odometry_to_state
    from ap_msgs_py.runtime import ns_to_stamp, spin_until
    from ap_msgs_py.status import STATUS_ABORTED, STATUS_SUCCEEDED
    from ap_msgs_py.trajectory import SampledStates, states_to_trajectory

    _, executor = ros_ctx
    sim, probe, pub, got = _setup(ros_ctx, spin_duration_s=0.3)
    assert spin_until(executor, lambda: (0, STATUS_SUCCEEDED) in _statuses(got), 20.0)
    # Non-monotonic times.
    bad = MultiDOFJointTrajectory(joint_names=["base_link"])
    bad.header.stamp = ns_to_stamp(5_000_000_000)
    for sec in (1, 0):
        pt = MultiDOFJointTrajectoryPoint(transforms=[Transform()],
                                          time_from_start=Duration(sec=sec))
        pt.transforms[0].rotation.w = 1.0
        bad.points.append(pt)
    pub.publish(bad)
    assert spin_until(executor, lambda: (5_000_000_000, STATUS_ABORTED) in _statuses(got), 5.0)
    # Empty, and one outside the scene.
    empty = MultiDOFJointTrajectory(joint_names=["base_link"])
    empty.header.stamp = ns_to_stamp(6_000_000_000)
    pub.publish(empty)
    assert spin_until(executor, lambda: (6_000_000_000, STATUS_ABORTED) in _statuses(got), 5.0)
    assert spin_until(executor, lambda: bool(got["odom"]), 5.0)
    p0 = odometry_to_state(got["odom"][-1]).position
    far = SampledStates(t=[0.0, 1.0], position=[p0, p0 + [0, 0, 50.0]], velocity=np.zeros((2, 3)),
                        acceleration=np.zeros((2, 3)), yaw=[0.0, 0.0], yaw_rate=[0.0, 0.0])
    pub.publish(states_to_trajectory(far, 7_000_000_000))
    assert spin_until(executor, lambda: (7_000_000_000, STATUS_ABORTED) in _statuses(got), 5.0)
    assert sim.rejected == 3
    # Still alive: a hover in place succeeds.
    hover = SampledStates(t=[0.0, 0.2], position=[p0, p0], velocity=np.zeros((2, 3)),
                          acceleration=np.zeros((2, 3)), yaw=[0.0, 0.0], yaw_rate=[0.0, 0.0])
    pub.publish(states_to_trajectory(hover, 8_000_000_000))
    assert spin_until(executor, lambda: (8_000_000_000, STATUS_SUCCEEDED) in _statuses(got), 5.0)

    def rejected_reported():
        figs = [diagnostics_to_figures(m).get("ap_sim", {}) for m in got["diag"]]
        return any(f.get("rejected") == "3" for f in figs)

    assert spin_until(executor, rejected_reported, 5.0)


def test_bad_scene_fails_with_a_clear_error(ros_ctx, tmp_path):
    from ap_msgs_py.environment import ConfigError
    from ap_msgs_py.runtime import parameters_from_dict
    from ap_sim.node import SimNode

    context, _ = ros_ctx
    with pytest.raises(ConfigError, match="does not exist"):
        SimNode(context=context,
                parameter_overrides=parameters_from_dict({"scene": str(tmp_path / "x.glb")}))
    with pytest.raises(ConfigError, match="width"):
        SimNode(context=context, parameter_overrides=parameters_from_dict({"width": 0}))


@pytest.mark.slow
def test_initial_spin_waits_for_the_named_subscriber(ros_ctx):
    import time

    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from ap_msgs_py import topics
    from ap_msgs_py.runtime import qos, spin_until
    from ap_msgs_py.status import STATUS_SUCCEEDED

    context, executor = ros_ctx
    # The probe subscribes to colour at once, but the sim waits for a node named "late_mapper".
    sim, probe, pub, got = _setup(ros_ctx, wait_for_node="late_mapper",
                                  wait_for_subscribers_s=30.0)
    assert not spin_until(executor, lambda: len(got["color"]) > 0, 1.5)
    late = Node("late_mapper", context=context)
    late_got: dict[str, list] = {"color": [], "depth": [], "semantic": [], "pose": []}
    for key, cls, name in (("color", Image, topics.COLOR), ("depth", Image, topics.DEPTH)):
        late.create_subscription(cls, name, lambda m, k=key: late_got[k].append(m),
                                 qos("sensor", depth=200))
    executor.add_node(late)
    # Colour and depth only: the sim waits for the node on all four observation topics.
    assert not spin_until(executor, lambda: len(got["color"]) > 0, 1.5)
    late.create_subscription(Image, topics.SEMANTIC,
                             lambda m: late_got["semantic"].append(m), qos("sensor", depth=200))
    late.create_subscription(PoseStamped, topics.CAMERA_POSE,
                             lambda m: late_got["pose"].append(m), qos("sensor", depth=200))
    # A transient-local reader can never match the volatile writer: it is not waited for.
    late.create_subscription(Image, topics.COLOR, lambda m: None, qos("latched"))
    t0 = time.monotonic()
    assert spin_until(executor, lambda: (0, STATUS_SUCCEEDED) in _statuses(got), 20.0)
    assert got["color"] and time.monotonic() - t0 < 15.0
    assert sim._compatible_readers(topics.COLOR) == 2  # the probe's and late_mapper's
    assert sim.pub_color.get_subscription_count() == 2
    # Its readers were matched before the first frame: it received every frame of the spin.
    assert spin_until(executor, lambda: all(len(late_got[k]) == len(got["color"])
                                            for k in late_got), 5.0)
    mine, probe_s = _frames_by_stamp(late_got), _frames_by_stamp(got)
    assert all(mine[k].keys() == probe_s[k].keys() for k in late_got)
