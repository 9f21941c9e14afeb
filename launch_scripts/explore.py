"""Run one active-perception exploration: sim, mapper and planner, recorded and evaluated.

Usage::

    python -m launch_scripts.explore --profile default --scene 0 --planner pi --out runs/x

Starts the three nodes as separate processes (``--single-process`` composes them in one
executor), with parameters from a YAML profile; records every topic into an MCAP rosbag2;
prints one line per planning iteration; stops when the planner terminates (or the distance or
wall-time budget runs out); lets the mapper train its final pass and save a checkpoint; then
evaluates against the scene's ground truth and writes the run directory (see README).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

__all__ = ["RunSettings", "load_profile", "main", "node_parameters"]

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"
NODES = ("ap_sim", "ap_mapper", "ap_planner")
PLANNERS = ("pi", "frontier", "frequency")


class LaunchError(RuntimeError):
    """The run could not be set up or a node failed; the message says which and why."""


@dataclass(frozen=True)
class RunSettings:
    """The ``run:`` section of a profile: what the launcher itself does."""

    final_train_steps: int = 200
    """Mapper steps to wait for after termination before the checkpoint (final training)."""
    max_wall_s: float = 600.0
    """Stop the exploration after this many seconds of wall time."""
    distance_budget_m: float = 0.0
    """Stop once the quadrotor flew this far (metres); 0 = no budget."""
    max_iterations: int = 60
    """Stop after this many planning iterations."""
    startup_timeout_s: float = 60.0
    """Fail if the nodes have not all published diagnostics within this time."""
    eval_width: int = 128
    """Width of the ground-truth test views for reconstruction metrics, pixels."""
    eval_height: int = 96
    """Height of the test views, pixels."""
    eval_views_per_room: int = 4
    """Test viewpoints per room (the paper uses four)."""
    mesh_resolution: float = 0.05
    """Marching-cubes grid spacing of the final NeRF mesh, metres (0 = no mesh)."""
    object_voxel_size: float = 0.1
    """Voxel size of the observed-frame semantic map used to localize objects, metres."""
    match_radius_m: float = 0.5
    """A detection matches a ground-truth object of its class within this distance."""
    record: bool = True
    """Record every topic into an MCAP rosbag2 in the run directory."""
    snapshot_distances_m: tuple[float, ...] = ()
    """Also save the mapper's checkpoint when the flown distance first reaches each of these,
    metres, and evaluate it like the final one (``metrics.json`` ``at_distance``): how good
    the map was at a matched distance, for comparing planners that fly different lengths."""

    def __post_init__(self) -> None:
        if self.final_train_steps < 0 or self.max_iterations < 1:
            raise LaunchError("run.final_train_steps must be >= 0 and max_iterations >= 1")
        if self.max_wall_s <= 0 or self.distance_budget_m < 0:
            raise LaunchError("run.max_wall_s must be > 0 and distance_budget_m >= 0")
        if self.eval_width < 8 or self.eval_height < 8:
            raise LaunchError("run.eval_width/eval_height must be >= 8 pixels")
        try:
            snaps = tuple(sorted(float(d) for d in self.snapshot_distances_m))
        except (TypeError, ValueError) as err:
            raise LaunchError(
                f"run.snapshot_distances_m must be a list of metres, got "
                f"{self.snapshot_distances_m!r}"
            ) from err
        if any(not math.isfinite(d) or d <= 0 for d in snaps):
            raise LaunchError(f"run.snapshot_distances_m must be > 0 metres, got {list(snaps)}")
        object.__setattr__(self, "snapshot_distances_m", snaps)


SECTIONS = ("common", "sim", "mapper", "planner", "run")
COMMON_KEYS = ("flight_height",)
"""Keys of a profile's ``common:`` section: set once, passed to every node (sim, mapper and
planner each keep their own parameter of that name, so that each also runs on its own)."""


def load_profile(name: str) -> dict[str, dict[str, Any]]:
    """Read a profile by name (``tiny``, ``default``, ``paper``) or by YAML path.

    Returns:
        Sections ``common`` (``flight_height``, for every node), ``sim``, ``mapper``,
        ``planner`` (node parameters; the planner's nested as in the file:
        ``{"timing": {"cruise_speed": 0.5}}``) and ``run``.

    Raises:
        LaunchError: no such profile, bad YAML, an unknown section or ``common`` key, a
            ``common`` key set in a node section as well, or a ``planner`` key that is not a
            planner parameter (an old flat one, ``cruise_speed``, names its new place,
            ``timing.cruise_speed``).
    """
    path = Path(name)
    if not path.suffix:
        path = PROFILES_DIR / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in PROFILES_DIR.glob("*.yaml"))
        raise LaunchError(f"profile '{name}' not found (known profiles: {known}, or a .yaml path)")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise LaunchError(f"profile {path} is not valid YAML: {err}") from err
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise LaunchError(
            f"profile {path} has unknown sections {sorted(unknown)}; "
            f"expected {', '.join(SECTIONS)}"
        )
    profile = {k: dict(data.get(k) or {}) for k in SECTIONS}
    unknown = set(profile["common"]) - set(COMMON_KEYS)
    if unknown:
        raise LaunchError(
            f"profile {path}: section common has unknown keys {sorted(unknown)}; "
            f"expected {', '.join(COMMON_KEYS)}"
        )
    for key in COMMON_KEYS:
        for section in ("sim", "mapper", "planner"):
            if key in profile[section]:
                raise LaunchError(
                    f"profile {path}: {section}.{key} is set once for every node, as "
                    f"common.{key}; remove it from section {section}"
                )
    _check_planner_section(path, profile["planner"])
    return profile


def _check_planner_section(path: Path, section: dict[str, Any]) -> None:
    """Refuse a ``planner`` key that is not a PlannerConfig parameter, or a bad value.

    Keys are nested or dotted; an old flat one (``cruise_speed``) is named with its new place.
    """
    from ap_planner.config import PlannerConfig, flatten_parameters, renamed_parameters
    from ap_planner.errors import PlannerError

    moved = renamed_parameters(PlannerConfig)
    old = [k for k in flatten_parameters(section) if k in moved]
    if old:
        where = ", ".join(f"planner.{k} is now planner.{moved[k]}" for k in old)
        raise LaunchError(
            f"profile {path}: {where} (the planner's parameters are nested: "
            f"planner: {{{moved[old[0]].split('.')[0]}: {{{old[0]}: ...}}}})"
        )
    try:
        PlannerConfig.from_dict(section)
    except PlannerError as err:
        raise LaunchError(f"profile {path}: section planner: {err}") from err


def node_parameters(
    profile: dict[str, dict[str, Any]],
    *,
    scene_spec: str,
    bounds: tuple[Sequence[float], Sequence[float]],
    n_classes: int,
    planner: str,
    seed: int,
    run_dir: Path,
) -> dict[str, dict[str, Any]]:
    """Parameters for each node: the profile's, plus what this run fixes (scene, seed, ...).

    Every value is one ROS parameter: the planner's nested section becomes dotted names
    (``timing.cruise_speed``), and ``common`` (``flight_height``) goes to all three nodes.
    """
    from ap_planner.config import flatten_parameters

    lo, hi = ([float(v) for v in b] for b in bounds)
    common = dict(profile.get("common") or {})
    sim = {**profile["sim"], **common, "scene": str(scene_spec)}
    mapper = {
        **profile["mapper"],
        **common,
        "bounds_min": lo,
        "bounds_max": hi,
        "num_classes": int(n_classes),
        "checkpoint_path": str(run_dir / "checkpoint.pt"),
        "seed": int(seed),
    }
    radius = profile["sim"].get("collision_radius")
    if radius is not None and "slice_half_height" not in mapper:
        # The planning slice spans the body's height: what the body would hit is in it.
        mapper["slice_half_height"] = float(radius)
    timeout = (profile.get("planner") or {}).get("render_timeout_s")
    if timeout is not None and "render_max_age_s" not in mapper:
        # A request older than the planner's timeout has been given up on (and re-sent).
        mapper["render_max_age_s"] = float(timeout)
    plan = {
        **flatten_parameters(profile["planner"]), **common, "planner": planner, "seed": int(seed)
    }
    return {"ap_sim": sim, "ap_mapper": mapper, "ap_planner": plan}


def write_params_file(path: Path, params: dict[str, dict[str, Any]]) -> Path:
    """Write ``--params-file`` YAML: ``{node: {ros__parameters: {...}}}``.

    Dotted names stay as they are (``timing.cruise_speed: 0.5``), which ROS reads as such.
    """
    path.write_text(
        yaml.safe_dump({n: {"ros__parameters": p} for n, p in params.items()}, sort_keys=True)
    )
    return path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m launch_scripts.explore", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--profile", default="default", help="tiny | default | paper | path.yaml")
    p.add_argument(
        "--scene", default="0",
        help="family:seed (apartment, office, loft, ring), a seed (apartment), or a scene "
        "directory/file (Replica, PLY, OBJ, GLB)"
    )
    p.add_argument("--planner", choices=PLANNERS, default="pi")
    p.add_argument("--seed", type=int, default=0, help="seed of the mapper and planner")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<time>)")
    p.add_argument("--single-process", action="store_true", help="all nodes in one executor")
    p.add_argument("--distance-budget", type=float, default=None, help="metres; overrides run")
    p.add_argument("--max-wall", type=float, default=None, help="seconds; overrides run")
    p.add_argument("--max-iterations", type=int, default=None,
                   help="iteration limit; overrides the profile's run and planner limits")
    p.add_argument("--snapshot-at", type=float, nargs="+", default=None, metavar="M",
                   help="also save and evaluate the map when the flown distance reaches "
                   "each of these metres (metrics.json at_distance; overrides run)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for this run")
    p.add_argument("--no-record", action="store_true", help="do not write the rosbag")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--foxglove", type=int, default=None, metavar="PORT",
                   help="also serve a live Foxglove view on ws://HOST:PORT (see README)")
    p.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                   help="address the Foxglove bridge binds (default 127.0.0.1); the protocol "
                   "has no authentication, so open it only on a trusted network")
    p.add_argument(
        "--remap", nargs=2, action="append", default=[], metavar=("NODE", "FROM:=TO"),
        help="remap a topic of one node, e.g. ap_mapper /camera/pose:=/faulty/camera/pose "
        "(launch_scripts/fault_proxy.py); repeatable; not with --single-process"
    )
    p.add_argument(
        "--resume", type=Path, default=None, metavar="RUN_DIR",
        help="resume RUN_DIR (its own options, overridden by any given here): the mapper "
        "from its last checkpoint plus the recorded frames it lacks (docs/recording.md)"
    )
    return p


def _check_port_free(host: str, port: int) -> None:
    """Refuse a Foxglove port that is out of range or in use, before anything starts."""
    import socket

    if not 1 <= port <= 65535:
        raise LaunchError(f"--foxglove port must be in 1..65535, got {port}")
    try:
        with socket.create_server((host, port)):
            pass
    except OSError as err:
        raise LaunchError(
            f"--foxglove port {port} on {host} is not available ({err.strerror}); "
            "choose another port"
        ) from err


def _run_settings(profile: dict[str, dict[str, Any]], args: argparse.Namespace) -> RunSettings:
    """The run section with the command line's overrides.

    ``--max-iterations`` also sets the planner's own limit in ``profile`` (the planner
    stops itself there), so the flag holds either way.
    """
    run = dict(profile["run"])
    if args.max_iterations is not None:
        profile["planner"]["max_iterations"] = args.max_iterations
    if args.distance_budget is not None:
        run["distance_budget_m"] = args.distance_budget
    if args.max_wall is not None:
        run["max_wall_s"] = args.max_wall
    if args.max_iterations is not None:
        run["max_iterations"] = args.max_iterations
    if getattr(args, "snapshot_at", None) is not None:
        run["snapshot_distances_m"] = args.snapshot_at
    if args.no_record:
        run["record"] = False
    known = set(RunSettings.__dataclass_fields__)
    unknown = set(run) - known
    if unknown:
        raise LaunchError(f"profile section run has unknown keys {sorted(unknown)}")
    return RunSettings(**run)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 = the run completed and was evaluated)."""
    args = _parser().parse_args(argv)
    try:
        if args.resume is not None:
            args = _resume_args(args, argv)
        return _explore(args)
    except LaunchError as err:
        print(f"explore: error: {err}", file=sys.stderr)
        return 2


def _explore(args: argparse.Namespace) -> int:
    from ap_msgs_py.environment import claim_domain
    from ap_msgs_py.runtime import configure_environment
    from ap_sim.errors import SimError
    from ap_sim.loaders import load_scene
    from launch_scripts.session import ExplorationSession

    profile = load_profile(args.profile)
    settings = _run_settings(profile, args)
    if args.foxglove is not None:
        _check_port_free(args.foxglove_host, args.foxglove)
    run_dir = args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(run_dir)
    segment = 0 if args.resume is None else _next_segment(run_dir)
    if segment == 0 and run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise LaunchError(
            f"run directory {run_dir} exists and is not an empty directory; choose another --out"
        )
    _writable_run_dir(run_dir)
    try:
        scene = load_scene(args.scene)
    except SimError as err:
        raise LaunchError(f"cannot load scene '{args.scene}': {err}") from err
    # Domains 101..232 are left to runs (tests use 1..100); claimed (a lock per id, held for
    # the run) so that runs started at the same time on one host never share one.
    domain = args.domain_id
    if domain is None:
        domain = claim_domain()
    configure_environment(domain_id=domain)
    params = node_parameters(
        profile,
        scene_spec=args.scene,
        bounds=(scene.bounds[0], scene.bounds[1]),
        n_classes=len(scene.class_names),
        planner=args.planner,
        seed=args.seed,
        run_dir=run_dir.resolve(),
    )
    from ap_msgs_py import topics

    remaps = _remaps(args.remap)
    for rule in remaps.get("ap_mapper", []):
        source, _, target = rule.partition(":=")
        if source == topics.COLOR:
            # The mapper reads its colour from elsewhere (a fault proxy): the sim waits for
            # the mapper's subscription there before it starts.
            params["ap_sim"]["wait_for_topic"] = target
    suffix = f"-resume-{segment}" if segment else ""
    if segment:
        _catch_up(run_dir, params, args.quiet)
    params_file = write_params_file(run_dir / f"params{suffix}.yaml", params)
    (run_dir / f"command{suffix}.json").write_text(
        json.dumps(
            {"argv": sys.argv, "profile": args.profile, "domain_id": domain,
             "run": vars(settings)},
            indent=1,
        )
    )
    if not args.quiet:
        print(f"explore: ROS_DOMAIN_ID={domain}, run directory {run_dir}", flush=True)
    if args.foxglove is not None:
        print(f"foxglove: ws://{args.foxglove_host}:{args.foxglove}", flush=True)
    session = ExplorationSession(
        scene=scene,
        run_dir=run_dir,
        params=params,
        params_file=params_file,
        settings=settings,
        single_process=args.single_process,
        planner=args.planner,
        progress=not args.quiet,
        foxglove=None if args.foxglove is None else (args.foxglove_host, args.foxglove),
        remaps=remaps,
        **({"bag_dir": run_dir / f"bag{suffix}", "log_dir": run_dir / f"logs{suffix}"}
           if segment else {}),
    )
    interrupted = threading.Event()

    def _on_sigint(_signum: int, _frame: Any) -> None:
        interrupted.set()

    previous = signal.signal(signal.SIGINT, _on_sigint)
    previous_term = signal.signal(signal.SIGTERM, _on_sigint)
    try:
        outcome = session.run(interrupted)
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, previous_term)
    print(f"explore: stop reason: {outcome.stop_reason} ({outcome.reason})", flush=True)
    if outcome.failed:
        print(f"explore: error: {outcome.reason}", file=sys.stderr)
    elif interrupted.is_set():
        print("explore: interrupted; nodes stopped", file=sys.stderr)
    # A run that failed or was interrupted still gets its metrics.json (stop_reason says
    # why; no reconstruction without the final checkpoint), so nothing it found is lost.
    if not args.no_eval:
        try:
            session.evaluate()
        except Exception as err:  # noqa: BLE001 - the run's own outcome matters more
            if not (outcome.failed or interrupted.is_set()):
                raise
            print(f"explore: could not evaluate the partial run: {err}", file=sys.stderr)
    print(f"explore: run directory {run_dir}")
    if outcome.failed:
        return 1
    return 130 if interrupted.is_set() else 0


def _writable_run_dir(run_dir: Path) -> None:
    """Create ``run_dir`` and prove it takes a file, before any node starts."""
    import tempfile

    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as err:
        raise LaunchError(
            f"run directory {run_dir} cannot be written ({err.strerror or err}); "
            "choose another --out"
        ) from err


def _remaps(pairs: Sequence[Sequence[str]]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for node, rule in pairs:
        if node not in NODES or ":=" not in rule:
            raise LaunchError(f"--remap {node} {rule}: expected a node of {list(NODES)} and "
                              "FROM:=TO")
        out.setdefault(node, []).append(rule)
    return out


def _resume_args(args: argparse.Namespace, argv: Sequence[str] | None) -> argparse.Namespace:
    """The resumed run's options: those in RUN_DIR/command.json, then the ones given now."""
    run_dir = Path(args.resume)
    command = run_dir / "command.json"
    if not command.is_file():
        raise LaunchError(f"cannot resume {run_dir}: no {command} (not a run directory)")
    try:
        original = [str(a) for a in json.loads(command.read_text())["argv"][1:]]
    except (ValueError, KeyError, TypeError) as err:
        raise LaunchError(f"cannot resume {run_dir}: {command} is unreadable: {err}") from err
    given = list(sys.argv[1:] if argv is None else argv)
    resumed = _parser().parse_args([*original, *given])
    resumed.out, resumed.resume = run_dir, run_dir
    return resumed


def _next_segment(run_dir: Path) -> int:
    from launch_scripts.resume import next_segment

    return next_segment(run_dir)


def _catch_up(run_dir: Path, params: dict[str, dict[str, Any]], quiet: bool) -> None:
    """Replay into the checkpoint the recorded frames it lacks; the mapper resumes from it."""
    from launch_scripts.resume import ResumeError, catch_up

    try:
        done = catch_up(run_dir, Path(params["ap_mapper"]["checkpoint_path"]))
    except ResumeError as err:
        raise LaunchError(str(err)) from err
    params["ap_mapper"]["resume"] = True
    metrics = run_dir / "metrics.json"
    if metrics.exists():  # the evaluation of the resumed run replaces it; keep the first
        metrics.replace(run_dir / f"metrics-before-resume-{_next_segment(run_dir)}.json")
    if not quiet:
        print(f"explore: resume: {done.describe()}", flush=True)
    (run_dir / f"resume-{_next_segment(run_dir)}.json").write_text(
        json.dumps({**done._asdict(), "checkpoint": str(done.checkpoint),
                    "bags": [str(b) for b in done.bags], "stored": done.stored}, indent=1)
    )


if __name__ == "__main__":
    sys.exit(main())
