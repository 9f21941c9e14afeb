"""ap_sim flight: poses along trajectories, attitude, collisions, validation, spin."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ap_msgs_py.trajectory import SampledStates
from ap_sim.errors import SimError
from ap_sim.flight import (
    FlightConfig,
    flat_attitude,
    plan_flight,
    spin_states,
    validate_states,
)
from ap_sim.generator import generate_apartment


@pytest.fixture(scope="module")
def scene():
    return generate_apartment(0)


def _room(scene, name):
    return next(r for r in scene.rooms if r.name == name)


def _line(p0, p1, duration, n=11, yaw0=0.0, yaw1=0.0):
    t = np.linspace(0.0, duration, n)
    s = t / duration
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    pos = p0 + s[:, None] * (p1 - p0)
    vel = np.tile((p1 - p0) / duration, (n, 1))
    yaw = yaw0 + s * (yaw1 - yaw0)
    return SampledStates(t=t, position=pos, velocity=vel, acceleration=np.zeros((n, 3)),
                         yaw=yaw, yaw_rate=np.full(n, (yaw1 - yaw0) / duration))


def test_poses_follow_the_trajectory(scene):
    hall = _room(scene, "hallway")
    y = hall.box[:, 1].mean()
    p0, p1 = np.array([2.0, y, 1.5]), np.array([4.0, y, 1.5])
    states = _line(p0, p1, 4.0, n=9, yaw0=0.0, yaw1=0.8)
    plan = plan_flight(states, scene, FlightConfig(camera_rate_hz=5.0))
    assert not plan.collided
    np.testing.assert_allclose(plan.t, np.arange(21) * 0.2, atol=1e-9)
    expected = p0 + (plan.t / 4.0)[:, None] * (p1 - p0)
    np.testing.assert_allclose(plan.position, expected, atol=1e-9)
    np.testing.assert_allclose(plan.yaw, 0.2 * plan.t, atol=1e-9)
    np.testing.assert_allclose(plan.T_world_cam[:, :3, 3], expected, atol=1e-9)
    # Gimbal: optical axis (camera z) horizontal along the yaw; image y points down.
    axis = plan.T_world_cam[:, :3, 2]
    np.testing.assert_allclose(axis, np.stack([np.cos(plan.yaw), np.sin(plan.yaw),
                                               np.zeros_like(plan.yaw)], 1), atol=1e-12)
    np.testing.assert_allclose(plan.T_world_cam[:, :3, 1], [[0, 0, -1]] * len(plan), atol=1e-12)
    np.testing.assert_allclose(plan.distance[-1], 2.0, atol=1e-6)
    assert np.all(np.diff(plan.distance) > 0)
    np.testing.assert_allclose(plan.angular_velocity[:, 2], 0.2, atol=1e-6)


def test_hermite_interpolation_between_sparse_samples(scene):
    # A cubic path sampled at 3 points is reproduced exactly between them.
    hall = _room(scene, "hallway")
    y = hall.box[:, 1].mean()
    t = np.array([0.0, 1.0, 2.0])

    def p(tt):
        return np.stack([2.0 + 0.3 * tt + 0.1 * tt**2 - 0.02 * tt**3,
                         np.full_like(tt, y), np.full_like(tt, 1.5)], -1)

    def v(tt):
        return np.stack([0.3 + 0.2 * tt - 0.06 * tt**2, 0 * tt, 0 * tt], -1)

    states = SampledStates(t=t, position=p(t), velocity=v(t), acceleration=np.zeros((3, 3)),
                           yaw=np.zeros(3), yaw_rate=np.zeros(3))
    plan = plan_flight(states, scene, FlightConfig(camera_rate_hz=10.0))
    np.testing.assert_allclose(plan.position, p(plan.t), atol=1e-12)


def test_flatness_attitude_tilts_with_acceleration():
    R = flat_attitude([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [0.0, np.pi / 2])
    z = np.array([1.0, 0.0, 9.81]) / np.hypot(1.0, 9.81)
    np.testing.assert_allclose(R[0][:, 2], z, atol=1e-12)
    np.testing.assert_allclose(R[1], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    for r in R:
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)


def test_rigid_camera_pitches_with_the_body(scene):
    hall = _room(scene, "hallway")
    y = hall.box[:, 1].mean()
    n = 5
    states = SampledStates(
        t=np.linspace(0, 1, n), position=np.tile([3.0, y, 1.5], (n, 1)),
        velocity=np.zeros((n, 3)), acceleration=np.tile([2.0, 0.0, 0.0], (n, 1)),
        yaw=np.zeros(n), yaw_rate=np.zeros(n),
    )
    rigid = plan_flight(states, scene, FlightConfig(gimbal=False))
    level = plan_flight(states, scene, FlightConfig(gimbal=True))
    # Accelerating forward pitches the nose (and a rigid camera) down.
    assert rigid.T_world_cam[0, 2, 2] < -0.1
    assert level.T_world_cam[0, 2, 2] == pytest.approx(0.0, abs=1e-12)


def test_trajectory_through_a_wall_aborts_at_the_wall(scene):
    living = _room(scene, "living_room")
    fs = scene.free_space(1.5, 0.05, 0.21)
    # A column of the living room free from its middle up to the north (exterior) wall.
    lo = fs.world_to_cell(living.box[0, :2])
    hi = fs.world_to_cell(living.box[1, :2])
    mid_row = (lo[0] + hi[0]) // 2
    wall_row = max(np.flatnonzero(fs.free[:, lo[1] + 5 : hi[1] - 5].any(axis=1)))
    cols = [c for c in range(lo[1] + 5, hi[1] - 5) if fs.free[mid_row : wall_row + 1, c].all()]
    assert cols, "no clear column to fly into the wall"
    x = fs.origin[0] + (cols[len(cols) // 2] + 0.5) * fs.resolution
    start = np.array([x, fs.origin[1] + (mid_row + 0.5) * fs.resolution, 1.5])
    wall_face = scene.bounds[1, 1] - 0.1
    end = np.array([x, scene.bounds[1, 1] - 0.02, 1.5])
    cfg = FlightConfig(camera_rate_hz=10.0, collision_radius=0.2)
    plan = plan_flight(_line(start, end, 4.0), scene, cfg)
    assert plan.collided
    assert plan.collision_t < 4.0
    last = plan.position[-1]
    d_last = scene.distance.distance(last[None])[0]
    assert d_last > cfg.collision_radius
    assert d_last < cfg.collision_radius + 0.025  # stopped within ~2 cm of contact
    assert np.all(scene.distance.distance(plan.position) > cfg.collision_radius)
    assert wall_face - 0.2 - 0.025 < last[1] < wall_face - 0.2
    assert end[1] - start[1] > 1.5
    np.testing.assert_allclose(plan.velocity[-1], 0.0)
    assert plan.distance[-1] == pytest.approx(last[1] - start[1], abs=1e-6)


def test_validation_rejects_bad_trajectories(scene):
    good = dict(t=np.array([0.0, 1.0]), position=np.array([[3, 5, 1.5], [3.2, 5, 1.5]]),
                velocity=np.zeros((2, 3)), acceleration=np.zeros((2, 3)), yaw=np.zeros(2),
                yaw_rate=np.zeros(2))
    validate_states(SimpleNamespace(**good), scene.bounds)
    cases = {
        "empty": dict(good, t=np.zeros(0), position=np.zeros((0, 3)), velocity=np.zeros((0, 3)),
                      acceleration=np.zeros((0, 3)), yaw=np.zeros(0), yaw_rate=np.zeros(0)),
        "increase strictly": dict(good, t=np.array([0.0, 0.0])),
        "not finite": dict(good, position=np.array([[3, 5, 1.5], [np.nan, 5, 1.5]])),
        "outside the scene bounds": dict(good, position=np.array([[3, 5, 1.5], [3, 50, 1.5]])),
        "shape": dict(good, yaw=np.zeros(3)),
    }
    for match, fields in cases.items():
        with pytest.raises(SimError, match=match):
            plan_flight(SimpleNamespace(**fields), scene)
    with pytest.raises(SimError, match="fields"):
        plan_flight(SimpleNamespace(t=[0.0]), scene)
    with pytest.raises(SimError, match="starts"):
        plan_flight(SimpleNamespace(**good), scene, start_position=[1.0, 1.0, 1.5])


def test_spin_in_place_is_a_full_turn(scene):
    hall = _room(scene, "hallway")
    p = np.array([*hall.box[:, :2].mean(axis=0), 1.5])
    states = spin_states(p, 0.5, 6.0)
    plan = plan_flight(states, scene, FlightConfig(camera_rate_hz=5.0))
    assert len(plan) == 31 and not plan.collided
    np.testing.assert_allclose(plan.position, np.tile(p, (31, 1)), atol=1e-12)
    assert plan.yaw[0] == pytest.approx(0.5) and plan.yaw[-1] == pytest.approx(0.5 + 2 * np.pi)
    assert np.all(np.diff(plan.yaw) > 0)
    assert plan.distance[-1] == pytest.approx(0.0)
    with pytest.raises(SimError):
        spin_states(p, 0.0, 0.0)


def test_flight_config_validation():
    with pytest.raises(SimError, match="collision_radius"):
        FlightConfig(collision_radius=0.0)
    with pytest.raises(SimError, match="camera_rate_hz"):
        FlightConfig(camera_rate_hz=-1.0)
