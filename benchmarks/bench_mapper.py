"""Mapper benchmark on 2 CPU threads (or CUDA): training speed, render latency, memory, quality.

Prints: ensemble training steps/s at 1024 rays; seconds to answer 400 views at 32x24 and
64x48; peak RSS with 500 keyframes at 160x120; PSNR / depth MSE on held-back views of a
generated room after several step counts.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np
import torch

from ap_mapper import _native
from ap_mapper.config import MapperConfig
from ap_mapper.evaluation import evaluate
from ap_mapper.information import render_information
from ap_mapper.keyframes import Frame
from ap_mapper.synthetic import BoxRoom, intrinsics, look_pose
from ap_mapper.trainer import Trainer


def scene_frames(width: int, height: int, n_train: int):
    """Training and held-back frames from ap_sim's apartment (or the analytic box room)."""
    K = intrinsics(width, height, 90.0)
    try:
        from ap_sim.camera import RaycastCamera
        from ap_sim.generator import ApartmentConfig, generate_apartment
        from ap_sim.ground_truth import test_viewpoints

        scene = generate_apartment(0, ApartmentConfig())
        cam = RaycastCamera(scene, width, height, K)
        lo, hi = scene.bounds
        test = test_viewpoints(scene, 1.5).poses[:4]
        centre = test[0][:3, 3]
        render = cam.render
        name = "ap_sim apartment 10x10 m (seed 0), first room"
        num_classes = len(scene.class_names)
    except Exception as err:  # noqa: BLE001 -- fall back to the analytic room
        print(f"(ap_sim unavailable: {err!r}; using the analytic box room)")
        room = BoxRoom()
        lo, hi = np.array(room.room_min) - 0.2, np.array(room.room_max) + 0.2
        centre = np.array([0.0, 0.0, 1.2])
        test = np.stack([look_pose(centre + [0.3, -0.2, 0.1], y) for y in (0.4, 2.0, 3.6, 5.2)])
        name = "analytic box room"
        num_classes = room.num_classes

        def render(T):
            return room.render(width, height, K, T)

    train_poses = []
    for i in range(n_train):
        yaw = 2 * np.pi * i / n_train * 2  # two turns, slightly displaced
        offset = 0.3 * np.array([np.cos(i), np.sin(i), 0.0]) * (i % 2)
        train_poses.append(look_pose(centre + offset, yaw, pitch=-0.2 * (i % 3 - 1)))
    def to_frame(T):
        f = render(T)
        return Frame(f.rgb, f.depth, f.semantic, K, T)

    train = [to_frame(T) for T in train_poses]
    held = [to_frame(T) for T in test]
    return name, K, (tuple(lo - 0.1), tuple(hi + 0.1)), num_classes, train, held


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    p.add_argument("--grid-optimizer", choices=("lazy", "dense"), default=None,
                   help="Adam step of the hash tables (default: the config's)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default=None,
                   help="MLP arithmetic (default: the config's)")
    p.add_argument("--torch-kernels", action="store_true",
                   help="the plain-torch hash grid and Adam instead of the compiled kernels")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    W, H = 160, 120
    name, K, (lo, hi), n_cls, train, held = scene_frames(W, H, 16)
    opts = {k: v for k, v in (("grid_optimizer", args.grid_optimizer),
                              ("precision", args.precision)) if v is not None}
    cfg = MapperConfig(bounds_min=lo, bounds_max=hi, num_classes=n_cls, train_width=W,
                       train_height=H, max_keyframes=500, seed=0,
                       native_kernels=not args.torch_kernels, **opts)
    tr = Trainer(cfg)
    native = (cfg.native_kernels and tr.device == "cpu"
              and _native.ops(wait=True) is not None)  # built before the clock starts
    print(f"scene: {name}; bounds {np.round(lo, 2)}..{np.round(hi, 2)}; device {tr.device}; "
          f"torch threads {torch.get_num_threads()}; grid optimizer {cfg.grid_optimizer}; "
          f"bf16 MLPs {tr.ensemble.mixed_precision}; compiled kernels {native}")
    for f in train:
        tr.add_frame(f)

    # quality after fixed step counts (training speed measured along the way)
    checkpoints = (0, 100, 300, 600) if args.quick else (0, 250, 500, 1000, 2000)
    print("steps  PSNR_dB  depth_MSE_m2  class_CE  cov_rgb  cov_depth  (held-back views)")
    done, t_train = 0, 0.0
    for target in checkpoints:
        t0 = time.perf_counter()
        tr.train(target - done)
        t_train += time.perf_counter() - t0
        done = target
        r = evaluate(tr, np.stack([f.T_world_cam for f in held]), held, K)
        print(f"{target:5d}  {r.psnr:7.2f}  {r.depth_mse:12.4f}  {r.semantic_ce:8.3f}  "
              f"{r.rgb_coverage:7.2f}  {r.depth_coverage:9.2f}")
    # steady-state training speed (grid updates included)
    n = 60 if args.quick else 150
    t0, c0 = time.perf_counter(), time.process_time()
    tr.train(n)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    print(f"training: {n / dt:.1f} steps/s at {cfg.train_rays} rays, {len(cfg.member_widths)} "
          f"members together (goal >= 25 on 2 cores, issue 13); {cfg.train_samples} "
          f"samples/ray; process CPU {1e3 * dc / n:.0f} ms per step (all threads)")
    occ = [round(float(g.binary.float().mean()), 3) for g in tr.ensemble.grids]
    print(f"occupied voxel fraction per member: {occ}")

    # render latency for planner requests
    rng = np.random.default_rng(0)
    centre = held[0].T_world_cam[:3, 3]
    poses = np.stack([
        look_pose(centre + rng.uniform(-0.5, 0.5, 3) * [1, 1, 0.2], rng.uniform(0, 2 * np.pi))
        for _ in range(400)
    ])
    for w, h in ((32, 24), (64, 48)):
        Kr = intrinsics(w, h, 90.0)
        t0, c0 = time.perf_counter(), time.process_time()
        info = render_information(tr, poses, w, h, Kr)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        goal = " (goal <= 2 s, issue 13)" if w == 32 else ""
        print(f"render: 400 views at {w}x{h}: {dt:.2f} s{goal} (process CPU {dc:.2f} s); "
              f"mean PI rgb {info.information('rgb').mean():.3f} "
              f"depth {info.information('depth').mean():.3f}")

    # memory with 500 keyframes at 160x120
    base = train[0]
    for i in range(500 - len(tr.keyframes)):
        T = look_pose(centre, 0.01 * i)
        tr.add_frame(Frame(base.rgb, base.depth, base.semantic, K, T))
    tr.train(20)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kb = sum(a.nbytes for a in (tr.keyframes.rgb, tr.keyframes.depth, tr.keyframes.semantic))
    print(f"memory: peak RSS {rss:.0f} MiB with {len(tr.keyframes)} keyframes at {W}x{H} "
          f"(keyframe arrays {kb / 2**20:.0f} MiB; goal <= 2048 MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
