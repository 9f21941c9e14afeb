import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from hypothesis import given, settings
from hypothesis import strategies as st

from ap_msgs_py import (
    ERROR,
    STATUS_ABORTED,
    STATUS_EXECUTING,
    STATUS_SUCCEEDED,
    MsgError,
    diagnostics_to_figures,
    figures_to_diagnostics,
    goal_status_to_id,
    is_terminal,
    make_goal_status,
    ns_to_stamp,
    stamp_to_ns,
    status_level,
    status_name,
)


def test_figures_round_trip():
    figs = {
        "train_steps": 1200,
        "loss": 0.0123,
        "terminated": False,
        "device": "cpu",
        "steps_per_s": np.float32(12.5),
        "best_pi": float("nan"),
    }
    msg = figures_to_diagnostics("ap_mapper", figs, 77, level=ERROR, message="slow")
    assert stamp_to_ns(msg.header.stamp) == 77
    assert msg.status[0].level == b"\x02" and msg.status[0].message == "slow"
    out = diagnostics_to_figures(msg)
    assert out == {
        "ap_mapper": {
            "train_steps": "1200",
            "loss": "0.0123",
            "terminated": "false",
            "device": "cpu",
            "steps_per_s": "12.5",
            "best_pi": "nan",
        }
    }
    assert list(out["ap_mapper"]) == list(figs)  # order kept
    assert status_level(msg, "ap_mapper") == ERROR


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=8),
                       st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(),
                                 st.text(max_size=8)), max_size=6))  # fmt: skip
def test_figures_property(figs):
    out = diagnostics_to_figures(figures_to_diagnostics("n", figs))["n"]
    assert list(out) == list(figs)
    for k, v in figs.items():
        if isinstance(v, bool):
            assert out[k] == ("true" if v else "false")
        elif isinstance(v, int):
            assert int(out[k]) == v
        elif isinstance(v, float):
            assert float(out[k]) == v
        else:
            assert out[k] == v


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_diagnostics_bad_inputs():
    assert "DiagnosticStatus.name" in _err(figures_to_diagnostics, "", {})
    assert "figures['x']" in _err(figures_to_diagnostics, "n", {"x": [1, 2]})
    assert "level" in _err(figures_to_diagnostics, "n", {}, level=7)
    msg = figures_to_diagnostics("n", {"a": 1})
    msg.status.append(msg.status[0])
    assert "status[1].name" in _err(diagnostics_to_figures, msg)
    assert "'missing'" in _err(status_level, msg, "missing")


def test_goal_status_round_trip():
    tid = 1_700_000_000_123_456_789
    msg = make_goal_status(tid, STATUS_EXECUTING)
    assert stamp_to_ns(msg.goal_info.stamp) == tid
    assert int.from_bytes(bytes(msg.goal_info.goal_id.uuid), "little") == tid
    assert goal_status_to_id(msg) == (tid, STATUS_EXECUTING)
    same = make_goal_status(tid, STATUS_SUCCEEDED, ns_to_stamp(tid))
    assert goal_status_to_id(same).status == STATUS_SUCCEEDED
    assert is_terminal(STATUS_ABORTED) and not is_terminal(STATUS_EXECUTING)
    assert status_name(STATUS_SUCCEEDED) == "succeeded"


@settings(max_examples=40, deadline=None)
@given(tid=st.integers(0, (2**31 - 1) * 10**9), code=st.integers(0, 6))
def test_goal_status_property(tid, code):
    assert goal_status_to_id(make_goal_status(tid, code)) == (tid, code)


def test_goal_status_bad_inputs():
    assert "GoalStatus.status" in _err(make_goal_status, 5, 9)
    text = _err(make_goal_status, 5, STATUS_EXECUTING, 6)
    assert "goal_info.stamp" in text and "6 ns" in text
    assert "trajectory_id" in _err(make_goal_status, -1, STATUS_EXECUTING)
    msg = make_goal_status(5, STATUS_EXECUTING)
    msg.goal_info.stamp = ns_to_stamp(6)
    assert "goal_id" in _err(goal_status_to_id, msg)
    assert "GoalStatus.status" in _err(goal_status_to_id, GoalStatus(status=42))
