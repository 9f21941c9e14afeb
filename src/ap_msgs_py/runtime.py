"""ROS 2 runtime helpers shared by every node, launcher and test.

This is the only module of ``ap_msgs_py`` that imports rclpy. It keeps discovery on this host,
selects Fast DDS with the shipped shared-memory profile, builds the QoS profiles, turns a
frozen config dataclass into declared ROS parameters, and runs nodes with clean shutdown.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import signal
import sys
import textwrap
import threading
import time
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ap_msgs_py.environment import ConfigError, configure_environment, fastdds_profile_path
from ap_msgs_py.stamps import ns_to_stamp, stamp_to_ns
from ap_msgs_py.topics import QOS_PROFILES

__all__ = [
    "ConfigError",
    "configure_environment",
    "declare_config",
    "fastdds_profile_path",
    "field_docs",
    "light_executor",
    "ns_to_stamp",
    "parameters_from_dict",
    "qos",
    "run_nodes",
    "spin_until",
    "stamp_to_ns",
]

T = TypeVar("T")

def qos(kind: str, depth: int | None = None) -> QoSProfile:
    """Rclpy QoS profile for a kind of :data:`ap_msgs_py.topics.QOS_PROFILES`.

    Kinds: ``sensor`` (reliable, keep last 10: observations are the mapper's training data),
    ``reliable``, ``latched`` (transient-local, keep last 1: late joiners get the last
    message) and ``best_effort`` (for viewers).

    Raises:
        ConfigError: unknown kind.
    """
    desc = QOS_PROFILES.get(kind)
    if desc is None:
        raise ConfigError(f"unknown QoS kind {kind!r}; expected one of {sorted(QOS_PROFILES)}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=desc.depth if depth is None else depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if desc.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if desc.durability == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def spin_until(
    executor: Executor, predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01
) -> bool:
    """Spin ``executor`` in bounded steps until ``predicate()`` is true or time runs out.

    Returns:
        Whether the predicate became true within ``timeout_s`` seconds.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return bool(predicate())
        executor.spin_once(timeout_sec=min(step_s, remaining))


def field_docs(cls: type) -> dict[str, str]:
    """Docstrings written under each field of a dataclass (a string right after the field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0]
        if not isinstance(body, ast.ClassDef):
            continue
        stmts = body.body
        for stmt, nxt in zip(stmts, stmts[1:], strict=False):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def _coerce(value: Any, hint: Any, name: str) -> Any:
    """Convert a ROS parameter value to the dataclass field's declared type."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None or value == "" and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    try:
        if hint is bool:
            if isinstance(value, str):
                if value.lower() in ("true", "1", "yes"):
                    return True
                if value.lower() in ("false", "0", "no"):
                    return False
                raise ValueError(value)
            return bool(value)
        if hint is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if hint is float:
            return float(value)
        if hint is str:
            return str(value)
        if origin is tuple:
            elem = args[0] if args else Any
            if elem is Any:
                return tuple(value)
            return tuple(_coerce(v, elem, name) for v in value)
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"parameter '{name}' expects {getattr(hint, '__name__', hint)}, got {value!r}"
        ) from err
    return value


def _ros_default(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def _nested(hint: Any) -> bool:
    """Whether a field's type is a dataclass, declared as dotted parameters."""
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _field_default(cls: type, f: dataclasses.Field, instance: Any) -> Any:
    if instance is not None:
        return getattr(instance, f.name)
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ConfigError(f"config field {cls.__name__}.{f.name} needs a default")


def _config_leaves(
    cls: type, prefix: str = "", instance: Any = None
) -> list[tuple[str, Any, Any, str]]:
    """``(name, hint, default, doc)`` of every parameter of ``cls``.

    A nested dataclass field recurses under ``field.``; its defaults are those of the field's
    default instance.
    """
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, Any, Any, str]] = []
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name, Any)
        default = _field_default(cls, f, instance)
        if _nested(hint):
            out.extend(_config_leaves(hint, f"{prefix}{f.name}.", default))
        else:
            out.append((prefix + f.name, hint, default, docs.get(f.name, "")))
    return out


def _build_config(cls: type, values: Mapping[str, Any], prefix: str = "") -> Any:
    """The (nested) dataclass ``cls`` from the dotted ``values``.

    A nested field given whole (an instance under its own name) is taken as it is.
    """
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        name = prefix + f.name
        hint = hints.get(f.name, Any)
        if name in values:
            kwargs[f.name] = values[name]
        elif _nested(hint):
            kwargs[f.name] = _build_config(hint, values, name + ".")
    return cls(**kwargs)


def declare_config(
    node: Node, cls: type[T], overrides: Mapping[str, Any] | None = None, prefix: str = ""
) -> T:
    """Declare every field of the frozen dataclass ``cls`` as a ROS parameter; build it once.

    Each field becomes parameter ``prefix + name`` with the field's default and its docstring
    as the description; a field whose type is itself a dataclass is declared field by field
    under dotted names (``timing.cruise_speed``), recursively, and built back from them.
    Values given at start-up (``--ros-args --params-file``, or the node's
    ``parameter_overrides``) win over the defaults; ``overrides`` (dotted names) win over both.

    Raises:
        ConfigError: a value has the wrong type, the dataclass rejects the combination, or
            a start-up parameter uses the old flat name of a nested field (``cruise_speed``
            for ``timing.cruise_speed``).
    """
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"{cls!r} is not a dataclass")
    values: dict[str, Any] = {}
    for key, hint, default, doc in _config_leaves(cls):
        name = prefix + key
        descriptor = ParameterDescriptor(description=doc, dynamic_typing=True)
        ros_default = _ros_default(default)
        if ros_default is None:
            ros_default = ""
        node.declare_parameter(name, ros_default, descriptor)
        value = node.get_parameter(name).value
        values[key] = _coerce(value, hint, name)
    _refuse_flat_names(node, values, prefix)
    if overrides:
        parts = [k.split(".") for k in values]
        nested = {".".join(p[:i]) for p in parts for i in range(1, len(p))}
        unknown = set(overrides) - set(values) - nested
        if unknown:
            raise ConfigError(f"unknown {cls.__name__} fields in overrides: {sorted(unknown)}")
        values.update(overrides)
    try:
        return _build_config(cls, values)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid {cls.__name__} for node '{node.get_name()}': {err}") from err


def _refuse_flat_names(node: Node, values: Mapping[str, Any], prefix: str) -> None:
    """Refuse an old flat name (``cruise_speed`` for ``timing.cruise_speed``), saying where.

    That is a start-up parameter named like the leaf of a dotted one, not declared itself.
    """
    given = getattr(node, "_parameter_overrides", None) or {}
    moved: dict[str, str] = {}
    for key in values:
        if "." in key:
            moved.setdefault(prefix + key.rsplit(".", 1)[1], prefix + key)
    stale = sorted(n for n in given if n in moved and not node.has_parameter(n))
    if stale:
        where = ", ".join(f"'{n}' is now '{moved[n]}'" for n in stale)
        raise ConfigError(f"node '{node.get_name()}': unknown parameter {where}")


def parameters_from_dict(values: Mapping[str, Any]) -> list[Parameter]:
    """``{"width": 64}`` -> ``[Parameter("width", value=64)]`` for ``parameter_overrides``."""
    return [Parameter(k, value=_ros_default(v)) for k, v in values.items()]


def _drain(executor: Executor, timeout_s: float) -> None:
    """Wait (bounded) for the callbacks the executor has handed to its threads.

    Jazzy's ``MultiThreadedExecutor.shutdown`` does not wait for them, so destroying the
    nodes right after the spin let the last callbacks run into destroyed handles and print
    "The following exception was never retrieved: cannot use Destroyable" at every exit.
    rclpy keeps those tasks in ``_futures`` (there is no public accessor); without it this
    is a no-op. A callback that did fail is reported on stderr.
    """
    deadline = time.monotonic() + timeout_s
    for task in list(getattr(executor, "_futures", ())):
        while not task.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        err = task.exception() if task.done() else None  # retrieving marks it fetched
        if err is not None:
            print(f"warning: a callback failed while shutting down: {err!r}", file=sys.stderr)


def light_executor(context: Context) -> Executor:
    """A single-threaded executor that costs little per message: rclpy's EventsExecutor.

    Jazzy's Python executors rebuild and scan their wait set in Python at every wake-up: on
    the development machine about 2 ms of CPU per message for the single- and multi-threaded
    ones, against 0.1-0.55 ms for the EventsExecutor, and on a quiet machine the
    multi-threaded one can spin at most of a core (``benchmarks/bench_executor.py``). On two
    cores that CPU is taken from the mapper's training. Its callbacks run one at a time on
    the spinning thread, so give each node whose callbacks must not wait for another's its
    own executor and thread. Falls back to the SingleThreadedExecutor where this rclpy has
    no EventsExecutor.
    """
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def run_nodes(
    factories: Sequence[Callable[[Context], Node]],
    argv: Iterable[str] | None = None,
    num_threads: int | None = None,
    light: bool = False,
) -> int:
    """Init rclpy, build nodes, spin them in one executor, shut down cleanly.

    Used by each package's ``main()`` (one factory) and by the single-process launcher (all
    three). SIGINT and SIGTERM end the spin; every node is destroyed and the context shut
    down in ``finally``.

    Args:
        factories: callables ``context -> Node``.
        argv: command line including ``--ros-args ...``; None reads ``sys.argv``.
        num_threads: executor threads (None: rclpy's default).
        light: spin on :func:`light_executor` (one thread) instead of a
            MultiThreadedExecutor: for nodes whose callbacks all share the node's default,
            mutually exclusive callback group, which runs them one at a time anyway.

    Returns:
        Process exit code: 0 on a clean stop, 1 if a node failed to start.
    """
    args = list(sys.argv if argv is None else argv)
    context = Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_signal)
        signal.signal(signal.SIGINT, _on_signal)
    nodes: list[Node] = []
    executor = (light_executor(context) if light
                else MultiThreadedExecutor(num_threads=num_threads, context=context))
    code = 0
    try:
        for factory in factories:
            nodes.append(factory(context))
        for node in nodes:
            executor.add_node(node)
        while context.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        code = 1
    finally:
        _drain(executor, timeout_s=5.0)
        for node in nodes:
            executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        context.try_shutdown()
    return code
