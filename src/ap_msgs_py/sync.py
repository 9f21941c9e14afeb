"""Exact-stamp synchronizer: joins messages of several topics that carry the same stamp.

Each topic's messages arrive in stamp order, but the topics interleave arbitrarily. A set is
complete when every key has a message with the same stamp. Once a stamp completes, any older
incomplete set can never complete (each key is in order and has moved past it): it is
dropped and its messages counted as unmatched. A message whose stamp is not newer than the
last completed or evicted stamp is stale and dropped.
"""

from __future__ import annotations

import threading
from collections.abc import Hashable, Iterable
from typing import Any, NamedTuple

from ap_msgs_py.errors import fail


class SyncCounters(NamedTuple):
    """Counts since construction (or :meth:`ExactStampSynchronizer.reset`)."""

    matched: int
    """Complete sets returned."""
    dropped_stale: int
    """Messages dropped because their stamp was already completed or evicted."""
    dropped_unmatched: int
    """Messages dropped because their set could not complete (or was replaced)."""
    pending: int
    """Stamps waiting for more messages now."""


class ExactStampSynchronizer:
    """Join messages from ``keys`` that share an exact stamp (thread-safe).

    Args:
        keys: the keys (e.g. topic names) to join; at least one, no repeats.
        queue_size: most incomplete stamps held; the oldest is evicted beyond that.
    """

    def __init__(self, keys: Iterable[Hashable], queue_size: int = 10) -> None:
        self._keys = tuple(keys)
        if not self._keys:
            raise fail("keys", "at least one key", list(self._keys))
        if len(set(self._keys)) != len(self._keys):
            raise fail("keys", "distinct keys", list(self._keys))
        if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 1:
            raise fail("queue_size", "an int >= 1", queue_size)
        self._queue_size = queue_size
        self._lock = threading.Lock()
        self.reset()

    @property
    def keys(self) -> tuple[Hashable, ...]:
        """The joined keys, in the order results are built."""
        return self._keys

    def reset(self) -> None:
        """Forget pending messages, the stamp floor and the counters."""
        with self._lock:
            self._pending: dict[int, dict[Hashable, Any]] = {}
            self._floor: int | None = None
            self._matched = 0
            self._stale = 0
            self._unmatched = 0

    def add(self, key: Hashable, stamp_ns: int, msg: Any) -> dict[Hashable, Any] | None:
        """Offer one message; return the complete set for its stamp when this completes it.

        Args:
            key: one of :attr:`keys`.
            stamp_ns: the message's stamp in integer nanoseconds.
            msg: the message (any object).

        Returns:
            ``{key: msg}`` for every key (in :attr:`keys` order) when complete, else None.

        Raises:
            MsgError: unknown key or a non-integer stamp.
        """
        if key not in self._keys:
            raise fail("key", f"one of {list(self._keys)}", key)
        if isinstance(stamp_ns, bool) or not hasattr(stamp_ns, "__index__"):
            raise fail("stamp_ns", "an int of nanoseconds", type(stamp_ns).__name__)
        stamp = int(stamp_ns)
        with self._lock:
            if self._floor is not None and stamp <= self._floor:
                self._stale += 1
                return None
            group = self._pending.setdefault(stamp, {})
            if key in group:
                self._unmatched += 1
            group[key] = msg
            if len(group) == len(self._keys):
                del self._pending[stamp]
                self._drop_older_than(stamp)
                self._floor = stamp
                self._matched += 1
                return {k: group[k] for k in self._keys}
            while len(self._pending) > self._queue_size:
                oldest = min(self._pending)
                self._unmatched += len(self._pending.pop(oldest))
                self._floor = oldest if self._floor is None else max(self._floor, oldest)
            return None

    def _drop_older_than(self, stamp: int) -> None:
        for s in [s for s in self._pending if s < stamp]:
            self._unmatched += len(self._pending.pop(s))

    @property
    def matched(self) -> int:
        """Complete sets returned."""
        return self._matched

    @property
    def dropped_stale(self) -> int:
        """Messages dropped as stale."""
        return self._stale

    @property
    def dropped_unmatched(self) -> int:
        """Messages dropped as unmatched (incomplete set given up, or replaced)."""
        return self._unmatched

    @property
    def pending(self) -> int:
        """Incomplete stamps held now."""
        return len(self._pending)

    @property
    def pending_messages(self) -> int:
        """Messages held in incomplete sets now."""
        with self._lock:
            return sum(len(group) for group in self._pending.values())

    def counters(self) -> SyncCounters:
        """Return all counters at once (consistent snapshot)."""
        with self._lock:
            return SyncCounters(self._matched, self._stale, self._unmatched, len(self._pending))


__all__ = ["ExactStampSynchronizer", "SyncCounters"]
