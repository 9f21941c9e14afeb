"""Load benchmark: a mapper process under camera frames at 4x and render requests at 10x.

    python benchmarks/bench_load.py [--profile default] [--minutes 10] [--frame-factor 4]
                                    [--render-factor 10] [--warmup-s 60]

Starts ``python -m ap_mapper`` with the profile's parameters (default apartment bounds) and,
in this process, a load node that publishes pre-rendered frames of the default apartment
(colour, depth, class image, pose, fresh stamps) at ``frame_factor`` x the profile's frame
rate while flying (``camera_rate_hz`` x ``time_scale`` wall frames per second) and render
requests of one planning round (``n_candidates`` x ``n_views`` + 24 reference views) at
``render_factor`` x one per planning iteration (``--iteration-s``, 14 s for the default
profile in docs/benchmarks.md). Prints, every 10 s, the mapper's RSS and counters; at the
end: render latency percentiles (request to reply), requests sent / answered / dropped by
the mapper's reason (invalid, stale, queue full) / unanswered, frames published / received /
integrated, synchronizer dropped / pending, how fresh the mapper's diagnostics were, every
RSS sample, and RSS after warm-up vs its range afterwards (bounded: within 10 %). Warm-up
ends at ``--warmup-s`` or when the keyframe store is full (``max_keyframes``: its growth up
to there is legitimate), whichever is later. Exit status 1 when RSS leaves the 10 % band.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv: list[str] | None = None) -> int:  # noqa: PLR0915 - one linear script
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profile", default="default")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--frame-factor", type=float, default=4.0)
    p.add_argument("--render-factor", type=float, default=10.0)
    p.add_argument("--iteration-s", type=float, default=14.0,
                   help="planning iteration of the profile, seconds (render request period)")
    p.add_argument("--warmup-s", type=float, default=60.0, help="RSS reference taken after")
    p.add_argument("--sample-s", type=float, default=10.0)
    p.add_argument("--domain-id", type=int, default=None, help="default: random 101..232")
    p.add_argument("--mapper-param", action="append", default=[], metavar="NAME=VALUE",
                   help="override one mapper parameter (YAML value), e.g. "
                   "malloc_trim_period_s=0; repeatable")
    args = p.parse_args(argv)
    if args.domain_id is None:
        from ap_msgs_py.environment import claim_domain

        args.domain_id = claim_domain()

    from ap_msgs_py.runtime import configure_environment

    configure_environment(domain_id=args.domain_id)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2

    from ap_msgs_py import topics
    from ap_msgs_py.camera import CameraModel, model_to_camera_info
    from ap_msgs_py.diagnostics import diagnostics_to_figures
    from ap_msgs_py.geometry import matrices_to_pose_array, matrix_to_pose_stamped
    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.runtime import qos, stamp_to_ns
    from ap_sim.camera import RaycastCamera, intrinsics_from_hfov
    from ap_sim.ground_truth import test_viewpoints
    from ap_sim.loaders import load_scene
    from launch_scripts.explore import load_profile, node_parameters, write_params_file

    profile = load_profile(args.profile)
    sim, plan = profile["sim"], profile["planner"]
    frame_hz = args.frame_factor * float(sim.get("camera_rate_hz", 2.0)) * float(
        sim.get("time_scale", 1.0))
    render_hz = args.render_factor / args.iteration_s
    sampling = plan.get("sampling") or {}
    n_views = int(sampling.get("n_candidates", 10)) * int(sampling.get("n_views", 8)) + 24
    n_views = min(n_views, int(profile["mapper"].get("max_views", 400)))
    scene = load_scene("0")
    w, h = int(sim.get("width", 160)), int(sim.get("height", 120))
    K = intrinsics_from_hfov(w, h, np.deg2rad(float(sim.get("hfov_deg", 90.0))))
    cam = RaycastCamera(scene, w, h, K)
    poses = test_viewpoints(scene, 1.5).poses
    frames = [cam.render(T) for T in poses[:16]]
    tmp = Path(tempfile.mkdtemp(prefix="bench_load-"))
    params = node_parameters(profile, scene_spec="0", bounds=scene.bounds,
                             n_classes=len(scene.class_names), planner="pi", seed=0,
                             run_dir=tmp)
    params["ap_mapper"]["checkpoint_period_s"] = 0.0
    for item in args.mapper_param:
        import yaml

        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--mapper-param wants NAME=VALUE, got {item!r}")
        params["ap_mapper"][name.strip()] = yaml.safe_load(value)
    pfile = write_params_file(tmp / "params.yaml", params)
    mapper = subprocess.Popen(
        [sys.executable, "-m", "ap_mapper", "--ros-args", "--params-file", str(pfile)],
        stdout=open(tmp / "mapper.log", "wb"), stderr=subprocess.STDOUT,  # noqa: SIM115
        env=dict(os.environ),
    )
    print(f"bench_load: profile {args.profile}, frames {w}x{h} at {frame_hz:.1f} Hz "
          f"({args.frame_factor:g}x), render requests of {n_views} views at {render_hz:.2f} Hz "
          f"({args.render_factor:g}x), {args.minutes:g} min; mapper pid {mapper.pid}, "
          f"log {tmp / 'mapper.log'}; mapper parameters overridden: "
          f"{args.mapper_param or 'none'}; MALLOC_* environment: "
          f"{ {k: v for k, v in os.environ.items() if k.startswith('MALLOC_')} or 'none'}",
          flush=True)

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_load", context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    sensor = qos("sensor")
    pubs = {k: node.create_publisher(Image, t, sensor) for k, t in
            (("color", topics.COLOR), ("depth", topics.DEPTH), ("semantic", topics.SEMANTIC))}
    pose_pub = node.create_publisher(PoseStamped, topics.CAMERA_POSE, sensor)
    info_pub = node.create_publisher(CameraInfo, topics.CAMERA_INFO, qos("latched"))
    req_pub = node.create_publisher(PoseArray, topics.RENDER_VIEWS, qos("reliable"))
    sent: dict[int, float] = {}
    latencies: list[float] = []
    figures: dict[str, str] = {}
    diag_times: list[float] = []
    diag_stamps: list[float] = []

    def on_reply(msg: PointCloud2) -> None:
        t0 = sent.pop(stamp_to_ns(msg.header.stamp), None)
        if t0 is not None:
            latencies.append(time.monotonic() - t0)

    def on_diag(msg: DiagnosticArray) -> None:
        fig = diagnostics_to_figures(msg).get("ap_mapper")
        if fig:
            figures.update(fig)
            diag_times.append(time.monotonic())
            diag_stamps.append(stamp_to_ns(msg.header.stamp) * 1e-9)

    node.create_subscription(PointCloud2, topics.RENDER_INFO, on_reply, qos("reliable"))
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos("reliable"))
    model = CameraModel(w, h, K)
    rng = np.random.default_rng(0)
    view_poses = poses[rng.integers(len(poses), size=n_views)]
    published = requests = 0
    rss: list[tuple[float, float]] = []
    full_at: float | None = None
    max_kf = int(params["ap_mapper"].get("max_keyframes", 500))
    code = 0
    try:
        deadline = time.monotonic() + 120
        while "train_steps" not in figures and time.monotonic() < deadline:
            info_pub.publish(model_to_camera_info(model, node.get_clock().now().to_msg(),
                                                  "camera"))
            ex.spin_once(timeout_sec=0.2)
            if mapper.poll() is not None:
                raise SystemExit(f"mapper exited with {mapper.returncode}; see its log")
        t_start = time.monotonic()
        end = t_start + 60.0 * args.minutes
        next_frame = next_req = t_start
        next_sample = t_start + args.sample_s
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_frame:
                f = frames[published % len(frames)]
                stamp = node.get_clock().now().to_msg()
                pubs["color"].publish(array_to_image(f.rgb, "rgb8", stamp, "camera"))
                pubs["depth"].publish(array_to_image(f.depth, "32FC1", stamp, "camera"))
                pubs["semantic"].publish(array_to_image(f.semantic, "mono16", stamp, "camera"))
                pose_pub.publish(matrix_to_pose_stamped(poses[published % len(frames)],
                                                        stamp, "map"))
                published += 1
                next_frame += 1.0 / frame_hz
            if now >= next_req:
                rid = node.get_clock().now().nanoseconds
                sent[rid] = now
                req_pub.publish(matrices_to_pose_array(view_poses, rid, "map"))
                requests += 1
                next_req += 1.0 / render_hz
            if full_at is None and int(figures.get("keyframes", 0)) >= max_kf:
                full_at = now - t_start
            if now >= next_sample:
                r = _rss_mib(mapper.pid)
                rss.append((now - t_start, r))
                print(f"t {now - t_start:6.0f} s | mapper RSS {r:7.1f} MiB | frames pub "
                      f"{published} integrated {figures.get('frames', '-')} keyframes "
                      f"{figures.get('keyframes', '-')} dropped {figures.get('dropped', '-')} | "
                      f"requests {requests} replies {len(latencies)} | steps "
                      f"{figures.get('train_steps', '-')}", flush=True)
                next_sample += args.sample_s
            if mapper.poll() is not None:
                raise SystemExit(f"mapper exited with {mapper.returncode}; see its log")
            ex.spin_once(timeout_sec=max(0.0, min(next_frame, next_req) - time.monotonic()))
        t_run = max(time.monotonic() - t_start, 1e-9)
        grace = time.monotonic() + 10.0  # replies to the last requests
        while sent and time.monotonic() < grace:
            ex.spin_once(timeout_sec=0.1)
        last = time.monotonic() + 1.0  # the mapper's counters after the grace period
        while time.monotonic() < last:
            ex.spin_once(timeout_sec=0.1)
    finally:
        mapper.terminate()
        try:
            mapper.wait(timeout=15)
        except subprocess.TimeoutExpired:
            mapper.kill()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        context.try_shutdown()

    lat = np.asarray(latencies)
    print("\nbench_load figures (CPU shared with other work: latencies are upper bounds)")
    if len(lat):
        p50, p90, p99 = np.percentile(lat, [50, 90, 99])
        print(f"  render latency (request to reply): p50 {p50:.2f} s, p90 {p90:.2f} s, p99 "
              f"{p99:.2f} s, max {lat.max():.2f} s ({len(lat)} replies); mapper render time "
              f"mean {figures.get('render_s_mean', '-')} s (snapshot to reply)")
    else:
        print("  render latency: no replies")
    dropped = {k: figures.get(f"dropped_requests_{k}", "-")
               for k in ("invalid", "stale", "queue_full", "failed")}
    n_dropped = sum(int(v) for v in dropped.values() if v != "-")
    print(f"  render requests: {requests} sent at {render_hz:.2f} Hz, mapper received "
          f"{figures.get('requests_received', '-')}, answered "
          f"{figures.get('requests_answered', '-')} ({len(lat)} replies here), dropped "
          f"{n_dropped} (stale {dropped['stale']}, queue full {dropped['queue_full']}, "
          f"invalid {dropped['invalid']}, failed {dropped['failed']}), queued at the end "
          f"{figures.get('render_queue', '-')}, unanswered {requests - len(lat) - n_dropped}")
    received = figures.get("obs_received", "-")
    frames_rx = int(received) // 4 if received != "-" else "-"
    print(f"  frames: {published} published at {frame_hz:.1f} Hz ({4 * published} messages), "
          f"mapper received {received} messages (~{frames_rx} frames), integrated "
          f"{figures.get('frames', '-')} frames ("
          f"{int(figures.get('frames', 0)) / t_run:.1f}/s), keyframes "
          f"{figures.get('keyframes', '-')} of {max_kf} (full at "
          f"{'-' if full_at is None else f'{full_at:.0f} s'}), sync dropped "
          f"{figures.get('obs_dropped', '-')}, pending {figures.get('obs_pending', '-')}, "
          f"frames dropped {figures.get('dropped', '-')} (of them with the ingestion queue "
          f"full: {figures.get('frames_overflow', '-')})")
    steps = int(figures.get("train_steps", 0))
    print(f"  training: {steps} steps in {t_run:.0f} s ({steps / t_run:.2f}/s overall); "
          f"malloc_arena_max {figures.get('malloc_arena_max', '-')}")
    if len(diag_times) > 1:
        gaps = np.diff(diag_times)
        sgaps = np.diff(diag_stamps)
        print(f"  mapper diagnostics: {len(diag_times)} messages, gap p50 {np.median(gaps):.2f}"
              f" s, max {gaps.max():.2f} s (as received); between their stamps p50 "
              f"{np.median(sgaps):.2f} s, max {sgaps.max():.2f} s (as published)")
        long = [(diag_times[i] - t_start, g) for i, g in enumerate(gaps) if g > 5.0]
        if long:
            print("  diagnostics gaps over 5 s (received; s into the run: gap): "
                  + ", ".join(f"{t:.0f}: {g:.1f}" for t, g in long))
    print("  RSS samples (s: MiB): " + ", ".join(f"{t:.0f}: {r:.1f}" for t, r in rss))
    warm = max(args.warmup_s, full_at if full_at is not None else 0.0)
    after = [r for t, r in rss if t >= warm]
    if after:
        ref = after[0]
        dev = max(abs(r - ref) for r in after) / ref * 100
        ok = dev <= 10.0
        print(f"  RSS after warm-up ({warm:.0f} s: --warmup-s {args.warmup_s:.0f}, keyframe "
              f"store full at {'-' if full_at is None else f'{full_at:.0f} s'}): {ref:.1f} MiB;"
              f" band {0.9 * ref:.1f}..{1.1 * ref:.1f} MiB; range {min(after):.1f}.."
              f"{max(after):.1f} MiB over {len(after)} samples; max deviation {dev:.1f} % "
              f"({'within' if ok else 'OUTSIDE'} 10 %)")
        code = 0 if ok else 1
    else:
        print("  RSS: run longer than the warm-up for the RSS check")
    return code


if __name__ == "__main__":
    sys.exit(main())
