"""Stamps and headers without rclpy: builtin_interfaces/Time <-> integer nanoseconds.

A stamp argument anywhere in ap_msgs_py may be a ``builtin_interfaces/Time``, an ``int`` of
nanoseconds since the epoch (``sec * 1_000_000_000 + nanosec``, the project's id convention)
or ``None`` (time zero).
"""

from __future__ import annotations

import math
import numbers

from builtin_interfaces.msg import Duration, Time
from std_msgs.msg import Header

from ap_msgs_py.errors import fail

NS_PER_S = 1_000_000_000
"""Nanoseconds per second."""

_INT32_MAX = 2**31 - 1

StampLike = Time | int | None
"""What a ``stamp`` argument accepts: a Time, integer nanoseconds, or None (zero)."""


def stamp_to_ns(stamp: Time) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds (``sec * 1e9 + nanosec``)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Return integer nanoseconds as a builtin_interfaces/Time.

    Raises:
        MsgError: if ``ns`` is not an integer or does not fit Time (0 <= sec < 2**31).
    """
    if isinstance(ns, bool) or not isinstance(ns, numbers.Integral):
        raise fail("stamp", "a Time, an int of nanoseconds or None", type(ns).__name__)
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not 0 <= sec <= _INT32_MAX:
        raise fail("stamp", f"nanoseconds in [0, {(_INT32_MAX + 1) * NS_PER_S})", ns)
    return Time(sec=sec, nanosec=nanosec)


def to_stamp(stamp: StampLike) -> Time:
    """Normalise a stamp argument (Time, int nanoseconds or None) to a new Time."""
    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return Time(sec=stamp.sec, nanosec=stamp.nanosec)
    return ns_to_stamp(stamp)


def make_header(stamp: StampLike = None, frame_id: str = "") -> Header:
    """Build a std_msgs/Header from a stamp argument and a frame id."""
    if not isinstance(frame_id, str):
        raise fail("Header.frame_id", "a str", type(frame_id).__name__)
    return Header(stamp=to_stamp(stamp), frame_id=frame_id)


def seconds_to_duration(t: float) -> Duration:
    """Return float seconds (>= 0, finite) as a Duration rounded to the nanosecond."""
    ok = math.isfinite(float(t)) and 0 <= round(float(t) * NS_PER_S) // NS_PER_S <= _INT32_MAX
    if not ok:
        raise fail("Duration", f"finite seconds in [0, {_INT32_MAX + 1})", t)
    ns = round(float(t) * NS_PER_S)
    sec, nanosec = divmod(ns, NS_PER_S)
    return Duration(sec=sec, nanosec=nanosec)


def duration_to_seconds(d: Duration) -> float:
    """Return a Duration as float seconds."""
    return (int(d.sec) * NS_PER_S + int(d.nanosec)) / NS_PER_S


__all__ = [
    "NS_PER_S",
    "StampLike",
    "duration_to_seconds",
    "make_header",
    "ns_to_stamp",
    "seconds_to_duration",
    "stamp_to_ns",
    "to_stamp",
]
