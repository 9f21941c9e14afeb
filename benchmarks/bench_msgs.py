"""Benchmarks of the message layer.

1. Image conversion throughput (MB/s of pixel data) for 640x480 rgb8 and 32FC1, both
   directions: ``array_to_image`` (one copy into the message), ``image_to_array`` (a zero-copy
   view) and ``image_to_array`` of a row-padded image (a copy).
2. Cross-process latency of a 640x480 rgb8 image (publish -> subscriber callback), median
   and p90 over ~50 messages, with the shipped 16 MB shared-memory Fast DDS profile and
   without it (Fast DDS defaults). Publisher and subscriber are child processes.

Run: ``.venv/bin/python benchmarks/bench_msgs.py [--messages 50] [--skip-latency]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import uuid

import numpy as np

from ap_msgs_py import array_to_image, image_to_array


def _rate(fn, nbytes: int, min_time_s: float = 0.5) -> float:
    """MB/s of ``fn()`` over at least ``min_time_s`` (after one warm-up call)."""
    fn()
    n, start = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time_s and n >= 5:
            return n * nbytes / elapsed / 1e6


def bench_conversions() -> None:
    rng = np.random.default_rng(0)
    cases = {
        "rgb8": rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
        "32FC1": rng.uniform(0.1, 10.0, (480, 640)).astype(np.float32),
    }
    print("image conversion throughput, 640x480 (MB/s of pixel data)")
    print(f"  {'encoding':8s} {'array_to_image':>15s} {'image_to_array':>15s} "
          f"{'to_array padded':>16s} {'to_array big-end':>17s}")  # fmt: skip
    for enc, arr in cases.items():
        msg = array_to_image(arr, enc)
        row = msg.step
        padded = array_to_image(arr, enc, step=row + 64)
        big = array_to_image(arr, enc, bigendian=True)
        rates = [
            _rate(lambda a=arr, e=enc: array_to_image(a, e), arr.nbytes),
            _rate(lambda m=msg: image_to_array(m), arr.nbytes),
            _rate(lambda m=padded: image_to_array(m), arr.nbytes),
            _rate(lambda m=big: image_to_array(m), arr.nbytes),
        ]
        print(f"  {enc:8s} {rates[0]:15.0f} {rates[1]:15.0f} {rates[2]:16.0f} {rates[3]:17.0f}")
    print("  (image_to_array of a packed native image is a zero-copy view: its figure is the")
    print("   cost of validation and building the view, not of moving bytes)")


# ---------------------------------------------------------------- cross-process latency


def child(role: str, domain: int, topic: str, shared_memory: bool, count: int) -> None:
    """Run one side of the latency measurement (in a child process)."""
    from ap_msgs_py.runtime import configure_environment, qos

    configure_environment(domain_id=domain, shared_memory=shared_memory)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"bench_{role}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    deadline = time.monotonic() + 90.0
    out: dict[str, object] = {"role": role}
    try:
        if role == "pub":
            pub = node.create_publisher(Image, topic, qos("sensor"))
            arr = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            end_wait = time.monotonic() + 1.0  # let matching settle on both sides
            while time.monotonic() < end_wait:
                ex.spin_once(timeout_sec=0.05)
            for _ in range(count + 10):  # 10 warm-up messages
                msg = array_to_image(arr, "rgb8", time.time_ns(), "camera")
                pub.publish(msg)
                next_t = time.monotonic() + 0.1
                while time.monotonic() < next_t:
                    ex.spin_once(timeout_sec=max(0.0, next_t - time.monotonic()))
            out["sent"] = count + 10
        else:
            lat_ms: list[float] = []

            def on_image(msg: Image) -> None:
                now = time.time_ns()
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                lat_ms.append((now - stamp) / 1e6)

            node.create_subscription(Image, topic, on_image, qos("sensor"))
            while len(lat_ms) < count + 10 and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            out["latency_ms"] = lat_ms[10:]
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        ctx.try_shutdown()
    print(json.dumps(out), flush=True)


def measure_latency(shared_memory: bool, count: int, domain: int) -> list[float]:
    topic = f"/bench_msgs_{uuid.uuid4().hex[:10]}/image"
    args = [str(domain), topic, "1" if shared_memory else "0", str(count)]
    me = os.path.abspath(__file__)
    env = dict(os.environ)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # each child sets its own
    sub = subprocess.Popen([sys.executable, me, "--child", "sub", *args], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    pub = subprocess.Popen([sys.executable, me, "--child", "pub", *args], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        out, err = sub.communicate(timeout=120)
        if sub.returncode != 0:
            raise RuntimeError(f"subscriber failed:\n{err[-2000:]}")
        return json.loads(out.strip().splitlines()[-1])["latency_ms"]
    finally:
        for proc in (pub, sub):
            if proc.poll() is None:
                proc.kill()
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                pass


def bench_latency(count: int) -> None:
    domain = 1 + (os.getpid() + 53) % 100
    print(f"cross-process latency, 640x480 rgb8 ({count} messages at 10 Hz, ROS_DOMAIN_ID "
          f"{domain})")  # fmt: skip
    for label, shm in (("16 MB SHM profile", True), ("Fast DDS defaults", False)):
        lat = np.array(measure_latency(shm, count, domain))
        if lat.size == 0:
            print(f"  {label:18s} no messages received")
            continue
        print(f"  {label:18s} median {np.median(lat):7.2f} ms   p90 "
              f"{np.percentile(lat, 90):7.2f} ms   ({lat.size} received)")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=50, help="messages per latency run")
    parser.add_argument("--skip-latency", action="store_true", help="conversions only")
    parser.add_argument("--child", nargs=5, metavar=("ROLE", "DOMAIN", "TOPIC", "SHM", "N"),
                        help=argparse.SUPPRESS)  # fmt: skip
    args = parser.parse_args(argv)
    if args.child:
        role, domain, topic, shm, n = args.child
        child(role, int(domain), topic, shm == "1", int(n))
        return 0
    bench_conversions()
    if not args.skip_latency:
        bench_latency(args.messages)
    return 0


if __name__ == "__main__":
    sys.exit(main())
