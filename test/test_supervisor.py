from __future__ import annotations

import os
import signal
import sys
import time

from launch_scripts.supervisor import Supervisor


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); read its state.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_poll_names_the_child_that_died(tmp_path) -> None:
    sup = Supervisor(log_dir=tmp_path)
    sup.start("sleeper", ["python", "-c", "import time; time.sleep(30)"])
    sup.start("crasher", ["python", "-c", "import sys; print('boom'); sys.exit(3)"])
    try:
        deadline = time.monotonic() + 10
        dead = None
        while dead is None and time.monotonic() < deadline:
            dead = sup.poll()
            time.sleep(0.05)
        assert dead is not None and dead.name == "crasher" and dead.returncode == 3
        assert "node 'crasher' exited with status 3" in dead.describe()
        assert "boom" in sup.log_tail("crasher")
    finally:
        codes = sup.stop_all(timeout_s=5)
    assert codes["crasher"] == 3
    assert not _alive(sup.pid("sleeper"))


def test_stop_all_escalates_when_sigint_is_ignored(tmp_path) -> None:
    sup = Supervisor()
    code = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)"
    sup.start("stubborn", [sys.executable, "-c", code])
    time.sleep(0.5)
    t0 = time.monotonic()
    codes = sup.stop_all(timeout_s=1.0)
    assert codes["stubborn"] == -signal.SIGTERM
    assert time.monotonic() - t0 < 6


def test_stop_one_child_keeps_the_others_and_is_not_reported_dead(tmp_path) -> None:
    sup = Supervisor(log_dir=tmp_path)
    # A shell's background job (nohup ... &) inherits SIGINT ignored; Python then installs no
    # KeyboardInterrupt handler, so the child restores it.
    child = ("import signal, time; signal.signal(signal.SIGINT, signal.default_int_handler); "
             "print('ready', flush=True); time.sleep(30)")
    sup.start("a", ["python", "-c", child])
    sup.start("b", ["python", "-c", child])
    try:
        # Wait until both interpreters are up: a SIGINT during start-up (a loaded machine
        # takes seconds) can be swallowed by the import machinery.
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
            (tmp_path / f"{n}.log").exists() and b"ready" in (tmp_path / f"{n}.log").read_bytes()
            for n in ("a", "b")
        ):
            time.sleep(0.05)
        # SIGINT ends a sleeping Python child (KeyboardInterrupt re-raised as the signal).
        assert sup.stop("a", timeout_s=20) in (-signal.SIGINT, 1)
        assert not _alive(sup.pid("a")) and _alive(sup.pid("b"))
        assert sup.poll() is None
    finally:
        sup.stop_all(timeout_s=5)
