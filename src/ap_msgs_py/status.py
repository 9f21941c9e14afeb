"""action_msgs/GoalStatus helpers for trajectory execution status.

The sim reports the state of each trajectory on ``/sim/trajectory_status`` as a GoalStatus
whose ``goal_info.stamp`` is the trajectory's header stamp and whose ``goal_info.goal_id``
holds the trajectory id (stamp in nanoseconds) as 16 little-endian bytes.
"""

from __future__ import annotations

import numbers
from typing import NamedTuple

import numpy as np
from action_msgs.msg import GoalInfo, GoalStatus
from unique_identifier_msgs.msg import UUID

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, ns_to_stamp, stamp_to_ns, to_stamp

STATUS_UNKNOWN = GoalStatus.STATUS_UNKNOWN
"""0: not known."""
STATUS_ACCEPTED = GoalStatus.STATUS_ACCEPTED
"""1: received, not started."""
STATUS_EXECUTING = GoalStatus.STATUS_EXECUTING
"""2: being flown."""
STATUS_CANCELING = GoalStatus.STATUS_CANCELING
"""3: cancel requested."""
STATUS_SUCCEEDED = GoalStatus.STATUS_SUCCEEDED
"""4: flown to the end."""
STATUS_CANCELED = GoalStatus.STATUS_CANCELED
"""5: cancelled before the end."""
STATUS_ABORTED = GoalStatus.STATUS_ABORTED
"""6: stopped by the sim (collision or rejected)."""

STATUS_NAMES = {
    STATUS_UNKNOWN: "unknown",
    STATUS_ACCEPTED: "accepted",
    STATUS_EXECUTING: "executing",
    STATUS_CANCELING: "canceling",
    STATUS_SUCCEEDED: "succeeded",
    STATUS_CANCELED: "canceled",
    STATUS_ABORTED: "aborted",
}
"""Status code -> lower-case name."""

TERMINAL = frozenset({STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED})
"""Codes after which a trajectory's status no longer changes."""

_ID_LIMIT = 2**128


class TrajectoryStatus(NamedTuple):
    """What a GoalStatus says about one trajectory."""

    trajectory_id: int
    """Trajectory id: its header stamp in integer nanoseconds."""
    status: int
    """One of the STATUS_* codes."""


def _check_status(status: object) -> int:
    if isinstance(status, bool) or not isinstance(status, numbers.Integral):
        raise fail("GoalStatus.status", f"one of {STATUS_NAMES}", status)
    if int(status) not in STATUS_NAMES:
        raise fail("GoalStatus.status", f"one of {STATUS_NAMES}", status)
    return int(status)


def id_to_uuid(trajectory_id: int) -> UUID:
    """Return a non-negative id (< 2**128) as a UUID of 16 little-endian bytes."""
    if isinstance(trajectory_id, bool) or not isinstance(trajectory_id, numbers.Integral):
        raise fail("trajectory_id", "an int of nanoseconds", type(trajectory_id).__name__)
    if not 0 <= int(trajectory_id) < _ID_LIMIT:
        raise fail("trajectory_id", "an int in [0, 2**128)", trajectory_id)
    raw = int(trajectory_id).to_bytes(16, "little")
    return UUID(uuid=np.frombuffer(raw, dtype=np.uint8).copy())


def uuid_to_id(uuid: UUID) -> int:
    """Return the integer held little-endian in a UUID's 16 bytes."""
    return int.from_bytes(bytes(np.asarray(uuid.uuid, dtype=np.uint8)), "little")


def make_goal_status(trajectory_id: int, status: int, stamp: StampLike = None) -> GoalStatus:
    """Build the GoalStatus of a trajectory.

    Args:
        trajectory_id: the trajectory's id (its header stamp in nanoseconds).
        status: one of the STATUS_* codes.
        stamp: the trajectory's header stamp; None derives it from ``trajectory_id``.
            If given it must equal the id.

    Raises:
        MsgError: unknown status, an id that is not a valid stamp, or a stamp that does not
            match the id.
    """
    code = _check_status(status)
    uuid = id_to_uuid(trajectory_id)
    derived = ns_to_stamp(int(trajectory_id))
    if stamp is not None:
        given = to_stamp(stamp)
        if stamp_to_ns(given) != int(trajectory_id):
            raise fail(
                "GoalStatus.goal_info.stamp",
                f"the trajectory's stamp ({int(trajectory_id)} ns = its id)",
                f"{stamp_to_ns(given)} ns",
                quote=False,
            )
    return GoalStatus(goal_info=GoalInfo(goal_id=uuid, stamp=derived), status=code)


def goal_status_to_id(msg: GoalStatus) -> TrajectoryStatus:
    """Return (trajectory_id, status) of a GoalStatus made by :func:`make_goal_status`.

    Raises:
        MsgError: unknown status code, or a goal id that disagrees with the goal stamp.
    """
    code = _check_status(msg.status)
    tid = uuid_to_id(msg.goal_info.goal_id)
    stamp_ns = stamp_to_ns(msg.goal_info.stamp)
    if stamp_ns != tid:
        raise fail(
            "GoalStatus.goal_info",
            "goal_id (16 little-endian bytes) equal to goal_info.stamp in ns",
            f"goal_id {tid}, stamp {stamp_ns} ns",
            quote=False,
        )
    return TrajectoryStatus(trajectory_id=tid, status=code)


def status_name(status: int) -> str:
    """Return the lower-case name of a status code (e.g. 4 -> ``"succeeded"``)."""
    return STATUS_NAMES[_check_status(status)]


def is_terminal(status: int) -> bool:
    """Return whether a status code is final (succeeded, canceled or aborted)."""
    return _check_status(status) in TERMINAL


__all__ = [
    "STATUS_ABORTED",
    "STATUS_ACCEPTED",
    "STATUS_CANCELED",
    "STATUS_CANCELING",
    "STATUS_EXECUTING",
    "STATUS_NAMES",
    "STATUS_SUCCEEDED",
    "STATUS_UNKNOWN",
    "TERMINAL",
    "TrajectoryStatus",
    "goal_status_to_id",
    "id_to_uuid",
    "is_terminal",
    "make_goal_status",
    "status_name",
    "uuid_to_id",
]
