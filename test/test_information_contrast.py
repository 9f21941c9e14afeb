"""The contrast the predictive information promises: unknown space scores above seen space.

A tiny mapper is trained on the frames of one room of `synthetic.two_rooms()` (a turn near
its centre that never faces the doorway straight on, then a batch of views of one corner).
A view through the doorway into the unobserved room must then score well above a view of the
corner the last batch observed: in the planner's weighted total (1/1/3/2) and in the
occupancy term. With `FORMAT_1_SETTINGS` (the design before) both members extrapolate the
same fog into the unobserved room and the contrast is gone (docs/design-notes.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ap_mapper.config import FORMAT_1_SETTINGS, MapperConfig
from ap_mapper.information import (
    MODALITIES,
    PixelEntropies,
    floor_pixels,
    information_floors,
    observed_view_poses,
    render_information,
)
from ap_mapper.keyframes import KeyframeStore
from ap_mapper.synthetic import intrinsics, look_pose, spin_poses, two_rooms
from ap_mapper.trainer import Trainer

torch.set_num_threads(2)
ROOMS = two_rooms()
W, H = 32, 24
K = intrinsics(W, H, 90.0)
WEIGHTS = {"rgb": 1.0, "depth": 1.0, "semantic": 3.0, "occupancy": 2.0}
SPIN_STEPS, LAST_STEPS = 150, 60
DOOR = look_pose([1.3, 0.0, 1.2], 0.0)
"""Through the doorway (x = 2) into room B, which no training frame has seen."""
LAST_BATCH = [look_pose([-1.0, 0.9, 1.2], np.pi + 0.3 * i) for i in range(4)]
"""The last batch: views of room A's far corner."""
SEEN = LAST_BATCH[1]
"""A view the quadrotor has just flown: of surfaces the last batch observed."""


def contrast_config(**kw) -> MapperConfig:
    base = dict(
        bounds_min=(-2.2, -2.2, -0.2), bounds_max=(6.2, 2.2, 2.7),
        num_classes=ROOMS.num_classes, train_width=W, train_height=H, train_rays=512,
        train_samples=16, render_samples=16, hash_log2_table=14, hash_cell_size=0.15,
        density_hidden=32, head_hidden=16, occ_warmup_steps=32, occ_update_every=8,
        max_keyframes=40, device="cpu", view_batch=8, min_step=0.05, seed=0,
    )
    base.update(kw)
    return MapperConfig(**base)


def trained(cfg: MapperConfig) -> Trainer:
    """A trainer after the spin and the last batch."""
    K2 = intrinsics(2 * W, 2 * H, 90.0)
    tr = Trainer(cfg)
    for T in spin_poses([-0.2, 0.0, 1.2], 8, offset=np.pi / 8):
        tr.add_frame(ROOMS.render(2 * W, 2 * H, K2, T))
    tr.train(SPIN_STEPS)
    for T in LAST_BATCH:
        tr.add_frame(ROOMS.render(2 * W, 2 * H, K2, T))
    tr.train(LAST_STEPS)
    return tr


def scores(cfg: MapperConfig, tr: Trainer | None = None, floors=None) -> dict[str, np.ndarray]:
    """Information of (DOOR, SEEN) per modality and weighted, after the two batches."""
    tr = tr if tr is not None else trained(cfg)
    info = render_information(tr, np.stack([DOOR, SEEN]), W, H, K, floors=floors)
    out = {m: info.information(m) for m in MODALITIES}
    out["total"] = sum(WEIGHTS[m] * out[m] for m in MODALITIES)
    return out


@pytest.fixture(scope="module")
def new_scores():
    return scores(contrast_config())


@pytest.mark.slow
def test_doorway_into_unobserved_room_scores_above_a_view_just_flown(new_scores):
    # Measured (seeds 0-3, 5; bf16 and fp32): total 2.0-2.5 vs 0.6-0.9 nats (ratio 2.35-3.5),
    # occupancy 0.26-0.28 vs 0.003-0.008. The design before: ratio 1.7-2.9 (colour), and
    # occupancy 0.014-0.017 vs 0.003-0.008 (seed 0: 1.84 and 0.015, failing both asserts).
    s = new_scores
    door, seen = s["total"][0], s["total"][1]
    assert door > 2.0 * seen, {m: v.round(3).tolist() for m, v in s.items()}
    occ_door, occ_seen = s["occupancy"][0], s["occupancy"][1]
    # Members apart in unknown space: a good part of ln 2 per pixel through the doorway;
    # a flown view's rays end on observed surfaces the members agree on.
    assert occ_door > 0.15, occ_door
    assert occ_door > 10.0 * occ_seen, (occ_door, occ_seen)


def test_format_1_settings_are_the_old_design():
    cfg = dataclasses.replace(contrast_config(), **FORMAT_1_SETTINGS)
    assert (cfg.unknown_space, cfg.render_background, cfg.member_hash, cfg.bootstrap) == (
        "grid", False, "shared", "redraw"
    )


@pytest.mark.slow
def test_a_floor_per_pixel_from_trained_views_widens_the_contrast():
    tr = trained(contrast_config(pixel_floor_quantile=0.8))
    poses = observed_view_poses(tr, tr.cfg.floor_views)
    assert len(poses) == 12  # every keyframe: fewer than floor_views
    floors = information_floors(tr, W, H, K)
    assert floors.shape == (4,) and bool(torch.all(floors >= 0)) and floors.sum() > 0
    plain, floored = scores(tr.cfg, tr), scores(tr.cfg, tr, floors)
    for m in (*MODALITIES, "total"):  # a floor only ever takes information away
        assert np.all(floored[m] <= plain[m] + 1e-6), m
    # What the members show on views they were trained on no longer counts: the view just
    # flown loses most of its information, the doorway keeps most of its own.
    assert floored["total"][1] < 0.5 * plain["total"][1], (plain, floored)
    ratio = floored["total"][0] / max(floored["total"][1], 1e-9)
    assert ratio > 1.5 * plain["total"][0] / plain["total"][1], (plain, floored)
    # No observed view, or no trainer's keyframes to take them from: no floor.
    assert information_floors(tr, W, H, K, poses=np.zeros((0, 4, 4))) is None
    assert observed_view_poses(tr.ensemble, 4) is None


def test_floor_pixels_keeps_only_the_information_above_the_floor():
    marg = torch.tensor([[1.0, 2.0, 0.5]])
    cond = torch.tensor([[0.5, 0.5, 0.5]])  # information 0.5, 1.5, 0.0
    maps = PixelEntropies(marg, cond, marg, cond, marg, cond, marg, cond)
    out = floor_pixels(maps, torch.tensor([1.0, 0.0, 0.25, 2.0]))
    np.testing.assert_allclose(out.information("rgb"), [[0.0, 0.5, 0.0]])
    np.testing.assert_allclose(out.information("depth"), [[0.5, 1.5, 0.0]])  # floor 0: as is
    np.testing.assert_allclose(out.information("semantic"), [[0.25, 1.25, 0.0]])
    np.testing.assert_allclose(out.information("occupancy"), [[0.0, 0.0, 0.0]])
    assert torch.equal(out.rgb_marginal, marg)  # the mixture's entropy is unchanged
    assert floor_pixels(maps, None) is maps


def test_keyframe_spread_poses_are_evenly_spread_in_arrival_order():
    store = KeyframeStore(5, 4, 3, 3, n_members=2)
    assert store.spread_poses(3).shape == (0, 4, 4)
    from ap_mapper.keyframes import Frame

    for i in range(7):  # capacity 5: slots are reused, arrival order is not slot order
        T = np.eye(4)
        T[0, 3] = float(i)
        store.add(Frame(np.zeros((3, 4, 3), np.uint8), np.ones((3, 4), np.float32),
                        np.zeros((3, 4), np.uint16), np.eye(3), T))
    xs = sorted(store.poses[:5, 0, 3].tolist())
    got = store.spread_poses(3)[:, 0, 3].tolist()
    assert got == [xs[0], xs[2], xs[4]]
    assert len(store.spread_poses(50)) == 5


def test_pixel_floor_settings_are_checked():
    with pytest.raises(Exception, match="pixel_floor_quantile"):
        contrast_config(pixel_floor_quantile=1.0)
    with pytest.raises(Exception, match="floor_views"):
        contrast_config(floor_views=0)
