"""diagnostic_msgs/DiagnosticArray from named figures, and back.

A node reports its figures (train steps, loss, distance flown, ...) as one
``DiagnosticStatus`` named after the node's package; values are strings in the message:
floats use Python's shortest round-tripping ``repr``, booleans read ``true``/``false``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header

OK = 0
"""Level: everything is fine."""
WARN = 1
"""Level: degraded."""
ERROR = 2
"""Level: failing."""
STALE = 3
"""Level: no recent information."""

LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
"""Level -> name."""


def format_value(value: object) -> str:
    """Render one figure as the string a KeyValue carries.

    ``bool`` -> ``"true"``/``"false"``; integers -> decimal; floats -> shortest repr
    (``"nan"``, ``"inf"``, ``"-inf"`` for non-finite); strings unchanged.

    Raises:
        MsgError: any other type (put a string in the figures if you mean one).
    """
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(value, str):
        return value
    raise fail("figure value", "a bool, int, float or str", type(value).__name__)


def _level(level: object) -> bytes:
    if isinstance(level, bytes) and len(level) == 1:
        level = level[0]
    if (
        isinstance(level, bool)
        or not isinstance(level, numbers.Integral)
        or level not in (LEVEL_NAMES)
    ):
        raise fail("DiagnosticStatus.level", f"one of {LEVEL_NAMES}", level)
    return bytes([int(level)])


def figures_to_diagnostics(
    name: str,
    figures: Mapping[str, object],
    stamp: StampLike = None,
    level: int = OK,
    message: str = "",
    hardware_id: str = "",
) -> DiagnosticArray:
    """Build a DiagnosticArray with one status ``name`` holding ``figures`` as key/values.

    Args:
        name: status name, e.g. ``"ap_mapper"``.
        figures: key -> value (bool, int, float or str); order is kept.
        stamp: header stamp (Time, int nanoseconds or None for zero).
        level: OK, WARN, ERROR or STALE (int or the message's 1-byte form).
        message: human-readable summary.
        hardware_id: DiagnosticStatus.hardware_id.

    Raises:
        MsgError: empty name, a non-string key, an unsupported value or level.
    """
    if not isinstance(name, str) or not name:
        raise fail("DiagnosticStatus.name", "a non-empty str", name)
    if not isinstance(figures, Mapping):
        raise fail("figures", "a mapping key -> value", type(figures).__name__)
    values = []
    for key, value in figures.items():
        if not isinstance(key, str) or not key:
            raise fail("figures key", "a non-empty str", key)
        try:
            values.append(KeyValue(key=key, value=format_value(value)))
        except ValueError as err:
            raise fail(
                f"figures[{key!r}]", "a bool, int, float or str", type(value).__name__
            ) from err
    status = DiagnosticStatus(
        level=_level(level),
        name=name,
        message=str(message),
        hardware_id=str(hardware_id),
        values=values,
    )
    return DiagnosticArray(header=make_header(stamp, ""), status=[status])


def diagnostics_to_figures(msg: DiagnosticArray) -> dict[str, dict[str, str]]:
    """Return status name -> key -> value (strings) of a DiagnosticArray.

    Raises:
        MsgError: two statuses with the same name, or a repeated key within one status.
    """
    out: dict[str, dict[str, str]] = {}
    for k, status in enumerate(msg.status):
        if status.name in out:
            raise fail(f"DiagnosticArray.status[{k}].name", "a name not used before", status.name)
        values: dict[str, str] = {}
        for kv in status.values:
            if kv.key in values:
                raise fail(
                    f"DiagnosticArray.status[{k}] ({status.name!r}) key",
                    "a key not used before",
                    kv.key,
                )
            values[kv.key] = kv.value
        out[status.name] = values
    return out


def status_level(msg: DiagnosticArray, name: str) -> int:
    """Return the level (OK, WARN, ERROR, STALE) of status ``name`` in ``msg``.

    Raises:
        MsgError: no status of that name.
    """
    for status in msg.status:
        if status.name == name:
            lv = status.level
            return lv[0] if isinstance(lv, bytes) else int(lv)
    raise fail("DiagnosticArray.status", f"a status named {name!r}", [s.name for s in msg.status])


__all__ = [
    "ERROR",
    "LEVEL_NAMES",
    "OK",
    "STALE",
    "WARN",
    "diagnostics_to_figures",
    "figures_to_diagnostics",
    "format_value",
    "status_level",
]
