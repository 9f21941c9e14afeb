"""The Foxglove bridge end to end: a tiny exploration with --foxglove, a WebSocket client,
a client that misbehaves and vanishes mid-stream, the /tf in the recorded bag, bad input."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = [pytest.mark.ros, pytest.mark.slow]
websockets = pytest.importorskip("websockets")

REPO = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_JAZZY)
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
COLOR = "/camera/color/image_raw"
RENDERED = "/mapper/render/image/color"
REQUIRED = {COLOR, "/camera/depth/image_raw", "/camera/camera_info", "/mapper/occupancy",
            "/planner/path", "/tf"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _message_frame(data: bytes) -> tuple[int, int, bytes]:
    """Binary server frame: opcode 1, u32 subscription id, u64 log time, payload."""
    assert data[0] == 1, f"unexpected binary opcode {data[0]}"
    sub_id, log_time = struct.unpack_from("<IQ", data, 1)
    return sub_id, log_time, data[13:]


async def _connect(port: int, deadline: float):
    while True:
        try:
            return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                            max_size=None, open_timeout=5)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.5)


async def _advertised(ws, need: set[str], deadline: float) -> dict[str, dict]:
    channels: dict[str, dict] = {}
    while not need <= set(channels):
        if time.monotonic() > deadline:
            pytest.fail(f"channels {sorted(need - set(channels))} never advertised; "
                        f"got {sorted(channels)}")
        try:
            msg = await asyncio.wait_for(ws.recv(), timeout=2.0)
        except TimeoutError:
            continue
        if isinstance(msg, str):
            op = json.loads(msg)
            if op["op"] == "advertise":
                channels.update({c["topic"]: c for c in op["channels"]})
            elif op["op"] == "unadvertise":
                gone = set(op["channelIds"])
                channels = {t: c for t, c in channels.items() if c["id"] not in gone}
    return channels


async def _receive(ws, subs: dict[int, str], want: set[str], deadline: float):
    got: dict[str, bytes] = {}
    while not want <= set(got):
        if time.monotonic() > deadline:
            pytest.fail(f"no message on {sorted(want - set(got))}")
        try:
            msg = await asyncio.wait_for(ws.recv(), timeout=2.0)
        except TimeoutError:
            continue
        if isinstance(msg, bytes) and msg[0] == 1:
            sub_id, _t, payload = _message_frame(msg)
            got.setdefault(subs[sub_id], payload)
    return got


async def _misbehave(port: int, channels: dict[str, dict]) -> None:
    """A client that sends garbage, floods subscriptions and vanishes mid-message."""
    ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                  max_size=None)
    ids = [c["id"] for c in channels.values()]
    try:
        await ws.send("{not json")
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": 1, "channelId": 99999}]}))
        for k in range(300):  # every channel, 300 times over, never reading
            subs = [{"id": 1000 + k * len(ids) + j, "channelId": c} for j, c in enumerate(ids)]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        await ws.send(b"\xff\x00garbage")
        await asyncio.sleep(1.0)  # messages are streaming to it now
    except (websockets.exceptions.ConnectionClosed, OSError):
        pass  # the server may hang up on it first: also fine
    ws.transport.abort()  # gone, no close frame, mid-stream


async def _client_session(port: int, deadline: float) -> dict:
    ws = await _connect(port, deadline)
    try:
        assert ws.subprotocol in SUBPROTOCOLS
        info = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
        assert info["op"] == "serverInfo" and "cdr" in info.get("supportedEncodings", [])
        channels = await _advertised(ws, REQUIRED | {RENDERED}, deadline)
        for c in channels.values():
            assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg")
        # Watching the mapper's rendered image makes the bridge request renders of the
        # newest camera pose (none are requested otherwise).
        subs = {1: COLOR, 2: "/tf", 3: "/mapper/occupancy", 4: RENDERED}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
        first = await _receive(ws, subs, set(subs.values()), deadline)
        await _misbehave(port, channels)
        # The well-behaved client keeps receiving the live stream afterwards (/tf flows at
        # the camera rate even while the quadrotor hovers between trajectories).
        after = await _receive(ws, subs, {"/tf"}, time.monotonic() + 60)
        return {"channels": channels, "first": first, "after": after}
    finally:
        await ws.close()


@pytest.fixture(scope="module")
def bridged_run(tmp_path_factory, ros_env):
    out = tmp_path_factory.mktemp("fox") / "run"
    port = _free_port()
    log = out.parent / "explore.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # The run must outlast the client (the tiny profile's two iterations take ~15 s, about
    # what the client needs): it gets many iterations, its termination rule is off (with
    # faster renders the tiny run's rule fired after ~120 s, before a slow client was
    # done), and the test stops it with Ctrl-C once the client is done, as a user would.
    profile = yaml.safe_load((REPO / "launch_scripts" / "profiles" / "tiny.yaml").read_text())
    profile.setdefault("planner", {}).setdefault("information", {})["patience"] = 1_000_000
    profile_path = out.parent / "tiny_no_rule.yaml"
    profile_path.write_text(yaml.safe_dump(profile))
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "launch_scripts.explore", "--profile", str(profile_path),
             "--scene", "0", "--out", str(out), "--no-eval", "--foxglove", str(port),
             "--max-iterations", "1000", "--max-wall", "400"],
            cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT,
        )
        try:
            result = asyncio.run(_client_session(port, time.monotonic() + 150))
            running = proc.poll() is None
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=60)
    return {"rc": rc, "running": running, "out": out, "port": port, "log": log.read_text(),
            **result}


def test_live_view_serves_channels_and_decodable_images(bridged_run) -> None:
    r = bridged_run
    assert f"foxglove: ws://127.0.0.1:{r['port']}" in r["log"]
    ch = r["channels"]
    assert ch[COLOR]["schemaName"] == "sensor_msgs/msg/Image"
    assert ch["/tf"]["schemaName"] == "tf2_msgs/msg/TFMessage"
    assert ch["/mapper/occupancy"]["schemaName"] == "nav_msgs/msg/OccupancyGrid"
    for payload in (r["first"][COLOR], r["after"].get(COLOR, r["first"][COLOR])):
        img = TS.deserialize_cdr(payload, "sensor_msgs/msg/Image")
        assert (img.width, img.height, img.encoding) == (32, 24, "rgb8")
        assert img.header.frame_id == "camera_optical_frame" and len(img.data) == 32 * 24 * 3
    tf = TS.deserialize_cdr(r["first"]["/tf"], "tf2_msgs/msg/TFMessage")
    assert ("map", "base_link") in {(t.header.frame_id, t.child_frame_id) for t in tf.transforms}
    rendered = TS.deserialize_cdr(r["first"][RENDERED], "sensor_msgs/msg/Image")
    assert rendered.encoding == "rgb8" and rendered.width > 0
    assert len(rendered.data) == rendered.width * rendered.height * 3
    grid = TS.deserialize_cdr(r["first"]["/mapper/occupancy"], "nav_msgs/msg/OccupancyGrid")
    assert grid.info.width > 0 and grid.header.frame_id == "map"


def test_a_misbehaving_client_changes_nothing_and_the_bridge_stops_cleanly(bridged_run) -> None:
    r = bridged_run
    assert r["running"], "the run ended before the client was done: " + r["log"][-3000:]
    assert r["rc"] == 130, r["log"][-3000:]  # Ctrl-C: the launcher's status for it
    assert "stop reason: interrupted" in r["log"]
    assert "'foxglove_bridge': 0" in r["log"]  # SIGINT from the launcher, exit status 0
    assert "warning: the Foxglove bridge stopped" not in r["log"]
    metrics = r["out"] / "bag_stats.txt"
    assert metrics.exists()


def _bag_messages(bag: Path, topics: set[str]) -> dict[str, list]:
    out: dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _t, raw in reader.messages(connections=conns):
            out[conn.topic].append((conn.msgtype, reader.deserialize(raw, conn.msgtype)))
    return out


def test_recorded_bag_has_tf_chain_matching_the_camera_pose(bridged_run) -> None:
    msgs = _bag_messages(bridged_run["out"] / "bag", {"/tf", "/camera/pose", "/diagnostics"})
    assert msgs["/tf"], "no /tf in the bag"
    assert {m[0] for m in msgs["/tf"]} == {"tf2_msgs/msg/TFMessage"}
    from scipy.spatial.transform import Rotation

    def matrix(translation, rotation) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat([rotation.x, rotation.y, rotation.z, rotation.w]
                                       ).as_matrix()
        m[:3, 3] = [translation.x, translation.y, translation.z]
        return m

    def ns(stamp) -> int:
        return stamp.sec * 10**9 + stamp.nanosec

    chains: dict[int, dict[tuple[str, str], np.ndarray]] = {}
    for _type, msg in msgs["/tf"]:
        for t in msg.transforms:
            chains.setdefault(ns(t.header.stamp), {})[(t.header.frame_id, t.child_frame_id)] = (
                matrix(t.transform.translation, t.transform.rotation))
    edges = {e for c in chains.values() for e in c}
    assert edges == {("map", "base_link"), ("base_link", "camera_link"),
                     ("camera_link", "camera_optical_frame")}
    poses = {ns(m.header.stamp): matrix(m.pose.position, m.pose.orientation)
             for _type, m in msgs["/camera/pose"]}
    checked = 0
    for stamp, T_map_opt in poses.items():
        c = chains.get(stamp)
        if c is None or len(c) != 3:
            continue
        chain = (c[("map", "base_link")] @ c[("base_link", "camera_link")]
                 @ c[("camera_link", "camera_optical_frame")])
        np.testing.assert_allclose(chain, T_map_opt, atol=1e-6)
        checked += 1
    assert checked >= 0.8 * len(poses) > 0
    # The bridge's counters (drops per channel) were on /diagnostics during the run.
    names = {s.name for _type, m in msgs["/diagnostics"] for s in m.status}
    assert "foxglove_bridge" in names
    keys = {kv.key for _type, m in msgs["/diagnostics"] for s in m.status
            if s.name == "foxglove_bridge" for kv in s.values}
    assert {"forwarded", "dropped", "bad_input", "clients"} <= keys


def test_port_in_use_is_refused_naming_the_port(tmp_path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        bridge = subprocess.run(
            [sys.executable, "-m", "launch_scripts.foxglove_bridge", "--port", str(port)],
            cwd=REPO, capture_output=True, text=True, timeout=60)
        assert bridge.returncode == 2 and f"port {port} on 127.0.0.1 is in use" in bridge.stderr
        explore = subprocess.run(
            [sys.executable, "-m", "launch_scripts.explore", "--profile", "tiny", "--out",
             str(tmp_path / "run"), "--foxglove", str(port)],
            cwd=REPO, capture_output=True, text=True, timeout=60)
        assert explore.returncode == 2 and f"--foxglove port {port}" in explore.stderr
        assert not (tmp_path / "run").exists()


def test_filter_matching_nothing_is_reported_and_sigint_stops_cleanly(ros_env) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "launch_scripts.foxglove_bridge", "--port", "0", "--topics",
         "/no/such/*", "--filter-grace", "0.5", "--poll-period", "0.2"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        assert "serving ws://127.0.0.1:" in proc.stdout.readline()
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    assert "topic filter ['/no/such/*'] matched no topic" in err
