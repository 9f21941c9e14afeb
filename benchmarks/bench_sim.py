"""Benchmark of the ap_sim camera on a ~200k-triangle scene.

Prints, for 640x480 and 160x120 views: rays/s of our Embree camera (ray cast only, two
threads) and of trimesh's pure-numpy engine (``trimesh.ray.ray_triangle.RayMeshIntersector
.intersects_first``, on a subset of the same rays), their ratio, and the time of a full
colour + depth + class frame. Then the frame against open3d's ray caster on the same rays
(``open3d.t.geometry.RaycastingScene.cast_rays``, bare hits: no shading, no class, no
colour), timed in the same loop, and the speed ratio open3d ms / our frame ms (>= 1.0: our
full frame is at least as fast as open3d's bare cast). Goals: >= 6 Mrays/s at 640x480 on 2
cores, frame < 80 ms, frame >= 1.0x open3d's bare cast (issue 13).

Run: ``.venv/bin/python benchmarks/bench_sim.py [--triangles 200000] [--repeats 10]``.
Peers: trimesh's engine needs the ``rtree`` package (the ``test`` extra); open3d comes with
the ``bench`` extra (``pip install -e '.[bench]'``, the ``open3d-cpu`` wheel), which on
Debian / Ubuntu also needs the system library libusb-1.0 (``apt-get install libusb-1.0-0``).
A peer that cannot be imported is skipped with a one-line message.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from ap_sim.camera import RaycastCamera
from ap_sim.generator import generate_apartment
from ap_sim.ground_truth import test_viewpoints
from ap_sim.scene import Scene


def subdivide(scene: Scene) -> Scene:
    """Split every triangle into four (midpoint subdivision); face attributes repeat."""
    tri = scene.vertices[scene.faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    new = np.stack([
        np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
        np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1),
    ], 1).reshape(-1, 3, 3)
    verts = new.reshape(-1, 3)
    faces = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
    rep = lambda x: np.repeat(x, 4, axis=0)  # noqa: E731
    return Scene(verts, faces, rep(scene.face_object), scene.objects, scene.class_names,
                 rep(scene.face_color), rep(scene.face_pattern), rooms=scene.rooms,
                 name=scene.name + "_sub")


def dense_scene(target: int) -> Scene:
    scene = generate_apartment(0)
    while len(scene.faces) * 4 <= target:
        scene = subdivide(scene)
    if len(scene.faces) < target:
        # Top up with fine spheres hanging in the rooms (part of object "walls" id 1).
        import trimesh

        rng = np.random.default_rng(0)
        verts, faces = [scene.vertices], [scene.faces]
        n_v, n_f = len(scene.vertices), len(scene.faces)
        extra_f = 0
        while n_f + extra_f < target:
            s = trimesh.creation.icosphere(subdivisions=4, radius=0.12)
            room = scene.rooms[int(rng.integers(len(scene.rooms)))]
            c = rng.uniform(room.box[0] + 0.4, room.box[1] - 0.4)
            c[2] = rng.uniform(2.0, room.box[1, 2] - 0.2)
            verts.append(s.vertices + c)
            faces.append(s.faces.astype(np.int32) + n_v)
            n_v += len(s.vertices)
            extra_f += len(s.faces)
        k = extra_f
        scene = Scene(
            np.concatenate(verts), np.concatenate(faces),
            np.concatenate([scene.face_object, np.full(k, 1, np.int32)]), scene.objects,
            scene.class_names,
            np.concatenate([scene.face_color, np.full((k, 3), 0.7, np.float32)]),
            np.concatenate([scene.face_pattern, np.full(k, 1, np.uint8)]),
            rooms=scene.rooms, name=scene.name + "_dense",
        )
    return scene


def camera_rays(cam: RaycastCamera, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = cam._dirs_cam.astype(np.float64) @ T[:3, :3].T
    o = np.broadcast_to(T[:3, 3], d.shape)
    return o, d


def open3d_scene(scene: Scene):
    """open3d's ``RaycastingScene`` of the scene, or None (with a message) without open3d."""
    try:
        import open3d as o3d
    except (ImportError, OSError) as err:
        print(f"open3d peer skipped: cannot import open3d ({err}); install the bench extra "
              "(open3d-cpu), which on Debian also needs libusb-1.0-0")
        return None
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(np.ascontiguousarray(scene.vertices, np.float32)),
                     o3d.core.Tensor(np.ascontiguousarray(scene.faces, np.uint32)))
    return rs


def open3d_rays(o: np.ndarray, d: np.ndarray):
    """(N, 6) float32 open3d ray tensor of origins and directions (built outside the timing)."""
    import open3d as o3d

    return o3d.core.Tensor(np.concatenate([o, d], axis=1).astype(np.float32))


def o3d_invalid_id() -> int:
    import open3d as o3d

    return int(o3d.t.geometry.RaycastingScene.INVALID_ID)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--trimesh-rays", type=int, default=2_000,
                        help="rays given to trimesh's engine per view (a subset)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    scene = dense_scene(args.triangles)
    # Test views of the plain apartment (the dense scene has the same free space).
    views = test_viewpoints(generate_apartment(0), 1.5).poses[::3]
    print(f"scene: {len(scene.faces)} triangles ({time.perf_counter() - t0:.1f} s to build), "
          f"{len(views)} views, raycaster threads: {scene.raycaster.threads}, "
          f"load average before: {os.getloadavg()[0]:.2f}")
    try:
        import trimesh
        from trimesh.ray.ray_triangle import RayMeshIntersector

        tm = RayMeshIntersector(trimesh.Trimesh(scene.vertices, scene.faces, process=False))
    except ImportError as err:
        tm = None
        print(f"trimesh engine unavailable: {err}")
    o3d_scene = open3d_scene(scene)
    for w, h in ((640, 480), (160, 120)):
        cam = RaycastCamera.from_hfov(scene, w, h, 90.0)
        cam.render(views[0])  # warm-up
        n = w * h
        cast, frame, frame_cpu, peer, peer_cpu, agree_o3d = [], [], [], [], [], []
        if o3d_scene is not None:
            o3d_scene.cast_rays(open3d_rays(*camera_rays(cam, views[0])))  # warm-up
        for r in range(args.repeats):
            T = views[r % len(views)]
            o, d = camera_rays(cam, T)
            o32, d32 = o.astype(np.float32), d.astype(np.float32)
            t = time.perf_counter()
            hits = scene.raycaster.intersect(o32, d32)
            cast.append(time.perf_counter() - t)
            c, t = time.process_time(), time.perf_counter()
            cam.render(T)
            frame.append(time.perf_counter() - t)
            frame_cpu.append(time.process_time() - c)
            if o3d_scene is not None:
                rays = open3d_rays(o, d)
                c, t = time.process_time(), time.perf_counter()
                ans = o3d_scene.cast_rays(rays)
                peer.append(time.perf_counter() - t)
                peer_cpu.append(time.process_time() - c)
                ids = ans["primitive_ids"].numpy().astype(np.int64)
                ids[ids == o3d_invalid_id()] = -1
                agree_o3d.append(float(np.mean(ids == hits.face)))
        ours = n / float(np.median(cast))
        line = (f"{w}x{h}: ours {ours / 1e6:6.2f} Mrays/s (ray cast, median of "
                f"{args.repeats}); full colour+depth+class frame {np.median(frame) * 1e3:6.1f} ms "
                f"(min {np.min(frame) * 1e3:.1f})")
        if tm is not None:
            o, d = camera_rays(cam, views[0])
            k = min(n, args.trimesh_rays)
            sel = np.random.default_rng(0).choice(n, k, replace=False)
            t = time.perf_counter()
            first = tm.intersects_first(o[sel], d[sel])
            dt = time.perf_counter() - t
            theirs = k / dt
            hits = scene.raycaster.intersect(o[sel].astype(np.float32), d[sel].astype(np.float32))
            agree = float(np.mean(first == hits.face))
            line += (f"; trimesh {theirs:8.0f} rays/s ({k} rays); ratio "
                     f"{ours / theirs:.0f}x; same first face on {agree:.1%}")
        print(line)
        if o3d_scene is not None:
            ms_ours, ms_o3d = np.median(frame) * 1e3, np.median(peer) * 1e3
            print(f"{w}x{h}: open3d cast_rays (bare hits) {ms_o3d:6.1f} ms "
                  f"({n / np.median(peer) / 1e6:5.2f} Mrays/s, min {np.min(peer) * 1e3:.1f}, "
                  f"CPU {np.median(peer_cpu) * 1e3:.1f} ms); our full frame {ms_ours:6.1f} ms "
                  f"(min {np.min(frame) * 1e3:.1f}, CPU {np.median(frame_cpu) * 1e3:.1f} ms); "
                  f"speed ratio ours/open3d {ms_o3d / ms_ours:.2f}x (medians; mins "
                  f"{np.min(peer) / np.min(frame):.2f}x, CPU "
                  f"{np.median(peer_cpu) / np.median(frame_cpu):.2f}x); same first face on "
                  f"{np.mean(agree_o3d):.2%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
