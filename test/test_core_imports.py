"""Importing any core module of the project must not import rclpy.

Runs in a fresh interpreter so imports made by other tests cannot hide or cause a failure.
Modules are discovered with pkgutil.walk_packages, so modules added later are covered too;
only node.py, runtime.py and __main__.py (the ROS glue) are skipped.
"""

import json
import subprocess
import sys
import textwrap

import pytest

PACKAGES = ("ap_sim", "ap_mapper", "ap_planner", "ap_msgs_py")
SKIPPED = ("node", "runtime", "__main__")

SCRIPT = textwrap.dedent(
    """
    import importlib, json, pkgutil, sys, traceback

    packages, skipped = json.loads(sys.argv[1])
    report = {"modules": [], "rclpy_by": None, "errors": {}}

    def walk_error(name):
        report["errors"][name] = traceback.format_exc(limit=3)

    for pkg_name in packages:
        pkg = importlib.import_module(pkg_name)
        names = [pkg_name] + [
            info.name
            for info in pkgutil.walk_packages(pkg.__path__, pkg_name + ".", onerror=walk_error)
        ]
        for name in names:
            if name.rsplit(".", 1)[-1] in skipped:
                continue
            try:
                importlib.import_module(name)
            except Exception:
                report["errors"][name] = traceback.format_exc(limit=3)
                continue
            report["modules"].append(name)
            if report["rclpy_by"] is None and "rclpy" in sys.modules:
                report["rclpy_by"] = name
    print(json.dumps(report))
    """
)


@pytest.mark.slow
def test_core_modules_do_not_import_rclpy():
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps([PACKAGES, SKIPPED])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not report["errors"], "core modules failed to import:\n" + "\n".join(
        f"{name}:\n{tb}" for name, tb in report["errors"].items()
    )
    # The walk really covered the packages (guards against an empty discovery).
    for pkg in PACKAGES:
        assert pkg in report["modules"]
    assert "ap_msgs_py.image" in report["modules"]
    assert "ap_planner.render_round" in report["modules"]  # the node's render-round core
    assert "ap_msgs_py.runtime" not in report["modules"]
    assert report["rclpy_by"] is None, (
        f"importing {report['rclpy_by']} pulled in rclpy; only node.py/runtime.py may"
    )


def test_checker_detects_rclpy():
    # The same check, fed a module that does import rclpy, must report it.
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps([["ap_msgs_py"], ["node", "__main__"]])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["rclpy_by"] == "ap_msgs_py.runtime"


def test_bag_reading_and_comparison_parts_do_not_import_rclpy():
    # The pieces split out of launch_scripts/replay.py and compare.py need no ROS.
    mods = ["launch_scripts.mcap_check", "launch_scripts.bag_reader",
            "launch_scripts.compare_stats", "launch_scripts.compare_plot",
            "launch_scripts.compare_run"]
    script = (
        "import importlib, sys\n"
        f"for m in {mods!r}:\n"
        "    importlib.import_module(m)\n"
        "    assert 'rclpy' not in sys.modules, m\n"
        "    assert importlib.import_module(m).__all__, m\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-4000:]
