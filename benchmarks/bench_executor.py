"""CPU per received message of rclpy's executors (Jazzy): multi-threaded, single, events.

Usage::

    python benchmarks/bench_executor.py [--topics 20] [--rate 200] [--seconds 5]
        [--payload 0]

One node subscribes to ``--topics`` topics; a publisher thread in the same process sends
``--rate`` messages per second on one of them (``nav_msgs/Odometry``, or a
``sensor_msgs/Image`` of ``--payload`` bytes). Each executor spins the subscriber for
``--seconds``; the process CPU time per received message is printed, less a run with no
executor (the publisher alone). The wake-up cost of Jazzy's Python executors grows with
the entities of the node (the recorder subscribes to about 20 topics), which is why the
launcher's monitor and recorder spin on ``ap_msgs_py.runtime.light_executor``.
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.qos import QoSProfile

from ap_msgs_py.runtime import configure_environment, light_executor

KINDS = ("none", "multi", "single", "events")


def _run(
    kind: str, n_topics: int, rate: float, seconds: float, payload: int
) -> tuple[int, float, str]:
    """(messages received, process CPU seconds, executor class) for one executor kind."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image

    context = Context()
    rclpy.init(context=context)
    pub_node = rclpy.create_node("bench_pub", context=context)
    sub_node = rclpy.create_node("bench_sub", context=context)
    cls = Image if payload > 0 else Odometry
    qos = QoSProfile(depth=50)
    pub = pub_node.create_publisher(cls, "/bench/t0", qos)
    received = [0]

    def on_message(_msg: object) -> None:
        received[0] += 1

    for i in range(n_topics):
        sub_node.create_subscription(cls, f"/bench/t{i}", on_message, qos)
    msg = cls()
    if payload > 0:
        msg.height, msg.width, msg.encoding, msg.step = 1, payload, "mono8", payload
        msg.data = bytes(payload)
    stop = threading.Event()

    def publish() -> None:
        period, due = 1.0 / rate, time.monotonic()
        while not stop.is_set():
            pub.publish(msg)
            due += period
            time.sleep(max(0.0, due - time.monotonic()))

    executor = {
        "none": lambda: SingleThreadedExecutor(context=context),
        "multi": lambda: MultiThreadedExecutor(num_threads=2, context=context),
        "single": lambda: SingleThreadedExecutor(context=context),
        "events": lambda: light_executor(context),
    }[kind]()
    if kind != "none":
        executor.add_node(sub_node)
    time.sleep(1.0)  # discovery
    sender = threading.Thread(target=publish, daemon=True)
    sender.start()
    warm = time.monotonic() + 1.0
    while time.monotonic() < warm:
        executor.spin_once(timeout_sec=0.05)
    n0, c0 = received[0], time.process_time()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    cpu, n = time.process_time() - c0, received[0] - n0
    stop.set()
    sender.join()
    executor.shutdown(timeout_sec=1.0)
    pub_node.destroy_node()
    sub_node.destroy_node()
    context.try_shutdown()
    return n, cpu, type(executor).__name__


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--topics", type=int, default=20, help="subscriptions of the node")
    p.add_argument("--rate", type=float, default=200.0, help="messages per second")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--payload", type=int, default=0,
                   help="bytes of an Image message (0: Odometry)")
    args = p.parse_args(argv)
    if args.topics < 1 or args.rate <= 0 or args.seconds <= 0 or args.payload < 0:
        p.error("--topics >= 1, --rate > 0, --seconds > 0 and --payload >= 0")
    configure_environment(domain_id=1 + os.getpid() % 100)
    kind = f"Image of {args.payload} B" if args.payload else "Odometry"
    print(f"{args.topics} subscriptions, {args.rate:g} msg/s on one, {kind}, "
          f"{args.seconds:g} s per executor")
    base = None
    for kind in KINDS:
        n, cpu, name = _run(kind, args.topics, args.rate, args.seconds, args.payload)
        if kind == "none":
            base = cpu
            print(f"publisher alone: {100 * cpu / args.seconds:.1f} % of a core")
            continue
        per = (cpu - (base or 0.0)) / max(n, 1)
        print(f"{name:22s}: {n} messages, {1e6 * per:7.0f} us of CPU per message "
              f"({100 * (cpu - (base or 0.0)) / args.seconds:.1f} % of a core)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
