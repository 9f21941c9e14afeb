"""Fault injection across the node graph (issue 10, item 2), on the tiny profile.

Multi-process where the fault is between processes: the launcher runs the three nodes as
children; a test kills or freezes one (SIGKILL / SIGSTOP), or puts the fault proxy between
the simulator and the mapper. Each test has its own ROS domain (localhost discovery) and
asserts counts: frames recorded vs stored, messages received vs paired + dropped.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.ros


def _domain(offset: int) -> int:
    # Not the session fixture's 1 + pid % 100 (offset 0) nor test_cross_process's (37).
    return 1 + (os.getpid() + offset) % 100


def _env(domain: int) -> dict[str, str]:
    from ap_msgs_py.runtime import configure_environment

    env = dict(os.environ)
    env.update(configure_environment(domain_id=domain))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _launch(run: Path, domain: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "launch_scripts.explore", "--profile", "tiny", "--out", str(run),
         "--no-eval", "--domain-id", str(domain), *extra],
        cwd=REPO, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _node_pids(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> dict[str, int]:
    """Node name -> pid of the launcher's three children, once all are up."""
    deadline = time.monotonic() + timeout_s
    found: dict[str, int] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            with contextlib.suppress(OSError, IndexError, ValueError):
                stat = (entry / "stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) != proc.pid:
                    continue
                cmd = (entry / "cmdline").read_bytes().split(b"\0")
                if b"-m" in cmd:
                    name = cmd[cmd.index(b"-m") + 1].decode()
                    if name.startswith("ap_"):
                        found[name] = int(entry.name)
        if len(found) == 3:
            return found
        time.sleep(0.1)
    raise AssertionError(f"launcher did not start 3 nodes: {found}; rc={proc.poll()}")


def _wait_for(predicate, timeout_s: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.1)
    out = ""
    if proc is not None and proc.poll() is not None:
        out = proc.communicate()[1][-3000:]
    raise AssertionError(f"timed out waiting for {what}\n{out}")


def _log(run: Path, node: str, logs: str = "logs") -> str:
    path = run / logs / f"{node}.log"
    return path.read_text(errors="replace") if path.exists() else ""


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.communicate(timeout=10)


def _last_figures(bag: Path, node: str) -> dict[str, str]:
    """The last /diagnostics figures ``node`` published, read from a bag."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from ap_msgs_py.diagnostics import diagnostics_to_figures
    from launch_scripts.replay import read_bag

    last: dict[str, str] = {}
    for m in read_bag(bag, ["/diagnostics"]):
        figures = diagnostics_to_figures(deserialize_message(m.data, DiagnosticArray))
        if node in figures:
            last = figures[node]
    assert last, f"no /diagnostics of {node} in {bag}"
    return last


def _checkpoint_stamps(path: Path) -> np.ndarray:
    import torch

    return torch.load(path, map_location="cpu", weights_only=True)["frame_stamps"].numpy()


# ---------------------------------------------------------------------------- (a) mapper


@pytest.mark.slow
def test_mapper_killed_then_resumed_loses_no_frame(tmp_path) -> None:
    from launch_scripts.resume import recorded_frame_stamps

    run, domain = tmp_path / "run", _domain(53)
    proc = _launch(run, domain, "--max-wall", "120")
    try:
        pids = _node_pids(proc)
        ckpt = run / "checkpoint.pt"
        # A periodic checkpoint with frames in it, then frames it does not hold: once the
        # first trajectory flies (the simulator publishes frames only while moving), the
        # mapper is frozen for 1.5 s (the simulator and recorder go on), then killed.
        _wait_for(lambda: ckpt.exists() and len(_checkpoint_stamps(ckpt)) > 0, 60,
                  "a periodic checkpoint holding frames", proc)
        _wait_for(lambda: ": trajectory " in _log(run, "ap_planner"), 90,
                  "the first trajectory", proc)
        os.kill(pids["ap_mapper"], signal.SIGSTOP)
        time.sleep(1.5)
        os.kill(pids["ap_mapper"], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 1, err[-2000:]
    assert "node 'ap_mapper' killed by signal 9" in err and "stop reason: node_died" in out
    recorded, _ = recorded_frame_stamps([run / "bag"])
    held = set(_checkpoint_stamps(run / "checkpoint.pt").tolist())
    missing = set(recorded.tolist()) - held
    assert missing, "the kill left no recorded frame outside the checkpoint: nothing to test"

    proc = _launch(run, domain, "--resume", str(run), "--max-wall", "120")
    try:
        out, err = proc.communicate(timeout=240)
    finally:
        _stop(proc)
    assert proc.returncode == 0, err[-3000:]
    assert "stop reason: max_iterations" in out and "frames lost: 0" in out, out[-2000:]
    done = json.loads((run / "resume-1.json").read_text())
    assert done["recorded"] == len(recorded) and done["replayed"] == len(missing)
    assert done["in_checkpoint"] == len(held) and done["rejected"] == 0
    final = _checkpoint_stamps(run / "checkpoint.pt")
    assert len(final) == len(set(final.tolist())), "a frame was stored twice"
    # Frames received = frames stored: every frame recorded before the kill is in the final
    # map, and so is every frame of the resumed run recorded up to its final checkpoint.
    assert set(recorded.tolist()) <= set(final.tolist())
    second, _ = recorded_frame_stamps([run / "bag-resume-1"])
    second = second[second <= final.max()]
    assert len(second) > 0 and set(second.tolist()) <= set(final.tolist())
    assert (run / "logs" / "ap_mapper.log").exists() and (run / "logs-resume-1").is_dir()


# ---------------------------------------------------------------------------- (b) simulator


@pytest.mark.slow
def test_simulator_gone_mid_trajectory_planner_times_out_launcher_names_it(tmp_path) -> None:
    run, domain = tmp_path / "run", _domain(61)
    proc = _launch(run, domain, "--max-wall", "120")
    try:
        pids = _node_pids(proc)
        _wait_for(lambda: ": trajectory " in _log(run, "ap_planner"), 90,
                  "the first trajectory", proc)
        # Frozen mid-trajectory: to the planner exactly a dead simulator (no status, no
        # odometry); its status timeout (tiny: 4 s after the trajectory's end) reports it.
        os.kill(pids["ap_sim"], signal.SIGSTOP)
        _wait_for(lambda: "no status for trajectory" in _log(run, "ap_planner"), 60,
                  "the planner's status timeout", proc)
        assert proc.poll() is None and _alive(pids["ap_planner"])
        os.kill(pids["ap_sim"], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 1, err[-2000:]
    assert "node 'ap_sim' killed by signal 9" in err and "stop reason: node_died" in out
    assert "is the simulator or vehicle running?" in _log(run, "ap_planner")
    assert int(_last_figures(run / "bag", "ap_planner")["status_timeouts"]) >= 1
    assert not any(_alive(p) for p in pids.values())


# ---------------------------------------------------------------------------- (c) proxy


def _run_logs(run: Path) -> str:
    """The tails of the nodes' logs, for an assertion's message."""
    return "\n".join(f"--- {n}:\n{_log(run, n)[-1500:]}"
                     for n in ("ap_sim", "ap_mapper", "ap_planner"))


@pytest.mark.slow
def test_fault_proxy_counts_add_up_and_the_exploration_terminates(tmp_path) -> None:
    """10 % faults, and a link that comes up late: the mapper misses the whole initial spin
    (the first 20 frames; the tiny spin has 17), as it did in CI when DDS matched the proxy's
    writers to its readers late, and the planner flies the spin again."""
    from ap_msgs_py import topics

    run, domain = tmp_path / "run", _domain(71)
    stats = tmp_path / "proxy.json"
    proxy = subprocess.Popen(
        [sys.executable, "-m", "launch_scripts.fault_proxy", "--fraction", "0.1", "--seed", "3",
         "--drop-first", "20", "--stats", str(stats)],
        cwd=REPO, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    remaps = [a for t in topics.OBSERVATION_TOPICS for a in ("--remap", "ap_mapper",
                                                              f"{t}:=/faulty{t}")]
    proc = _launch(run, domain, "--max-wall", "150", *remaps)
    try:
        out, err = proc.communicate(timeout=240)
        proxy.send_signal(signal.SIGINT)
        pout, perr = proxy.communicate(timeout=30)
    finally:
        _stop(proc)
        _stop(proxy)
    assert proc.returncode == 0, err[-3000:]
    assert "stop reason: max_iterations" in out, _run_logs(run)
    assert "flying the spin in place again" in _log(run, "ap_planner")
    assert int(_last_figures(run / "bag", "ap_planner")["respins"]) >= 1
    assert proxy.returncode == 0, perr[-2000:]
    total = json.loads(pout.strip().splitlines()[-1])["total"]
    assert total["blackout"] == 4 * 20
    assert total["received"] == (total["forwarded"] + total["dropped"] + total["held"]
                                 + total["blackout"])
    assert total["dropped"] > 0 and total["delayed"] > 0 and total["reordered"] > 0
    faults = total["dropped"] + total["delayed"] + total["reordered"]
    assert 0.05 < faults / (total["received"] - total["blackout"]) < 0.15
    mapper = {k: int(float(v)) for k, v in _last_figures(run / "bag", "ap_mapper").items()
              if k.startswith("obs_")}
    assert mapper["obs_received"] == (
        mapper["obs_paired"] + mapper["obs_dropped"] + mapper["obs_pending"]
    ), mapper
    assert 0 < mapper["obs_received"] <= total["forwarded"]
    assert mapper["obs_dropped"] > 0 and mapper["obs_paired"] > 0


# ---------------------------------------------------------------------------- (d) disk


@contextlib.contextmanager
def _small_disk(path: Path, size: str, mount: bool):
    """A tmpfs of ``size`` at ``path`` (needs root); yields False where not mounted."""
    path.mkdir(parents=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True, check=False) if mount else None
    ok = done is not None and done.returncode == 0
    try:
        yield ok
    finally:
        if ok:
            subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


def _inject_enospc(recorder, after_bytes: int) -> None:
    """Fallback without root: the bag's file raises ENOSPC once ``after_bytes`` are written."""
    storage = recorder._bag._writer.storage
    real, written = storage.bio, [0]

    class Full:
        def write(self, data):
            if written[0] + len(data) > after_bytes:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            written[0] += len(data)
            return real.write(data)

        def __getattr__(self, name):
            return getattr(real, name)

    storage.bio = Full()


@pytest.mark.parametrize("mechanism", ["tmpfs", "injected"])
def test_disk_full_stops_the_recorder_the_nodes_go_on_the_bag_stays_readable(
    tmp_path, ros_ctx, mechanism
) -> None:
    # tmpfs: a real 2 MiB file system fills up (needs root; skipped otherwise); injected:
    # the bag's file object raises OSError(ENOSPC) past 1.5 MiB, anywhere.
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    from ap_msgs_py import array_to_image, topics
    from ap_msgs_py.runtime import qos, spin_until
    from launch_scripts.recorder import RecorderError, RecorderNode, TopicSpec
    from launch_scripts.replay import read_bag

    context, executor = ros_ctx
    import rclpy

    with _small_disk(tmp_path / "disk", "2m", mechanism == "tmpfs") as mounted:
        if mechanism == "tmpfs" and not mounted:
            pytest.skip("mount -t tmpfs refused (not root): the injected variant covers it")
        bag = tmp_path / "disk" / "bag"
        errors: list[str] = []
        recorder = RecorderNode(out_dir=bag, context=context,
                                topics=[TopicSpec(topics.COLOR, "sensor_msgs/msg/Image")])
        recorder._bag._on_error = errors.append
        if not mounted:
            _inject_enospc(recorder, 3 << 19)
        node = rclpy.create_node("fault_pub", context=context)
        pub = node.create_publisher(Image, topics.COLOR, qos("sensor"))
        got: list[Image] = []
        node.create_subscription(Image, topics.COLOR, got.append, qos("sensor"))
        executor.add_node(recorder)
        executor.add_node(node)
        assert spin_until(executor, lambda: topics.COLOR in recorder.subscribed, 10.0)
        img = np.random.default_rng(0).integers(0, 255, (128, 192, 3), dtype=np.uint8)
        n = 60  # 60 x 74 kB: more than the 2 MiB disk
        for i in range(n):
            pub.publish(array_to_image(img, "rgb8", i + 1, "camera"))
            assert spin_until(executor, lambda i=i: len(got) > i, 5.0)
        assert spin_until(executor, lambda: bool(errors), 15.0), "no error reported"
        # The nodes keep running: the executor still spins and messages still flow.
        pub.publish(array_to_image(img, "rgb8", n + 1, "camera"))
        assert spin_until(executor, lambda: len(got) == n + 1, 5.0)
        assert str(bag) in errors[0] and "No space left on device" in errors[0]
        with pytest.raises(RecorderError, match=str(bag)):
            recorder.close()
        # What was written before the disk filled stays readable (the .mcap file itself).
        mcap = bag / "bag.mcap"
        kept = list(read_bag(mcap))
        assert 0 < len(kept) == recorder._bag.salvaged < n
        last = deserialize_message(kept[-1].data, Image)
        assert (last.width, last.height, last.encoding) == (192, 128, "rgb8")
        assert "stay readable" in errors[0]
        executor.remove_node(recorder)
        recorder.destroy_node()
