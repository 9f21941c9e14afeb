"""Foxglove bridge: added latency of the 160x120 colour stream, and CPU with no client.

A publisher in this process sends 160x120 rgb8 images at 10 Hz (the default camera rate)
stamped with the wall clock; the bridge runs as its own process (as under explore.py); a
WebSocket client subscribes to the colour channel and measures receive time - stamp. Then the
client leaves and the bridge's CPU time is measured over an idle window (graph still live).

    .venv/bin/python benchmarks/bench_bridge.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

GOAL_LATENCY_MS = 50.0
GOAL_IDLE_CPU = 0.10


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _measure(port: int, seconds: float) -> list[float]:
    import websockets

    lat: list[float] = []
    async with websockets.connect(f"ws://127.0.0.1:{port}", max_size=None,
                                  subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        chan = None
        while chan is None:
            raw = await ws.recv()
            msg = json.loads(raw) if isinstance(raw, str) else {}
            if msg.get("op") == "advertise":
                chan = next((c["id"] for c in msg["channels"]
                             if c["topic"] == "/camera/color/image_raw"), None)
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": 1, "channelId": chan}]}))
        end = time.time() + seconds
        while time.time() < end:
            msg = await ws.recv()
            if isinstance(msg, bytes) and msg[0] == 1:
                now = time.time_ns()
                payload = msg[13:]
                # CDR: 4-byte encapsulation header, then Header.stamp (int32 sec, uint32 nsec).
                sec, nsec = struct.unpack_from("<iI", payload, 4)
                lat.append((now - (sec * 10**9 + nsec)) / 1e6)
    return lat


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    from ap_msgs_py.runtime import configure_environment

    configure_environment(domain_id=200 + os.getpid() % 30)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from ap_msgs_py.image import array_to_image
    from ap_msgs_py.runtime import qos

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bridge = subprocess.Popen([sys.executable, "-m", "launch_scripts.foxglove_bridge",
                               "--port", str(port)], cwd=REPO, stdout=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_bridge_pub", context=ctx)
    pub = node.create_publisher(Image, "/camera/color/image_raw", qos("sensor"))
    rgb = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)

    def tick() -> None:
        pub.publish(array_to_image(rgb, "rgb8", time.time_ns(), "camera_optical_frame"))

    node.create_timer(0.1, tick)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        assert bridge.stdout is not None
        bridge.stdout.readline()  # serving ...
        time.sleep(2.0)  # discovery
        lat = asyncio.run(_measure(port, args.seconds))
        time.sleep(1.0)
        c0, t0 = _cpu_s(bridge.pid), time.monotonic()
        time.sleep(args.seconds)
        idle = (_cpu_s(bridge.pid) - c0) / (time.monotonic() - t0)
    finally:
        stop.set()
        spinner.join(timeout=2)
        bridge.send_signal(2)
        bridge.wait(timeout=20)
        node.destroy_node()
        ctx.try_shutdown()
    med = float(np.median(lat)) if lat else float("nan")
    rate = len(lat) / args.seconds
    print(f"colour 160x120 via bridge: {rate:.1f} Hz received (10 Hz sent), added latency "
          f"median {med:.1f} ms, p95 {np.percentile(lat, 95) if lat else float('nan'):.1f} ms "
          f"(goal <= {GOAL_LATENCY_MS:.0f} ms)")
    print(f"bridge CPU with no client: {100 * idle:.1f} % of one core "
          f"(goal <= {100 * GOAL_IDLE_CPU:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
