import threading

import pytest

from ap_msgs_py import ExactStampSynchronizer, MsgError
from ap_msgs_py.topics import OBSERVATION_TOPICS

KEYS = ("color", "depth", "pose")


def test_matches_interleaved_in_key_order():
    s = ExactStampSynchronizer(KEYS)
    assert s.add("depth", 10, "d10") is None
    assert s.add("color", 20, "c20") is None
    assert s.add("pose", 10, "p10") is None
    out = s.add("color", 10, "c10")
    assert out == {"color": "c10", "depth": "d10", "pose": "p10"}
    assert list(out) == list(KEYS)
    assert (s.matched, s.dropped_stale, s.dropped_unmatched, s.pending) == (1, 0, 0, 1)


def test_older_incomplete_sets_dropped_on_match():
    s = ExactStampSynchronizer(KEYS)
    s.add("color", 1, "c1")  # depth/pose for 1 were lost
    s.add("color", 2, "c2")
    s.add("depth", 2, "d2")
    assert s.add("pose", 2, "p2") is not None
    assert s.dropped_unmatched == 1 and s.pending == 0
    # A late message for an already matched or older stamp is stale.
    assert s.add("depth", 1, "d1") is None
    assert s.add("pose", 2, "p2 again") is None
    assert s.dropped_stale == 2


def test_bounded_queue_evicts_oldest():
    s = ExactStampSynchronizer(KEYS, queue_size=3)
    for t in range(5):
        s.add("color", t, t)
    assert s.pending == 3 and s.dropped_unmatched == 2
    assert s.add("depth", 0, "late") is None  # evicted stamp: stale
    assert s.dropped_stale == 1
    s.add("depth", 4, "d4")
    assert s.add("pose", 4, "p4") == {"color": 4, "depth": "d4", "pose": "p4"}
    assert s.counters() == (1, 1, 4, 0)  # stamps 2 and 3 dropped as unmatched


def test_duplicate_replaces_and_counts():
    s = ExactStampSynchronizer(("a", "b"))
    s.add("a", 5, "old")
    s.add("a", 5, "new")
    assert s.add("b", 5, "b") == {"a": "new", "b": "b"}
    assert s.dropped_unmatched == 1


def test_single_key_and_reset():
    s = ExactStampSynchronizer(["only"])
    assert s.add("only", 3, "x") == {"only": "x"}
    s.reset()
    assert s.counters() == (0, 0, 0, 0)
    assert s.add("only", 1, "y") == {"only": "y"}  # floor forgotten


def test_thread_safety():
    s = ExactStampSynchronizer(OBSERVATION_TOPICS, queue_size=1000)
    results = []

    def feed(key):
        for t in range(300):
            out = s.add(key, t, (key, t))
            if out is not None:
                results.append(out)

    threads = [threading.Thread(target=feed, args=(k,)) for k in OBSERVATION_TOPICS]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    c = s.counters()
    assert c.matched == len(results)
    assert c.matched >= 1
    # Every message is matched, dropped, or still pending: none lost or double counted.
    total = c.matched * 4 + c.dropped_stale + c.dropped_unmatched + s.pending_messages
    assert total == 1200


def test_bad_arguments():
    with pytest.raises(MsgError, match="at least one key"):
        ExactStampSynchronizer([])
    with pytest.raises(MsgError, match="distinct"):
        ExactStampSynchronizer(["a", "a"])
    with pytest.raises(MsgError, match="queue_size"):
        ExactStampSynchronizer(["a"], queue_size=0)
    s = ExactStampSynchronizer(["a"])
    with pytest.raises(MsgError, match="'zzz'"):
        s.add("zzz", 1, None)
    with pytest.raises(MsgError, match="stamp_ns"):
        s.add("a", 1.5, None)
