"""Run the comparison's explorations: one ``launch_scripts.explore`` per (scene, planner, seed).

:func:`run_grid` runs them one after the other into ``DIR/<scene>_<planner>_<seed>/``
(:attr:`RunSpec.name`), each under a :class:`~launch_scripts.supervisor.Supervisor` with its
log in ``DIR/logs/``; a directory that already holds a finished run is reused, so an
interrupted comparison resumes; setting ``interrupted`` forwards Ctrl-C to the running
exploration and starts no other.
"""

from __future__ import annotations

import json
import re
import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

__all__ = ["RunSpec", "RunStatus", "explore_argv", "grid_specs", "run_grid"]


@dataclass(frozen=True)
class RunSpec:
    """One exploration of the grid."""

    scene: str
    """Scene spec (generator seed or path)."""
    planner: str
    """Planner."""
    seed: int
    """Seed."""

    @property
    def name(self) -> str:
        """Run directory name ``<scene>_<planner>_<seed>`` (a path scene by its last part)."""
        scene = self.scene if re.fullmatch(r"\d+", self.scene) else Path(self.scene).name
        scene = re.sub(r"[^A-Za-z0-9_.-]+", "-", scene) or "scene"
        return f"{scene}_{self.planner}_{self.seed}"


class RunStatus(NamedTuple):
    """How one exploration of the grid ended."""

    spec: RunSpec
    """Which run."""
    run_dir: Path
    """Its directory."""
    returncode: int
    """explore's exit status (0 = evaluated; -1 = not started, reused when ``reused``)."""
    reused: bool
    """The directory already held a finished run, so it was not run again."""
    message: str
    """One line for people."""


def explore_argv(
    spec: RunSpec,
    run_dir: Path,
    *,
    profile: str,
    distance_budget: float | None,
    single_process: bool = False,
    extra: Sequence[str] = (),
) -> list[str]:
    """The ``python -m launch_scripts.explore`` command line of one run."""
    argv = ["python", "-m", "launch_scripts.explore", "--profile", profile, "--scene",
            spec.scene, "--planner", spec.planner, "--seed", str(spec.seed), "--out",
            str(run_dir)]
    if distance_budget is not None:
        argv += ["--distance-budget", str(distance_budget)]
    if single_process:
        argv.append("--single-process")
    return argv + list(extra)


def run_grid(
    specs: Sequence[RunSpec],
    out_dir: Path,
    *,
    profile: str,
    distance_budget: float | None,
    single_process: bool = False,
    extra: Sequence[str] = (),
    interrupted: threading.Event | None = None,
    verbose: bool = False,
) -> list[RunStatus]:
    """Run the explorations one after the other (each on its own ROS domain).

    A run directory that already holds ``metrics.json`` is reused. Each exploration's output
    goes to ``out_dir/logs/<run>.log`` (to the terminal with ``verbose``). When
    ``interrupted`` is set, the running exploration gets SIGINT (it stops its nodes) and no
    further run starts.

    Returns:
        One status per run started or reused, in order.
    """
    from launch_scripts.supervisor import Supervisor

    interrupted = interrupted or threading.Event()
    statuses: list[RunStatus] = []
    for i, spec in enumerate(specs):
        if interrupted.is_set():
            break
        run_dir = out_dir / spec.name
        head = f"[{i + 1}/{len(specs)}] {spec.name}"
        if _finished(run_dir):
            statuses.append(RunStatus(spec, run_dir, 0, True, f"{head}: reused finished run"))
            print(statuses[-1].message, flush=True)
            continue
        if run_dir.exists():  # an interrupted or failed run: start it again
            shutil.rmtree(run_dir)
        print(f"{head}: exploring ...", flush=True)
        sup = Supervisor(log_dir=None if verbose else out_dir / "logs")
        argv = explore_argv(spec, run_dir, profile=profile, distance_budget=distance_budget,
                            single_process=single_process, extra=extra)
        t0 = time.monotonic()
        sup.start(spec.name, argv)
        while sup.poll() is None and not interrupted.is_set():
            time.sleep(0.2)
        stopped = interrupted.is_set() and sup.poll() is None
        code = sup.stop_all(timeout_s=60.0)[spec.name]
        wall = time.monotonic() - t0
        if stopped:
            message = f"{head}: interrupted after {wall:.0f} s"
        elif code == 0:
            message = f"{head}: done in {wall:.0f} s{_summary(run_dir)}"
        else:
            tail = "" if verbose else "\n" + sup.log_tail(spec.name, 8)
            message = (
                f"{head}: explore exited with status {code} after {wall:.0f} s (log: "
                f"{out_dir / 'logs' / (spec.name + '.log') if not verbose else 'terminal'})"
                f"{tail}"
            )
        statuses.append(RunStatus(spec, run_dir, code, False, message))
        print(message, flush=True)
    return statuses


def _finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that ended on its own (not interrupted, no node died).

    Failed and interrupted runs write ``metrics.json`` too (nothing they found is lost), but
    a rerun of the grid runs them again.
    """
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return m.get("stop_reason") not in ("interrupted", "node_died")


def _summary(run_dir: Path) -> str:
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return ""
    rec = m.get("reconstruction") or {}
    psnr = rec.get("psnr_db")
    return (
        f": {m.get('objects_found')}/{m.get('objects_total')} objects, "
        f"{float(m.get('distance_m', 0.0)):.1f} m"
        + (f", PSNR {psnr:.2f} dB" if isinstance(psnr, int | float) else "")
    )


def grid_specs(
    scenes: Sequence[str], planners: Sequence[str], seeds: Sequence[int]
) -> list[RunSpec]:
    """Every (scene, planner, seed), scene-major."""
    return [RunSpec(str(s), p, int(k)) for s in scenes for k in seeds for p in planners]
