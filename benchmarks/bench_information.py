"""Does the ensemble's predictive information tell 'unknown' from 'seen'? A scripted exploration.

Pure cores, no ROS: the mapper's ``Trainer`` fed with frames of ``ap_sim`` (scene
``load_scene("0")``, the 160x120, 90 degree camera of the default profile), the mapper
configured from the default profile's ``mapper:`` section like the launcher does (scene
bounds, number of classes), and the planner's training schedule (``initial_train_steps``
after the initial spin, then ``wait_train_steps`` after the last frame of every iteration,
``--steps-per-frame`` while frames arrive).

The exploration: the initial full turn at ``default_spawn`` (``spin_duration_s`` at
``camera_rate_hz``), then a route through the apartment along ground-truth free-space paths
from room centre to room centre (frames every ``cruise_speed / camera_rate_hz`` metres,
yaw swinging around the direction of travel, a turn at every room centre), cut into planning
iterations of ``--frames-per-iteration`` frames.

At every ``--every``-th iteration candidate views (random yaw, in ground-truth free space at
flight height inside observed voxels, plus the views flown so far) are classified by ground
truth: each pixel by the voxel its ground-truth depth ray ends in,

* ``unknown``: a voxel no frame so far has observed (passed through or ended in);
* ``seen_last``: observed by the frames of the last iteration;
* ``seen_long``: observed, but by no frame of the last two iterations;
* (pixel label only) ``seen_mid``: last observed the iteration before the last;
  ``via_unknown``: the surface is observed but the ray to it crosses unobserved voxels;

a view belongs to a group when at least ``--purity`` of its pixels carry that label. For up
to ``--views`` views per group (and for ``flown``: views of the trajectories flown so far,
what the planner's reference views are) it prints the predictive information per modality
(``render_information``, nats, mean +- std over views), the planner's weighted total
(1/1/3/2), the per-pixel means by pixel label, and the contrast ratios unknown / seen_last
and unknown / seen_long. At the end: reconstruction quality at the test viewpoints of the
visited rooms, false-free cells of the planner's slice, training steps/s.

``--variant NAME:key=value,key=value`` (repeatable) runs the same exploration for several
``MapperConfig`` overrides in one process; the first variant's per-pixel maps are plotted.

Run::

    .venv/bin/python benchmarks/bench_information.py --quick
    .venv/bin/python benchmarks/bench_information.py --variant new: --variant old:legacy=true

(``legacy=true`` stands for ``ap_mapper.config.FORMAT_1_SETTINGS``, the design before.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from ap_mapper.config import FORMAT_1_SETTINGS, MapperConfig
from ap_mapper.evaluation import evaluate
from ap_mapper.freespace import FREE, height_slice
from ap_mapper.information import MODALITIES, information_floors, render_information
from ap_mapper.keyframes import Frame
from ap_mapper.occupancy import VoxelIndexer
from ap_mapper.trainer import Trainer

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "launch_scripts" / "profiles" / "default.yaml"
WEIGHTS = {"rgb": 1.0, "depth": 1.0, "semantic": 3.0, "occupancy": 2.0}
GROUPS = ("unknown", "seen_last", "seen_long", "flown")
PIXEL_FLOORS = (0.5, 1.0, 1.5, 2.0)
"""Per-pixel floors (weighted nats) the clipped-excess contrast is printed for."""
LABELS = {"unknown": 0, "seen_last": 1, "seen_mid": 2, "seen_long": 3, "via_unknown": 4}
NO_LABEL = -1


# ---------------------------------------------------------------------------- set-up


def load_profile(path: Path = PROFILE) -> dict[str, dict[str, Any]]:
    """The sim / mapper / planner sections of a launch profile (``common`` in each)."""
    data = yaml.safe_load(path.read_text()) or {}
    profile = {k: dict(data.get(k) or {}) for k in ("sim", "mapper", "planner", "run")}
    for section in ("sim", "mapper", "planner"):  # common: set once, for every node
        profile[section].update(data.get("common") or {})
    return profile


def mapper_config(profile: dict, scene, overrides: dict[str, Any]) -> MapperConfig:
    """MapperConfig as the launcher builds it: the profile section plus scene bounds/classes."""
    names = {f.name: f for f in dataclasses.fields(MapperConfig)}
    values: dict[str, Any] = {k: v for k, v in profile["mapper"].items() if k in names}
    lo, hi = scene.bounds
    values.update(bounds_min=tuple(float(v) for v in lo), bounds_max=tuple(float(v) for v in hi),
                  num_classes=len(scene.class_names), seed=0, device="cpu")
    for k, v in overrides.items():
        if k not in names:
            raise SystemExit(f"unknown MapperConfig field {k!r}")
        values[k] = v
    for k, v in list(values.items()):
        if isinstance(v, list):
            values[k] = tuple(v)
    return MapperConfig(**values)


def parse_value(text: str) -> Any:
    """A --variant value: YAML scalar or list."""
    return yaml.safe_load(text)


def parse_variant(spec: str) -> tuple[str, dict[str, Any]]:
    """'name:key=value,key=value' -> (name, overrides); lists as [a, b] (YAML)."""
    name, _, rest = spec.partition(":")
    out: dict[str, Any] = {}
    depth, cur = 0, ""
    parts = []
    for ch in rest:  # split on commas outside brackets
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur:
        parts.append(cur)
    for p in parts:
        if not p.strip():
            continue
        k, _, v = p.partition("=")
        if k.strip() == "legacy":
            if parse_value(v):
                out.update(FORMAT_1_SETTINGS)
            continue
        out[k.strip()] = parse_value(v)
    return name or "default", out


# ---------------------------------------------------------------------------- route


def free_grid(scene, height: float, res: float, radius: float):
    """Ground-truth free cells at flight height."""
    return scene.free_space(height, res, radius)


def bfs_path(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list:
    """Shortest 8-connected path of (row, col) cells through free cells (empty if none)."""
    h, w = free.shape
    prev = -np.ones((h, w, 2), np.int64)
    seen = np.zeros((h, w), bool)
    q = deque([start])
    seen[start] = True
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]
    while q:
        r, c = q.popleft()
        if (r, c) == goal:
            break
        for dr, dc in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and not seen[rr, cc]:
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                seen[rr, cc] = True
                prev[rr, cc] = (r, c)
                q.append((rr, cc))
    if not seen[goal]:
        return []
    path = [goal]
    while path[-1] != start:
        r, c = path[-1]
        path.append(tuple(int(x) for x in prev[r, c]))
    return path[::-1]


def room_route(scene, spawn: np.ndarray, height: float, spacing: float) -> list[np.ndarray]:
    """Positions every `spacing` m through every room centre, greedily nearest room next."""
    fs = free_grid(scene, height, 0.1, 0.3)
    centers = fs.cell_centers()
    free = fs.free

    def cell_of(p):
        rc = fs.world_to_cell(p)
        r, c = int(rc[0]), int(rc[1])
        cand = np.argwhere(free)
        d = np.hypot(cand[:, 0] - r, cand[:, 1] - c)
        return tuple(int(x) for x in cand[np.argmin(d)])

    goals = []
    for room in scene.rooms:
        box = np.asarray(room.box)
        goals.append((room.name, cell_of(box[:, :2].mean(axis=0))))
    cur = cell_of(spawn)
    todo = [g for g in goals if np.hypot(g[1][0] - cur[0], g[1][1] - cur[1]) > 10]
    legs = []
    while todo:
        paths = [(bfs_path(free, cur, g[1]), g) for g in todo]
        paths = [(p, g) for p, g in paths if p]
        if not paths:
            break
        p, g = min(paths, key=lambda x: len(x[0]))
        legs.append((g[0], p))
        cur = g[1]
        todo.remove(g)
    out = []
    for _, path in legs:
        pts = np.array([centers[r, c] for r, c in path])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(1, int(s[-1] / spacing))
        for si in np.linspace(0.0, s[-1], n + 1)[1:]:
            i = min(int(np.searchsorted(s, si)), len(pts) - 1)
            out.append(pts[i].copy())
        out.append(None)  # marker: room centre reached
    return out


def route_poses(route: list, spin_frames: int, swing: float) -> list[np.ndarray]:
    """Camera poses along the route: yaw swinging around the heading, a turn at room centres."""
    from ap_sim.ground_truth import yaw_camera_pose

    poses = []
    prev = None
    heading = 0.0
    s = 0.0
    for p in route:
        if p is None:
            if prev is not None:
                for k in range(spin_frames):
                    yaw = heading + 2 * np.pi * (k + 1) / spin_frames
                    poses.append(yaw_camera_pose(prev, yaw))
            continue
        if prev is not None and np.linalg.norm(p - prev) > 1e-6:
            d = p - prev
            heading = math.atan2(d[1], d[0])
            s += float(np.linalg.norm(d))
        poses.append(yaw_camera_pose(p, heading + swing * math.sin(s / 1.2)))
        prev = p
    return poses


# ---------------------------------------------------------------------------- ground truth


class SeenVoxels:
    """Per voxel: the last iteration whose frames observed it (-1 never), like ObservedGrid."""

    def __init__(self, cfg: MapperConfig) -> None:
        self.vox = VoxelIndexer(cfg.bounds_min, cfg.bounds_max, cfg.voxel_size)
        self.last = np.full(self.vox.n_cells, -1, np.int64)
        self.max_depth = cfg.max_depth

    def integrate(self, frame: Frame, iteration: int) -> None:
        """Mark every voxel the frame's depth rays passed through or ended in."""
        h, w = frame.depth.shape
        origins, dirs, rng = frame_rays(frame)
        hit = np.isfinite(rng)
        rng = np.minimum(np.where(hit, rng, self.max_depth), self.max_depth)
        step = self.vox.voxel_size * 0.25
        t = np.arange(0.0, float(rng.max()) + step, step)[None, :]
        t = np.minimum(t, rng[:, None])
        pts = origins[None, None, :] + dirs[:, None, :] * t[..., None]
        idx, inside = self.vox.flat_index(torch.as_tensor(pts, dtype=torch.float32))
        idx, inside = idx.numpy(), inside.numpy()
        self.last[idx[inside]] = iteration

    def labels(self, frame_depth: np.ndarray, K: np.ndarray, T: np.ndarray, it: int) -> np.ndarray:
        """(H, W) label of each pixel of a ground-truth view (see LABELS; -1 no hit)."""
        f = Frame(np.zeros((*frame_depth.shape, 3), np.uint8), frame_depth,
                  np.zeros(frame_depth.shape, np.uint16), K, T)
        origins, dirs, rng = frame_rays(f)
        ok = np.isfinite(rng)
        pts = origins[None, :] + dirs * np.where(ok, rng, 0.0)[:, None]
        idx, inside = self.vox.flat_index(torch.as_tensor(pts, dtype=torch.float32))
        last = self.last[idx.numpy()]
        # The way to the surface: every voxel the ray crosses before its last 0.1 m.
        step = self.vox.voxel_size * 0.25
        t = np.arange(0.0, float(np.where(ok, rng, 0.0).max()) + step, step)[None, :]
        before = t < (np.where(ok, rng, 0.0)[:, None] - 0.1)
        way = origins[None, None, :] + dirs[:, None, :] * t[..., None]
        widx, win = self.vox.flat_index(torch.as_tensor(way, dtype=torch.float32))
        gap = (before & win.numpy() & (self.last[widx.numpy()] < 0)).any(axis=1)
        lab = np.full(len(rng), NO_LABEL, np.int64)
        valid = ok & inside.numpy()
        lab[valid & (last < 0)] = LABELS["unknown"]
        lab[valid & (last == it)] = LABELS["seen_last"]
        lab[valid & (last == it - 1)] = LABELS["seen_mid"]
        lab[valid & (last >= 0) & (last <= it - 2)] = LABELS["seen_long"]
        lab[valid & (last >= 0) & gap] = LABELS["via_unknown"]
        return lab.reshape(frame_depth.shape)


def frame_rays(frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin (3,), unit directions (N, 3) and ranges along the ray (N,, inf = no hit)."""
    h, w = frame.depth.shape
    K, T = frame.K, frame.T_world_cam
    vv, uu = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    d = np.stack([(uu + 0.5 - K[0, 2]) / K[0, 0], (vv + 0.5 - K[1, 2]) / K[1, 1],
                  np.ones_like(uu, dtype=np.float64)], -1).reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1)
    dirs = (d / norm[:, None]) @ T[:3, :3].T
    depth = frame.depth.reshape(-1).astype(np.float64)
    rng = np.where(np.isfinite(depth) & (depth > 0), depth * norm, np.inf)
    return T[:3, 3].copy(), dirs, rng


# ---------------------------------------------------------------------------- scoring


def weighted_total(info_by_mod: dict[str, np.ndarray]) -> np.ndarray:
    """The planner's score per view (or pixel): sum_m w_m I_m."""
    return sum(WEIGHTS[m] * info_by_mod[m] for m in MODALITIES)


def score_views(tr: Trainer, poses: np.ndarray, width: int, height: int, K: np.ndarray,
                floors=None):
    """Per-view and per-pixel information per modality (keep_maps), above ``floors``."""
    info = render_information(tr, poses, width, height, K, keep_maps=True, floors=floors)
    per_view = {m: info.information(m) for m in MODALITIES}
    maps = info.maps
    per_pixel = {
        m: (getattr(maps, f"{m}_marginal") - getattr(maps, f"{m}_conditional")).numpy()
        for m in MODALITIES
    }
    per_view["total"] = weighted_total(per_view)
    per_pixel["total"] = weighted_total(per_pixel)
    return per_view, per_pixel


def member_stats(tr: Trainer, poses: np.ndarray, width: int, height: int, K: np.ndarray):
    """Mean opacity and depth of each member over the views (what the members predict)."""
    with torch.no_grad():
        r = tr.render_views(poses, width, height, K, information=True)
    return {
        "opacity": [round(float(r.opacity[k].mean()), 3) for k in range(r.opacity.shape[0])],
        "depth": [round(float(r.depth[k].mean()), 2) for k in range(r.depth.shape[0])],
    }


def fmt(x: np.ndarray) -> str:
    """'mean+-std' of an array (or '-' when empty)."""
    if len(x) == 0:
        return "      -      "
    return f"{np.mean(x):6.3f}+-{np.std(x):5.3f}"


# ---------------------------------------------------------------------------- run


RENDER_FIELDS = ("unknown_space", "unknown_closing", "render_background",
                 "background_depth_var", "render_samples", "grid_transmittance", "min_rgb_var",
                 "min_depth_var", "pixel_floor_quantile", "floor_views")
"""MapperConfig fields that only change rendering: --render variants may set them."""


class render_settings:  # noqa: N801 -- a context manager used like a function
    """Temporarily render with other render-time settings (same trained members)."""

    def __init__(self, tr: Trainer, overrides: dict[str, Any]) -> None:
        bad = set(overrides) - set(RENDER_FIELDS)
        if bad:
            raise SystemExit(f"--render may only set {RENDER_FIELDS}, got {sorted(bad)}")
        self.tr, self.overrides = tr, overrides

    def __enter__(self) -> None:
        self.saved = self.tr.cfg
        new = dataclasses.replace(self.saved, **self.overrides)
        self.tr.cfg = self.tr.ensemble.cfg = new

    def __exit__(self, *exc) -> None:
        self.tr.cfg = self.tr.ensemble.cfg = self.saved


def score_groups(tr, groups, pool, labels, rw, rh, K_r, args):
    """Information per group and per pixel label at this iteration (one render setting)."""
    rec: dict[str, Any] = {"groups": {}, "pixels": {}}
    all_px: dict[str, list] = {m: [] for m in (*MODALITIES, "total")}
    all_lab = []
    keep = {}
    floors = information_floors(tr, rw, rh, K_r)  # as the node does per request
    if floors is not None:
        rec["floors"] = [round(float(f), 4) for f in floors]
    for g in GROUPS:
        idx = groups[g]
        rec["groups"][g] = {"n": len(idx)}
        if not idx:
            continue
        poses = np.stack([pool[i] for i in idx])
        pv, pp = score_views(tr, poses, rw, rh, K_r, floors)
        rec["groups"][g].update({m: [float(x) for x in pv[m]] for m in pv})
        # Per view, the mean over its pixels of the weighted information above a per-pixel
        # floor (clipped at 0): what a score that ignores the seen floor pixel by pixel sees.
        tot = pp["total"].reshape(len(idx), -1)
        rec["groups"][g]["above"] = {
            f"{f:g}": [float(x) for x in np.maximum(tot - f, 0.0).mean(axis=1)]
            for f in PIXEL_FLOORS
        }
        if args.members:
            rec["groups"][g]["members"] = member_stats(tr, poses, rw, rh, K_r)
        for m in pp:
            all_px[m].append(pp[m].reshape(-1))
        all_lab.append(labels[idx].reshape(-1))
        keep[g] = (idx[0], {m: pp[m][0] for m in pp})
    lab = np.concatenate(all_lab)
    for lname, lv in LABELS.items():
        sel = lab == lv
        rec["pixels"][lname] = {
            "n": int(sel.sum()),
            **{m: float(np.concatenate(all_px[m])[sel].mean()) if sel.any() else float("nan")
               for m in all_px},
        }
    return rec, keep


def run_variant(name: str, overrides: dict, args, scene, profile, plan) -> dict:
    """One exploration with a MapperConfig variant; returns all figures."""
    from ap_sim.camera import RaycastCamera, intrinsics_from_hfov
    from ap_sim.ground_truth import test_viewpoints

    cfg = mapper_config(profile, scene, overrides)
    torch.manual_seed(0)
    tr = Trainer(cfg)
    sim = profile["sim"]
    K_sim = intrinsics_from_hfov(sim["width"], sim["height"], np.deg2rad(sim["hfov_deg"]))
    rw, rh = cfg.render_width, cfg.render_height
    K_r = intrinsics_from_hfov(rw, rh, np.deg2rad(sim["hfov_deg"]))
    cam_r = RaycastCamera(scene, rw, rh, K_r)
    seen = SeenVoxels(cfg)
    rng = np.random.default_rng(args.seed)
    fs = free_grid(scene, cfg.flight_height, 0.1, 0.3)
    free_pts = fs.cell_centers()[fs.free]
    print(f"\n=== variant {name}: {overrides or '(profile defaults)'}")
    print(f"    members {cfg.member_widths}, train {cfg.train_width}x{cfg.train_height}, "
          f"{cfg.train_rays} rays, render {rw}x{rh}, voxel {cfg.voxel_size}")
    flown: list[tuple[np.ndarray, int]] = []
    records: dict[str, list] = {}
    renders = [parse_variant(r) for r in args.render] or [("as-trained", {})]
    t_train = 0.0
    maps_for_plot = None

    def train(n: int) -> None:
        nonlocal t_train
        t0 = time.perf_counter()
        tr.train(n)
        t_train += time.perf_counter() - t0

    def add(frame_sim, T, it: int) -> None:
        f = Frame(frame_sim.rgb, frame_sim.depth, frame_sim.semantic, K_sim, T)
        tr.add_frame(f)
        seen.integrate(Frame(f.rgb, f.depth, f.semantic, K_sim, T), it)
        flown.append((T, it))

    iterations = plan["iterations"]
    for it, frames in enumerate(iterations):
        for j, (T, fr) in enumerate(frames):
            add(fr, T, it)
            if j < len(frames) - 1:
                train(args.steps_per_frame)
        train(plan["initial_steps"] if it == 0 else plan["wait_steps"])
        if it % args.every != 0 and it != len(iterations) - 1:
            continue
        # ---- candidate pool, classified by ground truth
        obs_flat = seen.last >= 0
        pidx, pin = seen.vox.flat_index(torch.as_tensor(free_pts, dtype=torch.float32))
        ok = obs_flat[pidx.numpy()] & pin.numpy()
        cand_pos = free_pts[ok]
        pick = rng.choice(len(cand_pos), size=min(args.pool, len(cand_pos)), replace=False)
        from ap_sim.ground_truth import yaw_camera_pose

        pool = [yaw_camera_pose(cand_pos[i], rng.uniform(0, 2 * np.pi)) for i in pick]
        pool += [T for T, _ in flown]
        labels = np.stack([seen.labels(cam_r.render(T).depth, K_r, T, it) for T in pool])
        n_valid = (labels != NO_LABEL).sum(axis=(1, 2)).clip(min=1)
        frac = {g: (labels == LABELS[g]).sum(axis=(1, 2)) / n_valid
                for g in ("unknown", "seen_last", "seen_long")}
        groups: dict[str, list[int]] = {}
        n_rand = len(pick)
        for g in ("unknown", "seen_last", "seen_long"):
            members = np.flatnonzero(frac[g] >= args.purity)
            groups[g] = list(rng.choice(members, size=min(args.views, len(members)),
                                        replace=False)) if len(members) else []
        flown_idx = np.arange(n_rand, len(pool))
        groups["flown"] = list(rng.choice(flown_idx, size=min(args.views, len(flown_idx)),
                                          replace=False))
        gt_seen = seen.last >= 0
        mapper_obs = tr.observed.observed.numpy()
        print(f"-- iteration {it}: {int(gt_seen.sum())} voxels observed (ground truth, every "
              f"pixel), {float((gt_seen & ~mapper_obs).sum() / max(gt_seen.sum(), 1)):.3f} of "
              f"them missing from the mapper's observed grid (stride {cfg.observed_stride})")
        for rname, rover in renders:
            with render_settings(tr, rover):
                rec, keep = score_groups(tr, groups, pool, labels, rw, rh, K_r, args)
            rec.update(iteration=it, frames=len(flown), steps=tr.steps, render=rname)
            records.setdefault(rname, []).append(rec)
            print_record(rec)
            # Plotted: the first render setting's maps at the last iteration with unknown views.
            if rname == renders[0][0] and ("unknown" in keep or maps_for_plot is None):
                maps_for_plot = {
                    g: {"pose": pool[i], "labels": labels[i], "maps": mp,
                        "rgb": cam_r.render(pool[i]).rgb}
                    for g, (i, mp) in keep.items()
                }
                maps_for_plot["iteration"] = it
    # ---- end of run: quality, free space, speed
    steps_per_s = tr.steps / max(t_train, 1e-9)
    visited = visited_rooms(scene, [T for T, _ in flown])
    tv = test_viewpoints(scene, cfg.flight_height)
    sel = [i for i, r in enumerate(tv.rooms) if r in visited]
    ew, eh = profile["run"].get("eval_width", 64), profile["run"].get("eval_height", 48)
    K_e = intrinsics_from_hfov(ew, eh, np.deg2rad(sim["hfov_deg"]))
    cam_e = RaycastCamera(scene, ew, eh, K_e)
    gts = []
    for i in sel:
        f = cam_e.render(tv.poses[i])
        gts.append(Frame(f.rgb, f.depth, f.semantic, K_e, tv.poses[i]))
    q = evaluate(tr, tv.poses[sel], gts, K_e) if sel else None
    safety = false_free(tr, scene)
    summary = {
        "name": name, "overrides": overrides, "steps": tr.steps, "frames": len(flown),
        "train_steps_per_s": steps_per_s, "records": records,
        "quality": None if q is None else {
            "psnr": q.psnr, "depth_mse": q.depth_mse, "semantic_ce": q.semantic_ce,
            "rgb_coverage": q.rgb_coverage, "depth_coverage": q.depth_coverage,
            "rooms": sorted(visited), "views": len(sel)},
        "free_space": safety,
    }
    if q is not None:
        print(f"quality ({len(sel)} test views of {len(visited)} visited rooms, {ew}x{eh}): "
              f"PSNR {q.psnr:.2f} dB, depth MSE {q.depth_mse:.4f} m^2, class CE "
              f"{q.semantic_ce:.3f}, coverage rgb {q.rgb_coverage:.2f} depth "
              f"{q.depth_coverage:.2f}")
    print(f"free space at flight height: {safety['free']} free cells, {safety['false_free']} "
          f"within {safety['margin']} m of a surface (ground truth)")
    print(f"training: {tr.steps} steps at {steps_per_s:.1f} steps/s ({cfg.train_rays} rays)")
    return summary | {"_maps": maps_for_plot}


def visited_rooms(scene, poses: list[np.ndarray]) -> set[str]:
    """Rooms whose box contains a flown camera position."""
    out = set()
    for T in poses:
        p = T[:3, 3]
        for room in scene.rooms:
            b = np.asarray(room.box)
            if np.all(p[:2] >= b[0, :2]) and np.all(p[:2] <= b[1, :2]):
                out.add(room.name)
    return out


def false_free(tr: Trainer, scene, margin: float = 0.1) -> dict:
    """Cells of the planner's slice that are free in the map but within margin of a surface."""
    cfg = tr.cfg
    vox = tr.planning_voxels()
    grid = height_slice(vox, cfg.flight_height, cfg.slice_half_height)
    rows, cols = np.nonzero(grid.data == FREE)
    pts = np.stack([grid.origin[0] + (cols + 0.5) * grid.resolution,
                    grid.origin[1] + (rows + 0.5) * grid.resolution,
                    np.full(len(rows), cfg.flight_height)], -1)
    d = scene.distance.distance(pts) if len(pts) else np.zeros(0)
    return {"free": int(len(pts)), "false_free": int((d < margin).sum()), "margin": margin}


def print_record(rec: dict) -> None:
    """The per-iteration table."""
    it, g = rec["iteration"], rec["groups"]
    print(f"-- iteration {it}: {rec['frames']} frames, {rec['steps']} steps "
          f"(render: {rec['render']})"
          + (f", per-pixel floors {rec['floors']}" if "floors" in rec else ""))
    print(f"   {'group':10s} {'n':>3s}  " + "  ".join(f"{m:>13s}" for m in (*MODALITIES, "total")))
    for name in GROUPS:
        row = g[name]
        vals = "  ".join(fmt(np.asarray(row.get(m, []))) for m in (*MODALITIES, "total"))
        extra = f"  members {row['members']}" if "members" in row else ""
        print(f"   {name:10s} {row['n']:3d}  {vals}{extra}")
    px = rec["pixels"]
    print("   per pixel: " + ", ".join(
        f"{k} {v['total']:.3f} (occ {v['occupancy']:.3f}, n {v['n']})" for k, v in px.items()
        if v["n"]))
    u = np.mean(g["unknown"].get("total", [np.nan]))
    for ref in ("seen_last", "seen_long", "flown"):
        r = np.mean(g[ref].get("total", [np.nan]))
        uo = np.mean(g["unknown"].get("occupancy", [np.nan]))
        ro = np.mean(g[ref].get("occupancy", [np.nan]))
        print(f"   contrast unknown/{ref}: total {u / r:5.2f}  occupancy {uo / ro:6.2f}")
    if "above" in g["unknown"]:
        for f in g["unknown"]["above"]:
            ua = np.mean(g["unknown"]["above"][f])
            means = {ref: float(np.mean(g[ref]["above"][f]))
                     for ref in ("seen_last", "seen_long", "flown") if "above" in g[ref]}
            cells = ", ".join(f"{ref} {v:.3f} (x{ua / max(v, 1e-9):.1f})"
                              for ref, v in means.items())
            print(f"   above a pixel floor of {f} nats: unknown {ua:.3f}; {cells}")


def build_plan(scene, profile, args) -> dict:
    """Frames of the scripted exploration, rendered once for all variants."""
    from ap_sim.camera import RaycastCamera, intrinsics_from_hfov
    from ap_sim.flight import FlightConfig, plan_flight, spin_states
    from ap_sim.ground_truth import default_spawn

    sim, planner = profile["sim"], profile["planner"]
    K_sim = intrinsics_from_hfov(sim["width"], sim["height"], np.deg2rad(sim["hfov_deg"]))
    cam = RaycastCamera(scene, sim["width"], sim["height"], K_sim)
    height = float(sim["flight_height"])
    spawn = default_spawn(scene, height, float(sim["collision_radius"]) + 0.25)
    spin = plan_flight(spin_states(spawn, 0.0, float(sim["spin_duration_s"])), scene,
                       FlightConfig(camera_rate_hz=float(sim["camera_rate_hz"])))
    spacing = float(planner["timing"]["cruise_speed"]) / float(sim["camera_rate_hz"])
    route = room_route(scene, spawn, height, spacing)
    poses = route_poses(route, args.room_spin_frames, args.swing)
    n = args.frames_per_iteration
    iters = [list(spin.T_world_cam)]
    iters += [poses[i:i + n] for i in range(0, len(poses), n)]
    if args.iterations:
        iters = iters[: args.iterations + 1]
    out = [[(T, cam.render(T)) for T in frames] for frames in iters]
    return {"iterations": out, "initial_steps": int(planner["initial_train_steps"]),
            "wait_steps": int(planner["wait_train_steps"])}


# ---------------------------------------------------------------------------- plots


def plot(results: list[dict], out: Path) -> None:
    """Groups vs iteration per modality (one row per variant), and per-pixel maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mods = (*MODALITIES, "total")
    colors = {"unknown": "tab:red", "seen_last": "tab:blue", "seen_long": "tab:green",
              "flown": "tab:gray"}
    rows = [(f"{res['name']}/{rname}", recs) for res in results
            for rname, recs in res["records"].items()]
    fig, axes = plt.subplots(len(rows), len(mods), figsize=(3.2 * len(mods), 2.6 * len(rows)),
                             squeeze=False)
    for row, (title, recs) in enumerate(rows):
        for col, m in enumerate(mods):
            ax = axes[row, col]
            for g in GROUPS:
                its, mu, sd = [], [], []
                for rec in recs:
                    v = rec["groups"][g].get(m)
                    if v:
                        its.append(rec["iteration"])
                        mu.append(np.mean(v))
                        sd.append(np.std(v))
                if its:
                    ax.errorbar(its, mu, yerr=sd, label=g, color=colors[g], capsize=2,
                                marker="o", ms=3)
            ax.set_title(f"{title}: {m}", fontsize=8)
            ax.set_xlabel("iteration", fontsize=8)
            if col == 0:
                ax.set_ylabel("information, nats", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "information_groups.png", dpi=110)
    plt.close(fig)
    rows = [(res["name"], res["_maps"], g) for res in results if res.get("_maps")
            for g in GROUPS if g in res["_maps"]]
    if not rows:
        return
    cols = ["view", "labels", *MODALITIES, "total"]
    from matplotlib.colors import ListedColormap

    label_cmap = ListedColormap(["black", "tab:red", "tab:blue", "tab:olive", "tab:green",
                                 "tab:orange"])
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(2.2 * len(cols), 1.9 * len(rows)),
                             squeeze=False)
    vmax = {m: max(float(np.max(mp[g]["maps"][m])) for _, mp, g in rows)
            for m in (*MODALITIES, "total")}
    for r, (vname, maps, g) in enumerate(rows):
        for c, what in enumerate(cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if what == "view":
                ax.imshow(maps[g]["rgb"])
                ax.set_ylabel(f"{vname}: {g}\n(iteration {maps['iteration']})", fontsize=7)
            elif what == "labels":
                ax.imshow(maps[g]["labels"], vmin=-1.5, vmax=4.5, cmap=label_cmap)
            else:
                im = ax.imshow(maps[g]["maps"][what], vmin=0, vmax=max(vmax[what], 1e-6),
                               cmap="magma")
                fig.colorbar(im, ax=ax, fraction=0.046)
            if r == 0:
                ax.set_title(what if what != "labels" else
                             "red unknown, blue last, olive mid,\ngreen long, orange via unknown",
                             fontsize=6)
    fig.suptitle("per-pixel predictive information, nats (one colour scale per column)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "information_maps.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="4 iterations, 8 views per group")
    p.add_argument("--variant", action="append", default=[],
                   help="NAME:key=value,... MapperConfig overrides (repeatable)")
    p.add_argument("--iterations", type=int, default=0, help="planning iterations (0 = route)")
    p.add_argument("--every", type=int, default=2, help="score every N-th iteration")
    p.add_argument("--frames-per-iteration", type=int, default=12)
    p.add_argument("--steps-per-frame", type=int, default=2,
                   help="training steps between consecutive frames of a flight")
    p.add_argument("--room-spin-frames", type=int, default=8)
    p.add_argument("--swing", type=float, default=0.9, help="yaw swing around heading, rad")
    p.add_argument("--pool", type=int, default=300, help="random candidate views per check")
    p.add_argument("--views", type=int, default=12, help="views scored per group")
    p.add_argument("--purity", type=float, default=0.6, help="pixel share for a group")
    p.add_argument("--members", action="store_true", help="print per-member opacity/depth")
    p.add_argument("--render", action="append", default=[],
                   help="NAME:key=value,... render-time overrides scored on every variant's "
                        "trained members (repeatable; default: as trained)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("runs/bench_information"))
    p.add_argument("--scene", default="0")
    args = p.parse_args(argv)
    if args.quick:
        args.iterations = args.iterations or 4
        args.views = min(args.views, 8)
        args.pool = min(args.pool, 200)
    torch.set_num_threads(args.threads)
    from ap_sim.loaders import load_scene

    scene = load_scene(args.scene)
    profile = load_profile()
    t0 = time.perf_counter()
    plan = build_plan(scene, profile, args)
    n_frames = sum(len(f) for f in plan["iterations"])
    print(f"scene {args.scene}: {len(plan['iterations'])} iterations (spin + "
          f"{len(plan['iterations']) - 1} flights), {n_frames} frames, rendered in "
          f"{time.perf_counter() - t0:.1f} s; schedule {plan['initial_steps']} steps after the "
          f"spin, {args.steps_per_frame} per frame, {plan['wait_steps']} after each flight")
    variants = [parse_variant(v) for v in args.variant] or [("default", {})]
    results = [run_variant(n, o, args, scene, profile, plan) for n, o in variants]
    args.out.mkdir(parents=True, exist_ok=True)
    plot(results, args.out)
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
    (args.out / "information.json").write_text(json.dumps(clean, indent=1))
    print(f"\nwrote {args.out}/information.json, information_groups.png, information_maps.png")
    print("\nsummary (mean weighted total per group over the scored iterations after the "
          "first; contrast unknown/x; occupancy in brackets):")
    for r in results:
        q = r["quality"] or {}
        for rname, recs in r["records"].items():
            later = recs[1:] or recs

            def mean_of(g, m, later=later):
                v = [x for rec in later for x in rec["groups"][g].get(m, [])]
                return float(np.mean(v)) if v else float("nan")

            t = {g: mean_of(g, "total") for g in GROUPS}
            o = {g: mean_of(g, "occupancy") for g in GROUPS}
            print(f"  {r['name'] + '/' + rname:28s} unk {t['unknown']:.3f} ({o['unknown']:.3f}) "
                  f"last {t['seen_last']:.3f} ({o['seen_last']:.3f}) long {t['seen_long']:.3f} "
                  f"flown {t['flown']:.3f} | u/last {t['unknown'] / t['seen_last']:.2f} "
                  f"u/long {t['unknown'] / t['seen_long']:.2f} u/flown "
                  f"{t['unknown'] / t['flown']:.2f}")
        print(f"  {'':28s} PSNR {q.get('psnr', np.nan):.2f} dB depth MSE "
              f"{q.get('depth_mse', np.nan):.3f} m^2 class CE {q.get('semantic_ce', np.nan):.3f}"
              f" | {r['train_steps_per_s']:.1f} steps/s | false free "
              f"{r['free_space']['false_free']}/{r['free_space']['free']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
