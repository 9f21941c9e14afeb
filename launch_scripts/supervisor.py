"""Child-process supervision for the launchers: start, watch, forward Ctrl-C, clean up.

Plain Python, no rclpy. Each node runs as ``python -m <package> --ros-args ...`` in its own
process group, so a Ctrl-C in the terminal reaches only the launcher, which forwards SIGINT to
every child, waits, then escalates to SIGTERM and SIGKILL. Children also get SIGTERM from the
kernel if the launcher itself dies (``PR_SET_PDEATHSIG``), so no node outlives its launcher.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

__all__ = ["ChildExit", "Supervisor"]

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass(frozen=True)
class ChildExit:
    """A child that ended on its own."""

    name: str
    """The node's name as given to :meth:`Supervisor.start`."""
    returncode: int
    """Its exit status (negative: killed by that signal)."""
    log: Path | None
    """Where its output went, if logged to a file."""

    def describe(self) -> str:
        """One line for people: which node, how it ended, where to look."""
        how = (
            f"killed by signal {-self.returncode}"
            if self.returncode < 0
            else f"exited with status {self.returncode}"
        )
        where = f"; its log: {self.log}" if self.log else ""
        return f"node '{self.name}' {how}{where}"


class Supervisor:
    """Starts named child processes and stops them all, whatever happens."""

    def __init__(self, log_dir: Path | None = None) -> None:
        """Create an empty supervisor; child output goes to ``log_dir/<name>.log`` if given."""
        self._log_dir = log_dir
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, IO[bytes]] = {}
        self._stopping = False
        self._stopped: set[str] = set()

    @property
    def names(self) -> list[str]:
        """Names of the children started so far."""
        return list(self._procs)

    def pid(self, name: str) -> int:
        """Process id of child ``name``."""
        return self._procs[name].pid

    def start(
        self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None
    ) -> subprocess.Popen[bytes]:
        """Start ``argv`` as child ``name``; ``argv[0] == "python"`` means this interpreter."""
        if name in self._procs:
            raise ValueError(f"a child named '{name}' is already running")
        cmd = [sys.executable if argv[0] == "python" else argv[0], *argv[1:]]
        out: IO[bytes] | None = None
        if self._log_dir is not None:
            self._log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self._log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop_all
            self._logs[name] = out
        proc = subprocess.Popen(
            cmd,
            env=dict(os.environ if env is None else env),
            stdout=out,
            stderr=subprocess.STDOUT if out is not None else None,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        self._procs[name] = proc
        return proc

    def poll(self) -> ChildExit | None:
        """The first child that has ended on its own, or None while all run."""
        if self._stopping:
            return None
        for name, proc in self._procs.items():
            if name in self._stopped:
                continue
            code = proc.poll()
            if code is not None:
                log = self._log_dir / f"{name}.log" if self._log_dir else None
                return ChildExit(name=name, returncode=code, log=log)
        return None

    def log_tail(self, name: str, lines: int = 15) -> str:
        """Last lines a child wrote to its log (empty when not logging to files)."""
        if self._log_dir is None:
            return ""
        path = self._log_dir / f"{name}.log"
        if not path.exists():
            return ""
        text = path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def stop(self, name: str, timeout_s: float = 10.0) -> int:
        """Stop one child (SIGINT, then SIGTERM, then SIGKILL); the others keep running.

        It is no longer reported by :meth:`poll`.
        """
        proc = self._procs[name]
        steps = ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
        for sig, wait in steps:
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self._stopped.add(name)
        return proc.wait()

    def stop_all(self, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT every child's group, then SIGTERM, then SIGKILL; return their exit codes."""
        self._stopping = True
        steps = ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
        for sig, wait in steps:
            alive = [p for p in self._procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)
        for log in self._logs.values():
            log.close()
        return {name: proc.wait() for name, proc in self._procs.items()}
