"""Build and load the CPU kernels of `_hashgrid.cpp` (hash-grid encode/scatter, sparse Adam).

The source is compiled once per user, torch version, compiler and CPU with the system's g++
straight into a shared library (no ninja, no Python headers: the ops are registered with
TORCH_LIBRARY and loaded by `torch.ops.load_library`), cached under
`$AP_MAPPER_CACHE` or `$XDG_CACHE_HOME/ap_mapper` (default `~/.cache/ap_mapper`) in a file
named by a hash of all of these; the build runs in a background thread while the torch path
serves (see :func:`ops`). Any failure (no compiler, a build or load error) leaves the torch
path in use, with one warning per process. `AP_MAPPER_NATIVE=0` forces the torch path.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import torch

_SOURCE = Path(__file__).with_name("_hashgrid.cpp")
_FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno",
          "-fopenmp", "-std=c++17", "-shared", "-fPIC", "-DNDEBUG", "-w")
_lock = threading.Lock()
_state: dict[str, object] = {}
"""'ops': the loaded namespace (torch.ops.ap_hashgrid) or None after a failure; 'thread':
the background build."""


def _cpu_key() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return line
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cache_dir() -> Path:
    """Where built libraries live."""
    env = os.environ.get("AP_MAPPER_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ap_mapper"


def _compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")


def _library_path(cxx: str) -> Path:
    src = _SOURCE.read_bytes()
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True,
                             timeout=60).stdout
    key = hashlib.sha256(b"\0".join([
        src, torch.__version__.encode(), torch.__file__.encode(), cxx.encode(),
        version.encode(), " ".join(_FLAGS).encode(), _cpu_key().encode(),
    ])).hexdigest()[:16]
    return cache_dir() / f"ap_hashgrid_{key}.so"


def _build(cxx: str) -> Path:
    from torch.utils import cpp_extension

    out = _library_path(cxx)
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    inc = [f"-I{p}" for p in cpp_extension.include_paths()]
    libdirs = cpp_extension.library_paths()
    libs = [f"-L{p}" for p in libdirs] + [f"-Wl,-rpath,{p}" for p in libdirs]
    abi = int(torch._C._GLIBCXX_USE_CXX11_ABI)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        cmd = [cxx, *_FLAGS, f"-D_GLIBCXX_USE_CXX11_ABI={abi}", *inc, str(_SOURCE), "-o", tmp,
               *libs, "-lc10", "-ltorch_cpu", "-ltorch"]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        if res.returncode != 0:
            raise RuntimeError(f"{cxx} failed ({res.returncode}): {res.stderr[-2000:]}")
        os.replace(tmp, out)  # atomic: a concurrent build of the same key writes the same file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _disabled() -> bool:
    return os.environ.get("AP_MAPPER_NATIVE", "1").strip().lower() in ("0", "false", "no", "off")


def _load_library(path: Path) -> object:
    if not hasattr(torch.ops.ap_hashgrid, "encode"):
        torch.ops.load_library(str(path))
    return torch.ops.ap_hashgrid


def _finish(build: bool) -> None:
    """Load (building first when `build`) and record the outcome; warn once on failure."""
    try:
        cxx = _compiler()
        if cxx is None:
            raise RuntimeError("no C++ compiler (g++) found")
        result = _load_library(_build(cxx) if build else _library_path(cxx))
    except Exception as err:  # noqa: BLE001 -- any failure means the torch path
        result = None
        warnings.warn(f"ap_mapper: the compiled hash-grid kernels are unavailable ({err}); "
                      f"using the torch path", stacklevel=2)
    with _lock:
        _state["ops"] = result


def ops(wait: bool = False) -> object | None:
    """The compiled ops (torch.ops.ap_hashgrid), or None while the torch path is to be used.

    A library already in the cache is loaded at the first call. Otherwise the first call
    starts building it in a background thread (tens of seconds) and the callers use the
    torch path until it is ready (the results are the same), so a first run never stalls a
    training step or a render; `wait` blocks until the build is done. A failure warns once
    and leaves None for the rest of the process.
    """
    if "ops" in _state:
        return _state["ops"]
    with _lock:
        if "ops" in _state:
            return _state["ops"]
        if _disabled():
            _state["ops"] = None
            return None
        thread = _state.get("thread")
        if thread is None:
            try:
                cxx = _compiler()
                cached = cxx is not None and _library_path(cxx).exists()
            except Exception:  # noqa: BLE001 -- _finish reports it
                cached = False
            if cached:
                thread = None
            else:
                thread = threading.Thread(target=_finish, args=(True,), daemon=True,
                                          name="ap_mapper-native-build")
                _state["thread"] = thread
                thread.start()
    if thread is None:
        _finish(build=False)
        return _state["ops"]
    if wait:
        thread.join()
        return _state.get("ops")
    return None


def disable() -> None:
    """Use the torch path from now on in this process (tests, fallbacks)."""
    with _lock:
        _state["ops"] = None


def reset() -> None:
    """Forget the outcome of the last load, so the next :func:`ops` call tries again."""
    with _lock:
        thread = _state.get("thread")
    if thread is not None:
        thread.join()
    with _lock:
        _state.clear()


__all__ = ["cache_dir", "disable", "ops", "reset"]
