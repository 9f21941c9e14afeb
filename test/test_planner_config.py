"""PlannerConfig: nested configs, each field declared once, every field a dotted ROS parameter."""

from __future__ import annotations

import dataclasses
import typing
import warnings

import pytest

from ap_planner.config import (
    InformationConfig,
    PlannerConfig,
    SamplingConfig,
    TimingConfig,
    flatten_parameters,
    renamed_parameters,
)
from ap_planner.errors import PlannerError

# Valid values other than the defaults where "default + something" would not be valid.
_SPECIAL = {
    "planner": "frontier",
    "yaw.direction": -1,
    "information.aggregate": "sum",
    "information.choice": "rate",
    "sampling.goal_sampling": "uniform",
    "minsnap.method": "osqp",
    "minsnap.eps": (1e-3, 1e-5),
    "minsnap.constraint_tol": 1e-8,
    "information.window": 9,  # >= the test value of patience (6)
}


def _leaves(cls: type, prefix: str = "", instance=None) -> dict[str, tuple[object, object]]:
    """Dotted name -> (type hint, default) of every leaf field of ``cls``."""
    hints = typing.get_type_hints(cls)
    instance = instance if instance is not None else cls()
    out: dict[str, tuple[object, object]] = {}
    for f in dataclasses.fields(cls):
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_leaves(type(value), f"{prefix}{f.name}.", value))
        else:
            out[prefix + f.name] = (hints[f.name], value)
    return out


def _other_value(name: str, hint: object, default: object) -> object:
    if name in _SPECIAL:
        return _SPECIAL[name]
    if hint is bool:
        return not default
    if hint is int:
        return int(default) + 1
    if hint is float:
        return float(default) * 1.5 + 0.1 if default < 0.5 else float(default) * 0.5 + 0.05
    raise AssertionError(f"no test value for {name}: {hint}")


def _get(cfg: PlannerConfig, name: str) -> object:
    for part in name.split("."):
        cfg = getattr(cfg, part)
    return cfg


def test_every_field_is_declared_once_in_one_place() -> None:
    leaves = _leaves(PlannerConfig)
    # The sub-configs are nested, not re-declared: no leaf name at the top and in a sub-config.
    top = {n for n in leaves if "." not in n}
    nested_leaf_names = {n.rsplit(".", 1)[1] for n in leaves if "." in n}
    assert not top & nested_leaf_names
    assert {"timing.cruise_speed", "information.threshold", "sampling.n_candidates",
            "baseline.min_frontier_cells", "baseline.visited_radius", "baseline.occupied_ratio",
            "grid.allow_corner_cutting", "yaw.spin_segments", "timing.respect_limits",
            "minsnap.method", "progress.stuck_iterations", "flight_height"} <= set(leaves)
    # One default each: the node's default is the sub-config's own.
    assert PlannerConfig().information == InformationConfig()
    assert InformationConfig().reference_views == 8 and InformationConfig().distance_cost == 0.02
    assert renamed_parameters()["cruise_speed"] == "timing.cruise_speed"
    assert "flight_height" not in renamed_parameters()


@pytest.mark.ros
def test_every_field_nested_included_is_a_ros_parameter_and_round_trips(ros_ctx) -> None:
    import rclpy

    from ap_msgs_py.runtime import declare_config, parameters_from_dict

    context, _ = ros_ctx
    leaves = _leaves(PlannerConfig)
    values = {n: _other_value(n, hint, default) for n, (hint, default) in leaves.items()}
    for name, value in values.items():
        assert value != leaves[name][1], name
    node = rclpy.create_node(
        "cfg_round_trip", context=context, parameter_overrides=parameters_from_dict(values)
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # minsnap.constraint_tol
            cfg = declare_config(node, PlannerConfig)
            assert cfg == PlannerConfig.from_dict(values)
        for name, value in values.items():
            assert _get(cfg, name) == value, name
            assert node.has_parameter(name), name
            assert node.describe_parameter(name).description, f"{name} has no description"
        assert isinstance(cfg.timing, TimingConfig) and isinstance(cfg.sampling, SamplingConfig)
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_old_flat_parameter_is_refused_with_its_dotted_name(ros_ctx) -> None:
    import rclpy
    from rclpy.parameter import Parameter

    from ap_msgs_py.runtime import ConfigError, declare_config

    context, _ = ros_ctx
    node = rclpy.create_node(
        "cfg_flat", context=context, parameter_overrides=[Parameter("cruise_speed", value=0.7)]
    )
    try:
        with pytest.raises(ConfigError, match="'cruise_speed' is now 'timing.cruise_speed'"):
            declare_config(node, PlannerConfig)
    finally:
        node.destroy_node()
    bad = rclpy.create_node(
        "cfg_bad_nested", context=context,
        parameter_overrides=[Parameter("timing.cruise_speed", value=-1.0)],
    )
    try:
        with pytest.raises(ConfigError, match="TimingConfig.cruise_speed must be a finite"):
            declare_config(bad, PlannerConfig)
    finally:
        bad.destroy_node()


def test_from_dict_takes_nested_or_dotted_names_and_refuses_old_flat_ones() -> None:
    nested = {"seed": 2, "timing": {"cruise_speed": 0.7}, "information": {"threshold": 0.3}}
    cfg = PlannerConfig.from_dict(nested)
    assert cfg == PlannerConfig.from_dict(flatten_parameters(nested))
    assert flatten_parameters(nested)["timing.cruise_speed"] == 0.7
    assert cfg.timing.cruise_speed == 0.7 and cfg.information.threshold == 0.3 and cfg.seed == 2
    with pytest.raises(PlannerError, match="'cruise_speed'; it is now 'timing.cruise_speed'"):
        PlannerConfig.from_dict({"cruise_speed": 0.5})
    with pytest.raises(PlannerError, match="unknown PlannerConfig parameter 'timing.nope'"):
        PlannerConfig.from_dict({"timing": {"nope": 1}})
    with pytest.raises(PlannerError, match="must be a TimingConfig"):
        PlannerConfig(timing={"cruise_speed": 1.0})  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [{"wait_stall_s": 0.0}, {"wait_stall_s": -1.0},
                                 {"wait_stall_s": float("nan")}, {"wait_stall_limit": -1},
                                 {"wait_stall_limit": 1.5}, {"respin_after_s": -1.0},
                                 {"respin_after_s": float("nan")}, {"max_respins": -1},
                                 {"max_respins": 0.5}])
def test_stall_watchdog_settings_are_checked(bad) -> None:
    name = next(iter(bad))
    with pytest.raises(PlannerError, match=name):
        PlannerConfig(**bad)
    PlannerConfig(wait_stall_limit=0)  # 0: warn for ever
