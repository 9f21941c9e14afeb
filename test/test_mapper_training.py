"""Training tests: a tiny ensemble fitted to synthetic views; checkpoint round trip; mesh."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ap_mapper.checkpoint import load_checkpoint, restore_checkpoint, save_checkpoint
from ap_mapper.config import MapperConfig
from ap_mapper.errors import MapperError
from ap_mapper.evaluation import evaluate
from ap_mapper.freespace import OCCUPIED, classify_voxels
from ap_mapper.information import render_information
from ap_mapper.synthetic import BoxRoom, intrinsics, look_pose, spin_poses
from ap_mapper.trainer import Trainer

torch.set_num_threads(2)
ROOM = BoxRoom()
W, H = 32, 24
K = intrinsics(W, H, 90.0)
STEPS = 400


def tiny_config(**kw) -> MapperConfig:
    base = dict(
        bounds_min=(-2.2, -2.2, -0.2), bounds_max=(2.2, 2.2, 2.7), num_classes=ROOM.num_classes,
        train_width=W, train_height=H, train_rays=512, train_samples=16, render_samples=16,
        hash_log2_table=14, hash_cell_size=0.15, density_hidden=32, head_hidden=16,
        occ_warmup_steps=32, occ_update_every=8, max_keyframes=20, device="cpu",
        view_batch=8, min_step=0.05,
    )
    base.update(kw)
    return MapperConfig(**base)


@pytest.fixture(scope="module")
def trained():
    trainer = Trainer(tiny_config())
    for T in spin_poses([0.0, 0.0, 1.2], 8):
        trainer.add_frame(ROOM.render(W * 2, H * 2, intrinsics(W * 2, H * 2, 90.0), T))
    held = look_pose([0.0, 0.0, 1.2], 2 * np.pi / 16)  # between two training yaws
    gt = ROOM.render(W, H, K, held)
    seen = spin_poses([0.0, 0.0, 1.2], 8)[:1]
    seen_gt = [ROOM.render(W, H, K, seen[0])]
    before = evaluate(trainer, held[None], [gt], K)
    seen_before = evaluate(trainer, seen, seen_gt, K)
    # 400 steps: at 250 this seed's held-back PSNR gain was 0.3-0.4 dB, on the assertion's
    # edge (float rounding of a refactor, or fp32 instead of bf16, flipped it); other seeds
    # gain 3-5 dB. At 400 it gains 2.2 dB.
    trainer.train(STEPS)
    after = evaluate(trainer, held[None], [gt], K)
    trainer.seen_scores = (seen_before, evaluate(trainer, seen, seen_gt, K))
    return trainer, held, gt, before, after


@pytest.mark.slow
def test_training_raises_psnr_on_held_back_view(trained):
    trainer, _, _, before, after = trained
    assert trainer.steps == STEPS
    assert after.psnr > before.psnr + 0.3, (before.psnr, after.psnr)
    assert after.depth_mse < 0.7 * before.depth_mse, (before.depth_mse, after.depth_mse)
    seen_before, seen_after = trainer.seen_scores  # classes are learned on a training view
    assert seen_after.semantic_ce < seen_before.semantic_ce
    assert seen_after.psnr > seen_before.psnr
    assert 0.0 <= after.rgb_coverage <= 1.0 and 0.0 <= after.depth_coverage <= 1.0
    assert after.rgb.shape == (1, H, W, 3) and after.rgb.dtype == np.uint8


@pytest.mark.slow
def test_grids_prune_and_free_space_follows_observations(trained):
    trainer, *_ = trained
    for grid in trainer.ensemble.grids:
        assert 0.0 < grid.binary.float().mean() < 1.0  # some empty space is skipped
    vox = classify_voxels([g.occupied() for g in trainer.ensemble.grids],
                          trainer.observed_mask(), trainer.cfg.bounds_min, trainer.cfg.voxel_size)
    obs = trainer.observed_mask().numpy()
    assert (vox.state[~obs] == -1).all()
    centre = np.floor((np.array([0.0, 0.0, 1.2]) - np.array(trainer.cfg.bounds_min)) / 0.2)
    assert vox.state[tuple(centre.astype(int))] == 0  # the camera's own voxel is free
    assert (vox.state == OCCUPIED).sum() > 0
    # The planner's map (what the node publishes): never free where nothing was observed,
    # the camera's voxel free, the walls the rays ended in obstacles.
    plan = trainer.planning_voxels()
    assert plan.state.shape == vox.state.shape and (plan.state[~obs] == -1).all()
    assert plan.state[tuple(centre.astype(int))] == 0
    hits = trainer.observed.hits.reshape(trainer.observed.shape).numpy()
    assert (plan.state[hits >= trainer.cfg.hit_occupied] == OCCUPIED).all()


@pytest.mark.slow
def test_render_information_shapes(trained):
    trainer, held, *_ = trained
    poses = np.stack([held, look_pose([0.5, 0.5, 1.0], 1.0), look_pose([0, 0, 1.2], 2.0)])
    info = render_information(trainer, poses, 16, 12, intrinsics(16, 12), keep_maps=True)
    assert info.rgb_marginal.shape == (3,)
    for mod in ("rgb", "depth", "semantic", "occupancy"):
        assert np.all(info.information(mod) >= -1e-9)
    assert info.maps.depth_marginal.shape == (3, 12, 16)


@pytest.mark.slow
def test_checkpoint_round_trip_gives_identical_renders(trained, tmp_path):
    trainer, held, gt, _, after = trained
    path = save_checkpoint(trainer, tmp_path / "ckpt.pt")
    fresh = load_checkpoint(path)
    assert fresh.steps == trainer.steps and len(fresh.keyframes) == len(trainer.keyframes)
    a = trainer.render_views(held[None], W, H, K)
    b = fresh.render_views(held[None], W, H, K)
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)
    assert np.array_equal(fresh.keyframes.boot_counts, trainer.keyframes.boot_counts)
    assert torch.equal(fresh.observed_mask(), trainer.observed_mask())
    fresh.step()  # optimiser state restored: training continues
    other = Trainer(tiny_config(density_hidden=48))
    with pytest.raises(MapperError, match="does not match"):
        restore_checkpoint(other, path)
    with pytest.raises(MapperError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.slow
def test_mesh_extraction(trained, tmp_path):
    from ap_mapper.mesh import extract_mesh, write_ply

    trainer, *_ = trained
    mesh = extract_mesh(trainer.ensemble, resolution=0.1, level=5.0)
    assert len(mesh.faces) > 100
    assert mesh.vertices.min() >= -2.3 and mesh.vertices.max() <= 2.8
    path = write_ply(mesh, tmp_path / "m.ply")
    import trimesh

    loaded = trimesh.load(path, process=False)
    assert len(loaded.faces) == len(mesh.faces)


@pytest.mark.slow
def test_checkpoint_of_format_1_loads_with_its_settings_or_is_refused(tmp_path):
    import dataclasses
    import warnings

    from ap_mapper.checkpoint import FORMAT
    from ap_mapper.config import FORMAT_1_SETTINGS

    old_cfg = tiny_config(**FORMAT_1_SETTINGS)
    old = Trainer(old_cfg)
    old.add_frame(ROOM.render(W, H, K, look_pose([0.0, 0.0, 1.2], 0.0)))
    old.train(2)
    path = save_checkpoint(old, tmp_path / "v2.pt")
    state = torch.load(path, weights_only=True)
    assert state["format"] == FORMAT == 2
    # What a format-1 file looks like: no format-2 fields in its config.
    state["format"] = 1
    for k in ("unknown_space", "render_background", "background_depth_var", "member_hash",
              "bootstrap", "unknown_closing"):
        state["config"].pop(k)
    v1 = tmp_path / "v1.pt"
    torch.save(state, v1)
    with pytest.warns(UserWarning, match="format 1"):
        loaded = load_checkpoint(v1)
    assert (loaded.cfg.member_hash, loaded.cfg.bootstrap) == ("shared", "redraw")
    pose = look_pose([0.3, 0.0, 1.2], 0.5)
    a = old.render_views(pose[None], W, H, K)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = load_checkpoint(v1, **{k: getattr(old_cfg, k)
                                   for k in ("unknown_space", "render_background")})
    for x, y in zip(a, b.render_views(pose[None], W, H, K), strict=True):
        assert torch.equal(x, y)
    # A trainer with independent hash designs cannot take its tensors (same shapes, other
    # meaning); neither can it take a format-2 checkpoint trained with a shared design.
    independent = Trainer(tiny_config(member_hash="independent"))
    with pytest.raises(MapperError, match="format 1.*member_hash='shared'"):
        restore_checkpoint(independent, v1)
    with pytest.raises(MapperError, match="trained with member_hash='shared'"):
        restore_checkpoint(independent, path)
    restore_checkpoint(Trainer(dataclasses.replace(tiny_config(), **FORMAT_1_SETTINGS)), v1)
    restore_checkpoint(Trainer(tiny_config()), v1)  # this version's defaults train alike
    state["format"] = 7
    torch.save(state, tmp_path / "v7.pt")
    with pytest.raises(MapperError, match="has format 7"):
        load_checkpoint(tmp_path / "v7.pt")
