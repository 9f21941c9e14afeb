"""Replay: bag -> original topics, pacing, topic filter, truncated and corrupt bags."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from launch_scripts.recorder import BagRecorder
from launch_scripts.replay import (
    BagReadError,
    bag_topics,
    locate_damage,
    main,
    read_bag,
    replay,
)

pytestmark = pytest.mark.ros

N_IMG = 12
IMG_SHAPE = (120, 160, 3)  # 57.6 kB per image: 12 of them span several 1 MiB MCAP chunks


def _image(i: int):
    from sensor_msgs.msg import Image

    arr = np.full(IMG_SHAPE, i, dtype=np.uint8)
    msg = Image(height=IMG_SHAPE[0], width=IMG_SHAPE[1], encoding="rgb8",
                step=IMG_SHAPE[1] * 3, data=arr.tobytes())
    msg.header.stamp.sec = 1000 + i
    return msg


def _pose(i: int):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.stamp.sec = 1000 + i
    msg.pose.position.x = float(i)
    msg.pose.orientation.w = 1.0
    return msg


def write_bag(path, n_img=N_IMG, big=False, dt_ns=50_000_000):
    """A bag of n_img images and poses, dt_ns apart (images 16x larger if big)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    bag = BagRecorder(path)
    bag.add_topic("/camera/color/image_raw", "sensor_msgs/msg/Image")
    bag.add_topic("/camera/pose", "geometry_msgs/msg/PoseStamped")
    for i in range(n_img):
        img = _image(i)
        if big:
            img = Image(height=480, width=640, encoding="rgb8", step=1920,
                        data=np.full((480, 640, 3), i, np.uint8).tobytes())
            img.header.stamp.sec = 1000 + i
        t = 1_000_000_000 + i * dt_ns
        assert bag.put("/camera/color/image_raw", t, serialize_message(img))
        assert bag.put("/camera/pose", t + 1, serialize_message(_pose(i)))
    return bag.close()


class _Sink:
    def __init__(self, context, executor, topics):
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from sensor_msgs.msg import Image

        self.node = Node("sink", context=context)
        self.got: dict[str, list] = {t: [] for t in topics}
        types = {"/camera/color/image_raw": Image, "/camera/pose": PoseStamped}
        for t in topics:
            self.node.create_subscription(types[t], t, self.got[t].append, 50)
        executor.add_node(self.node)


def test_replay_as_fast_as_possible_reproduces_the_bag(ros_ctx, tmp_path):
    context, executor = ros_ctx
    write_bag(tmp_path / "bag")
    topics = {t.name: t for t in bag_topics(tmp_path / "bag")}
    assert topics["/camera/pose"].count == N_IMG
    assert topics["/camera/color/image_raw"].msgtype == "sensor_msgs/msg/Image"
    sink = _Sink(context, executor, ["/camera/color/image_raw", "/camera/pose"])
    stats = replay(tmp_path / "bag", context=context, executor=executor, rate=None,
                   wait_for_subscribers_s=5.0)
    assert stats.messages == 2 * N_IMG and stats.loops == 1 and stats.ack_timeouts == 0
    from ap_msgs_py.runtime import spin_until

    assert spin_until(executor, lambda: all(len(v) == N_IMG for v in sink.got.values()), 5.0)
    imgs = sink.got["/camera/color/image_raw"]
    assert [m.header.stamp.sec for m in imgs] == [1000 + i for i in range(N_IMG)]
    for i, m in enumerate(imgs):
        arr = np.frombuffer(bytes(m.data), np.uint8).reshape(IMG_SHAPE)
        assert (arr == i).all()
    assert [m.pose.position.x for m in sink.got["/camera/pose"]] == list(map(float, range(N_IMG)))


def test_replay_rate_and_topic_filter(ros_ctx, tmp_path):
    context, executor = ros_ctx
    write_bag(tmp_path / "bag", n_img=6, dt_ns=100_000_000)  # 0.5 s of recording
    sink = _Sink(context, executor, ["/camera/pose"])
    t0 = time.monotonic()
    stats = replay(tmp_path / "bag", context=context, executor=executor, rate=2.0,
                   topics=["/camera/pose"], wait_for_subscribers_s=5.0)
    wall = time.monotonic() - t0
    assert stats.counts == {"/camera/pose": 6}
    # 0.5 s recorded at rate 2 -> 0.25 s between the first and last publish.
    assert 0.2 <= stats.wall_s <= 0.6, stats.wall_s
    assert wall >= 0.2
    from ap_msgs_py.runtime import spin_until

    assert spin_until(executor, lambda: len(sink.got["/camera/pose"]) == 6, 5.0)
    with pytest.raises(BagReadError, match="no topics"):
        replay(tmp_path / "bag", context=context, topics=["/nope"], wait_for_subscribers_s=0)


def test_truncated_bag_names_file_and_offset(tmp_path, capsys):
    write_bag(tmp_path / "bag", n_img=6, big=True)  # 6 x 921 kB: several chunks
    mcap = tmp_path / "bag" / "bag.mcap"
    assert locate_damage(mcap) is None
    size = mcap.stat().st_size
    with mcap.open("r+b") as f:
        f.truncate(int(size * 0.6))
    damage = locate_damage(mcap)
    assert damage is not None and "truncated" in damage.reason
    assert 0 < damage.offset < size * 0.6
    assert 0 < damage.messages_before < 12
    with pytest.raises(BagReadError) as info:
        list(read_bag(tmp_path / "bag"))
    err = info.value
    assert err.offset == damage.offset and str(mcap) in str(err)
    assert f"byte offset {damage.offset}" in str(err)
    # The command line reports it and exits 2 without starting ROS.
    assert main([str(tmp_path / "bag"), "--as-fast-as-possible"]) == 2
    assert f"byte offset {damage.offset}" in capsys.readouterr().err


def test_corrupt_message_record_is_located(tmp_path):
    write_bag(tmp_path / "bag", n_img=4)
    mcap = tmp_path / "bag" / "bag.mcap"
    data = bytearray(mcap.read_bytes())
    # Find the third message record inside the first (uncompressed) chunk and break its length.
    chunk = data.index(b"\x06", 8)
    body = chunk + 9
    (clen,) = struct.unpack_from("<I", data, body + 28)
    p = body + 32 + clen + 8
    seen = 0
    while True:
        op, length = data[p], struct.unpack_from("<Q", data, p + 1)[0]
        if op == 0x05:
            seen += 1
            if seen == 3:
                break
        p += 9 + length
    struct.pack_into("<Q", data, p + 1, 2**40)
    mcap.write_bytes(bytes(data))
    damage = locate_damage(mcap)
    assert damage is not None and damage.offset == p and damage.messages_before == 2
    with pytest.raises(BagReadError, match=f"byte offset {p} "):
        list(read_bag(tmp_path / "bag"))


def test_missing_bag_and_missing_metadata(tmp_path):
    with pytest.raises(BagReadError, match="does not exist"):
        bag_topics(tmp_path / "nope")
    write_bag(tmp_path / "bag", n_img=2)
    (tmp_path / "bag" / "metadata.yaml").unlink()
    with pytest.raises(BagReadError, match="metadata.yaml' is missing"):
        bag_topics(tmp_path / "bag")
    # The storage file alone is still readable.
    msgs = list(read_bag(tmp_path / "bag" / "bag.mcap"))
    assert [m.topic for m in msgs] == ["/camera/color/image_raw", "/camera/pose"] * 2
    assert [m.index for m in msgs] == [0, 1, 2, 3]
