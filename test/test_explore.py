"""The launcher: profiles, parameters, an end-to-end tiny run, node death and Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from launch_scripts import explore

REPO = Path(__file__).resolve().parents[1]


def test_every_shipped_profile_loads_with_all_sections() -> None:
    for name in ("tiny", "default", "paper"):
        profile = explore.load_profile(name)
        assert set(profile) == {"common", "sim", "mapper", "planner", "run"}
        explore.RunSettings(**profile["run"])


def test_paper_profile_has_the_papers_values() -> None:
    p = explore.load_profile("paper")
    sampling, info = p["planner"]["sampling"], p["planner"]["information"]
    assert sampling["n_candidates"] == 20 and sampling["n_views"] == 20
    assert p["planner"]["timing"]["cruise_speed"] == 0.5 and p["common"]["flight_height"] == 1.5
    assert p["mapper"]["voxel_size"] == 0.2
    assert (info["w_rgb"], info["w_depth"]) == (1.0, 1.0)
    assert (info["w_semantic"], info["w_occupancy"]) == (3.0, 2.0)


def test_unknown_profile_and_sections_are_clear_errors(tmp_path) -> None:
    with pytest.raises(explore.LaunchError, match="profile 'nope' not found"):
        explore.load_profile("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim: {}\nmapperr: {}\n")
    with pytest.raises(explore.LaunchError, match="unknown sections"):
        explore.load_profile(str(bad))


def test_snapshot_distances_are_validated_and_sorted() -> None:
    assert explore.RunSettings(snapshot_distances_m=[20, 5.5]).snapshot_distances_m == (5.5, 20.0)
    with pytest.raises(explore.LaunchError, match="must be > 0 metres"):
        explore.RunSettings(snapshot_distances_m=[3.0, -1.0])
    with pytest.raises(explore.LaunchError, match="list of metres"):
        explore.RunSettings(snapshot_distances_m=["far"])


def test_max_iterations_flag_sets_the_run_and_the_planner_limit(tmp_path) -> None:
    # The planner stops itself at its own limit (tiny: 2), so the flag must reach it too.
    profile = explore.load_profile("tiny")
    args = explore._parser().parse_args(["--max-iterations", "7"])
    assert explore._run_settings(profile, args).max_iterations == 7
    params = explore.node_parameters(profile, scene_spec="0", bounds=((0, 0, 0), (1, 1, 1)),
                                     n_classes=3, planner="pi", seed=0, run_dir=tmp_path)
    assert params["ap_planner"]["max_iterations"] == 7
    untouched = explore.load_profile("tiny")
    explore._run_settings(untouched, explore._parser().parse_args([]))
    assert untouched["planner"]["max_iterations"] == 2


def test_node_parameters_fix_scene_bounds_seed_and_planner(tmp_path) -> None:
    profile = explore.load_profile("tiny")
    params = explore.node_parameters(
        profile,
        scene_spec="3",
        bounds=((-1, -2, 0), (4, 5, 3)),
        n_classes=17,
        planner="frontier",
        seed=9,
        run_dir=tmp_path,
    )
    assert params["ap_sim"]["scene"] == "3"
    assert params["ap_mapper"]["bounds_min"] == [-1.0, -2.0, 0.0]
    assert params["ap_mapper"]["num_classes"] == 17
    assert params["ap_planner"]["planner"] == "frontier" and params["ap_planner"]["seed"] == 9
    # The planner's nested section as dotted ROS parameters; common.flight_height to all.
    assert params["ap_planner"]["timing.cruise_speed"] == 1.0
    assert params["ap_planner"]["sampling.n_candidates"] == 3
    # The mapper drops requests older than the planner waits for one (tiny: 20 s).
    assert params["ap_mapper"]["render_max_age_s"] == params["ap_planner"]["render_timeout_s"]
    # The planning slice spans the simulated body's height.
    assert params["ap_mapper"]["slice_half_height"] == profile["sim"]["collision_radius"]
    assert not any(isinstance(v, dict) for v in params["ap_planner"].values())
    assert {params[n]["flight_height"] for n in explore.NODES} == {1.5}
    path = explore.write_params_file(tmp_path / "p.yaml", params)
    data = yaml.safe_load(path.read_text())
    assert data["ap_mapper"]["ros__parameters"]["checkpoint_path"].endswith("checkpoint.pt")
    assert data["ap_planner"]["ros__parameters"]["grid.dilation_radius"] == 0.25


def test_profile_flight_height_is_set_once_for_every_node(tmp_path) -> None:
    kw = {"scene_spec": "0", "bounds": ((0, 0, 0), (1, 1, 1)), "n_classes": 3,
          "planner": "pi", "seed": 0, "run_dir": tmp_path}
    prof = tmp_path / "high.yaml"
    prof.write_text("common: {flight_height: 1.2}\nplanner: {timing: {cruise_speed: 0.7}}\n")
    params = explore.node_parameters(explore.load_profile(str(prof)), **kw)
    assert {params[n]["flight_height"] for n in explore.NODES} == {1.2}
    assert params["ap_planner"]["timing.cruise_speed"] == 0.7
    for section in ("sim", "mapper", "planner"):
        twice = tmp_path / f"twice_{section}.yaml"
        twice.write_text(f"common: {{flight_height: 1.2}}\n{section}: {{flight_height: 1.5}}\n")
        once = f"{section}.flight_height is set once .* as common.flight_height"
        with pytest.raises(explore.LaunchError, match=once):
            explore.load_profile(str(twice))
    odd = tmp_path / "odd.yaml"
    odd.write_text("common: {height: 1.2}\n")
    with pytest.raises(explore.LaunchError, match="section common has unknown keys"):
        explore.load_profile(str(odd))


def test_old_flat_planner_key_names_its_nested_place(tmp_path) -> None:
    old = tmp_path / "old.yaml"
    old.write_text("planner: {cruise_speed: 0.5, n_candidates: 4, seed: 1}\n")
    with pytest.raises(explore.LaunchError) as err:
        explore.load_profile(str(old))
    assert "planner.cruise_speed is now planner.timing.cruise_speed" in str(err.value)
    assert "planner.n_candidates is now planner.sampling.n_candidates" in str(err.value)
    typo = tmp_path / "typo.yaml"
    typo.write_text("planner: {timing: {cruise_sped: 0.5}}\n")
    with pytest.raises(explore.LaunchError, match="unknown PlannerConfig parameter"):
        explore.load_profile(str(typo))
    bad = tmp_path / "bad_value.yaml"
    bad.write_text("planner: {timing: {cruise_speed: -1.0}}\n")
    with pytest.raises(explore.LaunchError, match="TimingConfig.cruise_speed must be"):
        explore.load_profile(str(bad))


def _children(pid: int) -> dict[int, str]:
    """Direct children of ``pid``: pid -> command line."""
    out: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                cmd = (entry / "cmdline").read_bytes()
                out[int(entry.name)] = cmd.replace(b"\0", b" ").decode()
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _launch(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return subprocess.Popen(
        [sys.executable, "-m", "launch_scripts.explore", "--profile", "tiny", "--out",
         str(tmp_path / "run"), "--no-eval", "--domain-id", str(150 + os.getpid() % 50),
         *extra],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_children(proc: subprocess.Popen[str], n: int, timeout_s: float) -> dict[int, str]:
    deadline = time.monotonic() + timeout_s
    kids: dict[int, str] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        kids = {p: c for p, c in _children(proc.pid).items() if " -m ap_" in c}
        if len(kids) >= n:
            # Give the nodes a moment to be up (imports, first frames).
            time.sleep(3.0)
            return kids
        time.sleep(0.1)
    raise AssertionError(f"launcher did not start {n} nodes: {kids}; rc={proc.poll()}")


@pytest.mark.ros
@pytest.mark.slow
def test_killing_a_node_stops_the_launcher_with_its_name(tmp_path) -> None:
    proc = _launch(tmp_path)
    try:
        kids = _wait_children(proc, 3, 60)
        mapper = next(p for p, c in kids.items() if "-m ap_mapper" in c)
        os.kill(mapper, signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 1
        assert "node 'ap_mapper' killed by signal 9" in err
        assert "stop reason: node_died" in out
        assert not any(_alive(p) for p in kids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.ros
@pytest.mark.slow
def test_ctrl_c_leaves_no_child_behind(tmp_path) -> None:
    proc = _launch(tmp_path)
    try:
        kids = _wait_children(proc, 3, 60)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "interrupted" in err and "stop reason: interrupted" in out
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(p) for p in kids):
            time.sleep(0.1)
        assert not any(_alive(p) for p in kids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.ros
@pytest.mark.slow
def test_tiny_exploration_end_to_end_and_bag_replays_into_a_fresh_mapper(tmp_path) -> None:
    run = tmp_path / "run"
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    code = explore.main(
        ["--profile", "tiny", "--single-process", "--out", str(run), "--quiet",
         "--domain-id", str(domain), "--snapshot-at", "1000", "0.3"]
    )
    assert code == 0
    for name in ("params.yaml", "metrics.json", "iterations.csv", "checkpoint.pt"):
        assert (run / name).is_file(), name
    assert list(run.glob("*.png")), "no plots"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["objects_total"] == 59 and metrics["iterations"] >= 1
    # The tiny profile's planner stops after two iterations: that is its iteration limit, not
    # the termination rule.
    assert metrics["stop_reason"] == "max_iterations" and metrics["terminated"] is False
    assert metrics["collisions"] == 0
    assert metrics["reconstruction"]["psnr_db"] > 5.0
    # Matched-distance snapshots: 0.3 m was flown (its own checkpoint, scored), 1000 m never
    # (the final map stands for it).
    near, far = metrics["at_distance"]
    assert near["target_m"] == 0.3 and near["reached"] is True and near["distance_m"] >= 0.3
    assert (run / "checkpoint_at_0.3m.pt").is_file()
    assert near["train_steps"] > 0 and near["psnr_db"] > 0.0
    assert far["target_m"] == 1000.0 and far["reached"] is False
    assert far["psnr_db"] == metrics["reconstruction"]["psnr_db"]
    rows = (run / "iterations.csv").read_text().strip().splitlines()
    assert len(rows) >= 2  # header + at least one iteration
    bag = run / "bag"
    assert bag.is_dir() and any(bag.glob("*.mcap"))
    _replay_into_fresh_mapper(bag, run)


def _replay_into_fresh_mapper(bag: Path, run: Path) -> None:
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from ap_mapper.node import MapperNode
    from ap_msgs_py import topics
    from ap_msgs_py.geometry import matrices_to_pose_array
    from ap_msgs_py.runtime import parameters_from_dict, spin_until
    from launch_scripts.replay import replay

    params = yaml.safe_load((run / "params.yaml").read_text())["ap_mapper"]["ros__parameters"]
    # render_max_age_s 0: the request below carries a made-up stamp (1970), not a stale one.
    params = {**params, "checkpoint_path": "", "resume": False, "render_max_age_s": 0.0}
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    mapper = MapperNode(context=context, parameter_overrides=parameters_from_dict(params))
    client = rclpy.create_node("replay_client", context=context)
    try:
        executor.add_node(mapper)
        replies: list[PointCloud2] = []
        client.create_subscription(PointCloud2, topics.RENDER_INFO, replies.append, 10)
        pub = client.create_publisher(PoseArray, topics.RENDER_VIEWS, 10)
        executor.add_node(client)
        # Plays the observation topics into the fresh mapper (spins the executor itself).
        stats = replay(
            bag,
            context=context,
            executor=executor,
            rate=None,
            topics=[topics.COLOR, topics.DEPTH, topics.SEMANTIC, topics.CAMERA_INFO,
                    topics.CAMERA_POSE],
        )
        assert sum(stats.counts.values()) > 0
        assert spin_until(executor, lambda: mapper.trainer.frames > 0, 20.0)
        import numpy as np

        poses = np.repeat(np.eye(4)[None], 3, axis=0)
        poses[:, :3, 3] = [[0.0, 0.0, 1.5], [0.5, 0.0, 1.5], [0.0, 0.5, 1.5]]
        pub.publish(matrices_to_pose_array(poses, 424242, "map"))
        assert spin_until(executor, lambda: bool(replies), 60.0)
        reply = replies[0]
        assert reply.header.stamp.nanosec == 424242 and reply.width * reply.height == 3
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in (mapper, client):
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        context.try_shutdown()


def test_unwritable_run_directory_is_refused_before_anything_starts(tmp_path, capsys) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    for out in (blocker / "run", blocker):  # under a file; an existing non-empty path
        code = explore.main(["--profile", "tiny", "--out", str(out), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and str(out) in err
        assert "cannot be written" in err or "not an empty directory" in err
    assert blocker.read_text() == "not a directory"  # nothing written into it


class _Future:
    def __init__(self, result=None, error=None, done=True):
        self._result, self._error, self._done = result, error, done

    def done(self):
        return self._done

    def cancel(self):
        self._done = True

    def result(self):
        if self._error is not None:
            raise self._error
        return self._result


def test_snapshots_copy_the_saved_map_and_give_up_on_a_failed_or_silent_save(
    tmp_path, monkeypatch, capsys
) -> None:
    from types import SimpleNamespace

    import launch_scripts.session as session

    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(b"map")
    me = SimpleNamespace(params={"ap_mapper": {"checkpoint_path": str(ckpt)}},
                         run_dir=tmp_path, outcome=session.Outcome(), progress=False)
    replies = [_Future(SimpleNamespace(success=True, message="")),
               _Future(error=RuntimeError("service gone")),
               _Future(done=False)]
    monitor = SimpleNamespace(request_checkpoint=lambda: replies.pop(0))
    snap = session.ExplorationSession._snapshot
    targets = [5.0, 10.0, 20.0]
    assert snap(me, monitor, targets, None, 4.9) is None  # not there yet: nothing asked
    pending = snap(me, monitor, targets, None, 5.2)
    assert pending[:2] == (5.0, 5.2) and targets == [10.0, 20.0]
    pending = snap(me, monitor, targets, pending, 11.0)  # saved, copied; 10 m asked
    assert (tmp_path / "checkpoint_at_5m.pt").read_bytes() == b"map"
    assert me.outcome.snapshots == [(5.0, 5.2, tmp_path / "checkpoint_at_5m.pt")]
    pending = snap(me, monitor, targets, pending, 12.0)  # the 10 m save failed
    assert pending is None
    assert "snapshot at 10 m not saved: service gone" in capsys.readouterr().out
    pending = snap(me, monitor, targets, None, 21.0)  # 20 m asked, never answered
    monkeypatch.setattr(session, "_SNAPSHOT_TIMEOUT_S", 0.0)
    assert snap(me, monitor, targets, pending, 22.0) is None
    assert "did not answer" in capsys.readouterr().out
    assert len(me.outcome.snapshots) == 1 and targets == []


def test_a_reached_target_without_its_snapshot_is_not_reported_as_unreached() -> None:
    from types import SimpleNamespace

    from launch_scripts.evaluate import evaluate_snapshots

    session = SimpleNamespace(settings=explore.RunSettings(snapshot_distances_m=[5.0, 50.0]),
                              outcome=SimpleNamespace(snapshots=[]))
    final = {"psnr_db": 20.0, "depth_mse_m2": 0.5}
    at, notes = evaluate_snapshots(session, final, flown_m=12.0)
    assert at == [{"target_m": 50.0, "reached": False, **final}]
    assert notes == ("no metrics at 5 m: reached, but its snapshot was not saved",)
