"""The PI render round without ROS: requests, replies, retries, fallback, timing."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from ap_msgs_py.occupancy import GridMap
from ap_planner.config import PlannerConfig, SamplingConfig
from ap_planner.errors import PlannerError
from ap_planner.information import ViewEntropies
from ap_planner.planner import PIPlanner
from ap_planner.render_round import ENDINGS, RenderRound

START = np.array([-1.0, 0.0, 1.5])
S = 1_000_000_000  # ns per second


def _room_grid():
    data = np.zeros((30, 30), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return GridMap(data, 0.2, np.array([-3.0, -3.0, 1.5]))


def _entropies(views):
    """The node test's fake mapper: information 1 + (x + 3) per view and modality."""
    x = np.asarray(views)[:, 0, 3]
    marginal = np.repeat((2.0 + np.maximum(x + 3.0, 0.0))[:, None], 4, axis=1)
    return ViewEntropies(marginal, np.ones_like(marginal))


def _truth(proposal):
    # Weights 1, 1, 3, 2 sum to 7; the mean over a candidate's views.
    return [7.0 * (1.0 + np.maximum(c.views[:, 0, 3] + 3.0, 0.0)).mean()
            for c in proposal.candidates]


class Clock:
    """A monotonic clock that returns the next of the given times on each call."""

    def __init__(self, *times):
        self.times = list(times)
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return self.times.pop(0) if len(self.times) > 1 else self.times[0]


def _make(clock=None, **params):
    base = {"seed": 1, "render_timeout_s": 1.0, "render_retries": 2,
            "sampling.n_candidates": 3, "sampling.n_views": 4,
            "information.distance_discount": 0.0, "information.distance_cost": 0.0}
    cfg = PlannerConfig.from_dict({**base, **params})
    planner = PIPlanner(cfg)
    ids = itertools.count(1)
    rnd = RenderRound(planner, cfg, new_id=lambda: next(ids), clock=clock or Clock(0.0))
    return planner, rnd


def _propose(planner):
    return planner.propose(_room_grid(), START, 0.0)


def _answer(rnd, requests, now=0):
    """Reply to every request in turn until the round asks for nothing more."""
    sent = list(requests)
    pending = list(requests)
    while pending:
        req = pending.pop(0)
        more = rnd.on_reply(req.request_id, _entropies(req.views), now)
        sent += more
        pending += more
    return sent


def test_one_request_when_the_round_fits_and_choose_scores_every_candidate():
    planner, rnd = _make()
    proposal = _propose(planner)
    assert len(proposal.reference) == 0  # nothing flown yet
    requests = rnd.start(proposal, 0)
    assert rnd.active and not rnd.done and rnd.requests_needed == 1
    assert [r.request_id for r in requests] == [1]
    assert requests[0].attempt == 1 and requests[0].replaces is None
    np.testing.assert_array_equal(requests[0].views, proposal.all_views())
    assert _answer(rnd, requests) == requests
    assert rnd.done and not rnd.active
    res = rnd.result
    assert res.ending == "replied" and res.error == "" and res.requests == 1
    assert res.record is planner.history[-1] and not res.record.fallback
    np.testing.assert_allclose(res.record.totals, _truth(proposal), rtol=1e-9)
    assert res.record.chosen == int(np.argmax(res.record.totals))


@pytest.mark.parametrize(("per_request", "sizes"), [(5, [5, 5, 2]), (4, [4, 4, 4]), (12, [12])])
def test_views_go_out_in_order_in_requests_of_views_per_request(per_request, sizes):
    planner, rnd = _make(views_per_request=per_request)
    proposal = _propose(planner)
    first = rnd.start(proposal, 0)
    assert len(first) == 1  # one request outstanding at a time
    sent = _answer(rnd, first)
    assert [len(r.views) for r in sent] == sizes
    assert [r.request_id for r in sent] == list(range(1, len(sizes) + 1))
    np.testing.assert_array_equal(np.concatenate([r.views for r in sent]), proposal.all_views())
    assert rnd.result.requests == len(sizes)
    np.testing.assert_allclose(rnd.result.record.totals, _truth(proposal), rtol=1e-9)


def test_reference_views_follow_the_candidates_and_are_scored():
    planner, rnd = _make(views_per_request=5)
    _answer(rnd, rnd.start(_propose(planner), 0))
    proposal = _propose(planner)
    assert len(proposal.reference) == 4  # the first round's chosen views
    sent = _answer(rnd, rnd.start(proposal, 0))
    assert [len(r.views) for r in sent] == [5, 5, 5, 1]
    views = np.concatenate([r.views for r in sent])
    np.testing.assert_array_equal(views[:12], proposal.all_views())
    np.testing.assert_array_equal(views[12:], proposal.reference)
    rec = rnd.result.record
    assert rnd.result.ending == "replied" and math.isfinite(rec.reference_pi)
    np.testing.assert_allclose(rec.totals, _truth(proposal), rtol=1e-9)


def test_stale_or_unknown_reply_is_ignored_and_counted():
    planner, rnd = _make(views_per_request=5)
    (req,) = rnd.start(_propose(planner), 0)
    assert rnd.expects(req.request_id) and not rnd.expects(req.request_id + 100)
    assert rnd.on_reply(req.request_id + 100, _entropies(req.views), 0) == []
    rnd.ignore(req.request_id - 1)
    assert rnd.stale_replies == 2 and rnd.scored == [] and rnd.active
    # The retried request's old id no longer counts.
    (retry,) = rnd.on_timeout(1 * S)
    assert retry.replaces == req.request_id and not rnd.expects(req.request_id)
    assert rnd.on_reply(req.request_id, _entropies(req.views), 1 * S) == []
    assert rnd.stale_replies == 3 and rnd.scored == []
    (nxt,) = rnd.on_reply(retry.request_id, _entropies(retry.views), 1 * S)
    assert nxt.attempt == 1 and len(rnd.scored) == 1
    # After the round, any reply is stale.
    _answer(rnd, [nxt], 1 * S)
    assert rnd.done
    assert rnd.on_reply(nxt.request_id, _entropies(nxt.views), 2 * S) == []
    assert rnd.stale_replies == 4


def test_reply_of_the_wrong_size_raises_and_the_round_waits_on():
    planner, rnd = _make(views_per_request=5)
    (req,) = rnd.start(_propose(planner), 0)
    with pytest.raises(PlannerError, match="render reply has 4 points, expected 5"):
        rnd.on_reply(req.request_id, _entropies(req.views[:4]), 0)
    assert rnd.expects(req.request_id) and rnd.scored == []
    assert rnd.on_reply(req.request_id, _entropies(req.views), 0)


def test_timed_out_request_is_resent_with_a_new_id_up_to_render_retries():
    planner, rnd = _make(views_per_request=4, render_timeout_s=0.5, render_retries=2)
    (req,) = rnd.start(_propose(planner), 10)
    assert rnd.deadline_ns == 10 + S // 2
    assert rnd.on_timeout(10 + S // 2 - 1) == []  # not yet
    tries = [req]
    now = 10
    for k in (2, 3):
        now = rnd.deadline_ns
        (retry,) = rnd.on_timeout(now)
        assert retry.attempt == k and retry.replaces == tries[-1].request_id
        assert retry.request_id not in [t.request_id for t in tries]
        np.testing.assert_array_equal(retry.views, req.views)
        assert rnd.deadline_ns == now + S // 2
        tries.append(retry)
    assert rnd.on_timeout(now + 1) == [] and rnd.active
    assert rnd.on_timeout(rnd.deadline_ns) == []  # third timeout: no more retries
    assert rnd.done and rnd.result.requests == 3


def test_fallback_chooses_the_best_of_the_candidates_scored_so_far():
    planner, rnd = _make(views_per_request=4, render_retries=1)
    proposal = _propose(planner)
    (req,) = rnd.start(proposal, 0)
    (req,) = rnd.on_reply(req.request_id, _entropies(req.views), 0)  # candidate 0
    (req,) = rnd.on_reply(req.request_id, _entropies(req.views), 0)  # candidate 1
    low_before = planner.termination.low_count
    (retry,) = rnd.on_timeout(1 * S)  # candidate 2 never answers
    assert rnd.on_timeout(2 * S) == [] and rnd.done
    res = rnd.result
    rec = res.record
    assert res.ending == "timed_out" and res.error == "" and res.requests == 4
    assert rec.fallback and "no render reply after 2 tries" in rec.warning
    assert "best of 2 scored candidate(s)" in rec.warning
    truth = _truth(proposal)
    np.testing.assert_allclose(rec.totals[:2], truth[:2], rtol=1e-9)
    assert np.isnan(rec.totals[2]) and rec.chosen == int(np.argmax(truth[:2]))
    assert planner.termination.low_count == low_before


def test_no_reply_at_all_falls_back_to_a_random_candidate():
    planner, rnd = _make(render_retries=0)
    rnd.start(_propose(planner), 0)
    assert rnd.on_timeout(1 * S) == [] and rnd.done
    rec = rnd.result.record
    assert rnd.result.ending == "timed_out" and rnd.result.requests == 1
    assert rec.fallback and "random" in rec.warning and np.isnan(rec.totals).all()


def test_missing_reference_reply_chooses_and_leaves_termination_count():
    # Every iteration is low, so a counted iteration would raise low_count.
    planner, rnd = _make(views_per_request=12, render_retries=1, **{"information.threshold": 1e6})
    _answer(rnd, rnd.start(_propose(planner), 0))
    assert planner.termination.low_count == 1
    proposal = _propose(planner)
    assert len(proposal.reference) == 4
    (cands,) = rnd.start(proposal, 0)
    (ref,) = rnd.on_reply(cands.request_id, _entropies(cands.views), 0)
    np.testing.assert_array_equal(ref.views, proposal.reference)
    (retry,) = rnd.on_timeout(1 * S)
    assert rnd.on_timeout(2 * S) == [] and rnd.done
    res = rnd.result
    assert res.ending == "reference_missing" and res.error == ""
    rec = res.record
    assert not rec.fallback and math.isnan(rec.reference_pi)
    np.testing.assert_allclose(rec.totals, _truth(proposal), rtol=1e-9)
    assert planner.termination.low_count == 1 and rec.low_count == 1
    # A fully answered round is counted again.
    _answer(rnd, rnd.start(_propose(planner), 0))
    assert planner.termination.low_count == 2


def test_timing_fields_split_waiting_from_choosing():
    # start at 10 s; choose from 12 s to 12.5 s; end at 12.5 s.
    clock = Clock(10.0, 12.0, 12.5, 12.5)
    planner, rnd = _make(clock=clock)
    _answer(rnd, rnd.start(_propose(planner), 0))
    res = rnd.result
    assert (res.started_s, res.finished_s) == (10.0, 12.5)
    assert res.choose_s == pytest.approx(0.5) and res.render_s == pytest.approx(2.0)
    # A timeout fallback spends nothing on choosing.
    planner, rnd = _make(clock=Clock(1.0, 4.0), render_retries=0)
    rnd.start(_propose(planner), 0)
    rnd.on_timeout(1 * S)
    res = rnd.result
    assert res.choose_s == 0.0 and res.render_s == pytest.approx(3.0)


def test_scoring_failure_falls_back_and_reports_the_error(monkeypatch):
    planner, rnd = _make()

    def broken(*args, **kwargs):
        raise PlannerError("entropies are not finite")

    monkeypatch.setattr(planner, "choose", broken)
    _answer(rnd, rnd.start(_propose(planner), 0))
    res = rnd.result
    assert res.ending == "replied" and res.error == "entropies are not finite"
    assert res.record.fallback and "scoring failed (entropies are not finite)" in (
        res.record.warning
    )
    assert res.ending in ENDINGS


def test_default_ids_increase_even_when_the_clock_does_not():
    cfg = PlannerConfig(seed=1, views_per_request=5,
                        sampling=SamplingConfig(n_candidates=3, n_views=4))
    rnd = RenderRound(PIPlanner(cfg), cfg)
    (req,) = rnd.start(_propose(rnd.planner), 500)
    (nxt,) = rnd.on_reply(req.request_id, _entropies(req.views), 500)
    (retry,) = rnd.on_timeout(500 + 10 * S)
    assert (req.request_id, nxt.request_id, retry.request_id) == (500, 501, 500 + 10 * S)


def test_spin_only_proposal_and_early_result_are_errors():
    planner, rnd = _make()
    with pytest.raises(PlannerError, match="no result yet"):
        rnd.result  # noqa: B018
    spin = dataclasses.replace(_propose(planner), spin_only=True)
    with pytest.raises(PlannerError, match="spin_record"):
        rnd.start(spin, 0)
    assert rnd.on_timeout(10 * S) == [] and not rnd.active


def test_partial_reference_reply_is_not_scored_and_leaves_termination_count():
    # 12 candidate views + 8 reference views in requests of 14: the second request (6 of
    # the 8 reference views) never comes back. A partial reference is not scored.
    planner, rnd = _make(views_per_request=14, render_retries=0,
                         **{"information.threshold": 1e6, "information.reference_views": 8})
    for _ in range(2):
        _answer(rnd, rnd.start(_propose(planner), 0))
    assert planner.termination.low_count == 2
    proposal = _propose(planner)
    assert len(proposal.reference) == 8
    (first,) = rnd.start(proposal, 0)
    (second,) = rnd.on_reply(first.request_id, _entropies(first.views), 0)
    assert len(first.views) == 14 and len(second.views) == 6
    assert rnd.on_timeout(1 * S) == [] and rnd.done
    res = rnd.result
    assert res.ending == "reference_missing"
    assert math.isnan(res.record.reference_pi) and not res.record.fallback
    assert planner.termination.low_count == 2  # neither counted nor reset
