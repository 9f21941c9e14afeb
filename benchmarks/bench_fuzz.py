"""Coverage-guided fuzzing of every parser of untrusted input (atheris / libFuzzer).

Runs each target of ``test/fuzz_targets.py`` in its own process for ``--seconds`` under
atheris, with our packages instrumented for coverage, a per-input timeout (a hang is a
failure) and an RSS limit (so is a runaway allocation). Prints the inputs tried per target
and the failures found; each crashing input is copied to ``test/data/fuzz/found/`` where
``test/test_fuzz_parsers.py`` replays it (commit it with the fix). Without atheris it falls
back to hypothesis for the same time.

    .venv/bin/python benchmarks/bench_fuzz.py [--seconds 20] [--targets msgs_image bag ...]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
FOUND = ROOT / "test" / "data" / "fuzz" / "found"
PACKAGES = ["ap_msgs_py", "ap_sim", "ap_mapper", "launch_scripts"]


def _child_atheris(name: str, seconds: float, corpus: Path, crashes: Path) -> None:
    import atheris

    with atheris.instrument_imports(include=PACKAGES):
        import fuzz_targets as ft

        import ap_mapper.checkpoint
        import ap_mapper.information  # noqa: E401,F401
        import ap_msgs_py  # noqa: E401,F401
    target = ft.TARGETS[name]
    seed = ft.SEEDS.get(name)
    if seed is not None:
        (corpus / "seed").write_bytes(seed())
    elif name == "checkpoint_state":
        ft._checkpoint_seed()
    atheris.Setup([sys.argv[0], f"-max_total_time={int(seconds)}", "-timeout=20",
                   "-rss_limit_mb=6144", "-max_len=8192", f"-artifact_prefix={crashes}/",
                   "-print_final_stats=1", str(corpus)], target)
    atheris.Fuzz()


def _child_hypothesis(name: str, seconds: float, crashes: Path) -> None:
    import fuzz_targets as ft
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    target = ft.TARGETS[name]
    seed = ft.SEEDS.get(name)
    count = [0]
    deadline = time.monotonic() + seconds
    if seed is not None:
        s = seed()
        edit = st.tuples(st.integers(0, 2**30), st.integers(0, 3), st.integers(0, 255))
        strategy = st.lists(edit, min_size=1, max_size=6).map(lambda e: ft.mutate(s, e))
    else:
        strategy = st.binary(max_size=2048)

    @settings(max_examples=10**7, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def run(data):
        if time.monotonic() > deadline:
            return
        count[0] += 1
        try:
            target(data)
        except Exception:
            (crashes / f"crash-{hashlib.sha1(data).hexdigest()}").write_bytes(data)
            raise

    try:
        run()
    except Exception as err:  # noqa: BLE001 - reported as a failure below
        print(f"failure: {type(err).__name__}: {err}", file=sys.stderr)
    print(f"Done {count[0]} runs", file=sys.stderr)


def _run_target(name: str, seconds: float, engine: str) -> tuple[int, int, float, str]:
    work = Path(tempfile.mkdtemp(prefix=f"fuzz_{name}_"))
    corpus, crashes = work / "corpus", work / "crashes"
    corpus.mkdir()
    crashes.mkdir()
    cmd = [sys.executable, __file__, "--child", name, "--engine", engine, "--seconds",
           str(seconds), "--work", str(work)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 300,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    wall = time.monotonic() - t0
    log = proc.stdout + proc.stderr
    m = re.findall(r"Done (\d+) runs", log) or re.findall(r"#(\d+)\s", log)
    runs = int(m[-1]) if m else 0
    found = sorted(crashes.glob("*")) + sorted(corpus.parent.glob("crash-*"))
    FOUND.mkdir(parents=True, exist_ok=True) if found else None
    for f in found:
        shutil.copy(f, FOUND / f"{name}-{f.name.split('-')[-1][:16]}.bin")
    why = ""
    if found or proc.returncode not in (0,):
        tail = [ln for ln in log.splitlines() if "Error" in ln or "error" in ln][-3:]
        why = " | ".join(tail)[:300]
    shutil.rmtree(work, ignore_errors=True)
    return runs, len(found) or (1 if proc.returncode else 0), wall, why


def main(argv: list[str] | None = None) -> int:
    import fuzz_targets as ft

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="fuzzing time per target")
    p.add_argument("--targets", nargs="*", default=list(ft.TARGETS))
    p.add_argument("--engine", choices=["auto", "atheris", "hypothesis"], default="auto")
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--work", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    engine = args.engine
    if engine == "auto":
        try:
            import atheris  # noqa: F401

            engine = "atheris"
        except ImportError:
            engine = "hypothesis"
    if args.child:
        work = Path(args.work)
        if engine == "atheris":
            _child_atheris(args.child, args.seconds, work / "corpus", work / "crashes")
        else:
            _child_hypothesis(args.child, args.seconds, work / "crashes")
        return 0
    print(f"engine: {engine}, {args.seconds:g} s per target, python {sys.version.split()[0]}")
    print(f"{'target':26s} {'inputs':>9s} {'inputs/s':>9s} {'failures':>8s}")
    total_runs = total_fail = 0
    for name in args.targets:
        runs, fails, wall, why = _run_target(name, args.seconds, engine)
        total_runs += runs
        total_fail += fails
        print(f"{name:26s} {runs:9d} {runs / max(args.seconds, 1e-9):9.0f} {fails:8d}"
              + (f"  {why}" if why else ""), flush=True)
    print(f"{'total':26s} {total_runs:9d} {'':9s} {total_fail:8d}")
    if total_fail:
        print(f"crashing inputs copied to {FOUND.relative_to(ROOT)}/: add the fix and commit them")
    return 1 if total_fail else 0


if __name__ == "__main__":
    sys.exit(main())
