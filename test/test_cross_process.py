"""Two real processes exchange a 640x480 rgb8 image over ROS 2.

The publisher and the subscriber are separate child processes started with
``sys.executable -c``; each calls ``ap_msgs_py.runtime.configure_environment`` with a domain
id chosen for this test (and a topic name unique to it), so nothing crosses over from other
runs. Children are killed in ``finally``; every wait is bounded.
"""

import json
import os
import subprocess
import sys
import textwrap
import uuid

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CHILD = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from ap_msgs_py.runtime import configure_environment, qos
    role, domain, topic = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    deadline_s = float(sys.argv[4])
    configure_environment(domain_id=domain)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from ap_msgs_py import array_to_image, image_to_array, stamp_to_ns

    def pattern(seq):
        img = (np.arange(480 * 640 * 3, dtype=np.int64) % 251).astype(np.uint8)
        return np.roll(img, seq).reshape(480, 640, 3)

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(role, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + deadline_s
    result = {"role": role}
    try:
        if role == "pub":
            pub = node.create_publisher(Image, topic, qos("sensor"))
            seq = 1
            while time.monotonic() < end:
                pub.publish(array_to_image(pattern(seq), "rgb8", seq, "camera"))
                seq += 1
                ex.spin_once(timeout_sec=0.05)
        else:
            got = []
            node.create_subscription(Image, topic, got.append, qos("sensor"))
            while not got and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            if got:
                msg = got[0]
                seq = stamp_to_ns(msg.header.stamp)
                arr = image_to_array(msg)
                result.update(
                    received=True,
                    seq=seq,
                    shape=list(arr.shape),
                    encoding=msg.encoding,
                    frame_id=msg.header.frame_id,
                    equal=bool(np.array_equal(arr, pattern(seq))),
                )
            else:
                result["received"] = False
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        ctx.try_shutdown()
    print(json.dumps(result), flush=True)
    """
)


def _spawn(role: str, domain: int, topic: str, deadline_s: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, role, str(domain), topic, str(deadline_s)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )


def test_image_crosses_processes():
    # A domain distinct from the session fixture's (1 + pid % 100) and a unique topic.
    domain = 1 + (os.getpid() + 37) % 100
    topic = f"/xproc_test_{uuid.uuid4().hex[:12]}/image"
    sub = _spawn("sub", domain, topic, 40.0)
    pub = _spawn("pub", domain, topic, 45.0)
    try:
        out, err = sub.communicate(timeout=60)
        assert sub.returncode == 0, err[-3000:]
        result = json.loads(out.strip().splitlines()[-1])
        assert result["received"], f"no image within 40 s; subscriber stderr:\n{err[-3000:]}"
        assert result["shape"] == [480, 640, 3]
        assert result["encoding"] == "rgb8" and result["frame_id"] == "camera"
        assert result["seq"] >= 1 and result["equal"]
    finally:
        for proc in (pub, sub):
            if proc.poll() is None:
                proc.kill()
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                pass
