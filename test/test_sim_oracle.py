"""The oracle tour: the physical-limit reference of the exploration benchmark."""

import math

import numpy as np
import pytest

from ap_sim.errors import SimError
from ap_sim.loaders import load_scene
from ap_sim.oracle import OracleConfig, oracle_tour, panorama_objects

SMALL = OracleConfig(width=40, height=30, min_pixels=2, spacing=1.0)


@pytest.fixture(scope="module")
def scene():
    return load_scene("0")


def test_tour_is_monotone_free_and_covers_what_is_visible(scene):
    tour = oracle_tour(scene, SMALL)
    assert tour.distance_m[0] == 0.0 and np.all(np.diff(tour.distance_m) > 0)
    assert np.all(np.diff(tour.seen) > 0)  # every stop sees something new
    assert tour.seen[-1] == tour.objects_visible <= tour.objects_total
    assert tour.objects_visible >= 0.8 * tour.objects_total
    # Every panorama but the spawn lies at the clearance from every surface.
    d = scene.distance.distance(tour.positions[1:])
    assert np.all(d > SMALL.clearance - SMALL.resolution)
    d80 = tour.distance_to(0.8)
    assert 0.0 < d80 <= tour.distance_m[-1]
    assert tour.distance_to(0.0) == 0.0
    if tour.objects_visible < tour.objects_total:
        assert math.isinf(tour.distance_to(1.0))


def test_panoramas_see_what_is_in_range(scene):
    spawn = oracle_tour(scene, SMALL).positions[0]
    near = panorama_objects(scene, spawn[None], SMALL)[0]
    blind = panorama_objects(scene, spawn[None], OracleConfig(
        width=40, height=30, min_pixels=2, max_range=0.05))[0]
    assert len(near) > 0 and len(blind) == 0
    with pytest.raises(SimError, match="clearance"):
        OracleConfig(clearance=0.0)
