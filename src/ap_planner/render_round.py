"""One PI render round: request the views' entropies, retry, then choose or fall back.

A round scores one :class:`~ap_planner.planner.CandidateSet` on the mapper's ensemble. Its
views are every candidate's views (candidate-major, :meth:`CandidateSet.all_views`) followed
by the already-flown reference views (``proposal.reference``); they go out in requests of at
most ``views_per_request`` poses, one at a time and in that order (one request when they fit,
so the whole round is scored on one model snapshot). Each request has a fresh id (the
``header.stamp`` of ``/mapper/render/views``, ns) and a reply counts only for the id of the
outstanding request. A request whose reply has not come within ``render_timeout_s`` is re-sent
under a new id, ``render_retries`` times; after that the round ends:

- every candidate view was scored and only reference views are missing: the candidates are
  chosen with :meth:`PIPlanner.choose` on what came (termination left as it was when no
  reference view came);
- otherwise: :meth:`PIPlanner.fallback` with the leading candidates whose every view was
  scored (a random one when none was).

The class is pure (no rclpy): times are passed in (``now_ns``, the clock request deadlines are
measured on) and the compute time of the choice is measured with an injectable monotonic
clock. :class:`ap_planner.node.PlannerNode` only publishes the requests it returns and calls
:meth:`RenderRound.on_reply` and :meth:`RenderRound.on_timeout`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .config import PlannerConfig
from .errors import PlannerError
from .information import ViewEntropies
from .planner import CandidateSet, IterationRecord, PIPlanner

__all__ = ["ENDINGS", "RenderRequest", "RenderRound", "RoundResult"]

ENDINGS = ("replied", "reference_missing", "timed_out")
"""How a round can end (:attr:`RoundResult.ending`)."""


@dataclass(frozen=True)
class RenderRequest:
    """One render request to publish on ``/mapper/render/views``."""

    request_id: int
    """Id of the request (its ``header.stamp``, ns); the reply carries the same stamp."""
    views: npt.NDArray[np.float64]
    """(K, 4, 4) T_world_cam of the views to render, K <= ``views_per_request``."""
    attempt: int
    """1 for the first try of these views, 2 for the first retry, ..."""
    replaces: int | None = None
    """Id of the timed-out request this one re-sends (None for a first try)."""


@dataclass(frozen=True)
class RoundResult:
    """How a round ended and what it chose."""

    record: IterationRecord
    """The iteration's record (from :meth:`PIPlanner.choose` or :meth:`PIPlanner.fallback`)."""
    ending: str
    """One of :data:`ENDINGS`: ``replied`` (every request answered), ``reference_missing``
    (the candidates' views were scored, a reference request was not answered after every
    retry) or ``timed_out`` (a candidate request was not answered after every retry; the
    record is a fallback)."""
    error: str
    """Why :meth:`PIPlanner.choose` failed, empty when it did not; then the record is
    :meth:`PIPlanner.fallback` with no scored candidate."""
    started_s: float
    """Clock time at :meth:`RenderRound.start`, s."""
    finished_s: float
    """Clock time when the round ended, s."""
    choose_s: float
    """Compute time of the choice (:meth:`PIPlanner.choose`, and the fallback after a failed
    scoring), s; 0 after a timeout fallback."""
    requests: int
    """Requests sent in the round, retries included."""

    @property
    def render_s(self) -> float:
        """Time spent waiting for replies: the round's duration minus ``choose_s``, s."""
        return max(self.finished_s - self.started_s - self.choose_s, 0.0)


class RenderRound:
    """The state machine of one render round at a time (see the module docstring).

    Use: ``requests = rnd.start(proposal, now_ns)``, publish them; on each reply
    ``rnd.on_reply(request_id, entropies, now_ns)`` and on each timer tick
    ``rnd.on_timeout(now_ns)``, publishing what they return; when :attr:`done`,
    :attr:`result` holds the record. ``start`` begins the next round on the same object.

    Args:
        planner: the PI planner whose :meth:`~PIPlanner.choose` and
            :meth:`~PIPlanner.fallback` end the round.
        config: ``views_per_request``, ``render_timeout_s`` and ``render_retries``.
        new_id: returns a fresh request id, ns (the node's id source, shared with its
            trajectory ids); None: ``max(now_ns, last id + 1)``.
        clock: monotonic clock for the timing fields, s.
    """

    def __init__(
        self,
        planner: PIPlanner,
        config: PlannerConfig,
        *,
        new_id: Callable[[], int] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.planner = planner
        self.config = config
        self._new_id = new_id
        self._clock = clock
        self._last_id = 0
        self.stale_replies = 0
        """Replies ignored so far because their id was not the outstanding request's."""
        self.proposal: CandidateSet | None = None
        self.views = np.zeros((0, 4, 4))
        """(V, 4, 4) the round's views: candidates' (candidate-major), then reference."""
        self.scored: list[ViewEntropies] = []
        """Entropies of the requests answered so far, in round order."""
        self.request_id: int | None = None
        """Id of the outstanding request (None when no round is rendering)."""
        self.attempts = 0
        """Tries of the outstanding request's views so far (1 = first try)."""
        self.deadline_ns = 0
        """``now_ns`` from which the outstanding request counts as timed out."""
        self._requests = 0
        self._started_s = 0.0
        self._choose_s = 0.0
        self._result: RoundResult | None = None

    # ------------------------------------------------------------------ state

    @property
    def active(self) -> bool:
        """A round is rendering (started and not yet done)."""
        return self.proposal is not None and self._result is None

    @property
    def done(self) -> bool:
        """The last started round has ended; :attr:`result` holds its record."""
        return self._result is not None

    @property
    def result(self) -> RoundResult:
        """How the last round ended.

        Raises:
            PlannerError: no round has ended yet (or one is still rendering).
        """
        if self._result is None:
            raise PlannerError(
                "the render round has no result yet: call start() and wait until done"
            )
        return self._result

    @property
    def requests_needed(self) -> int:
        """Requests the round's views need (``ceil(V / views_per_request)``)."""
        n = self.config.views_per_request
        return -(-len(self.views) // n)

    @property
    def n_candidate_views(self) -> int:
        """Views of the round that belong to candidates (the rest are reference views)."""
        if self.proposal is None:
            return 0
        return sum(len(c.views) for c in self.proposal.candidates)

    def expects(self, request_id: int) -> bool:
        """Whether ``request_id`` is the outstanding request's (a reply to it counts)."""
        return self.active and request_id == self.request_id

    def received(self) -> ViewEntropies:
        """(K, 4) entropies of every view replied to so far, in round order."""
        if not self.scored:
            return ViewEntropies(np.zeros((0, 4)), np.zeros((0, 4)))
        return ViewEntropies(
            np.concatenate([e.marginal for e in self.scored]),
            np.concatenate([e.conditional for e in self.scored]),
        )

    def complete_candidates(self) -> list[ViewEntropies]:
        """Per-candidate entropies of the leading candidates whose every view was replied."""
        if not self.scored or self.proposal is None:
            return []
        got = self.received()
        out, start = [], 0
        for cand in self.proposal.candidates:
            end = start + len(cand.views)
            if end > len(got.marginal):
                break
            out.append(ViewEntropies(got.marginal[start:end], got.conditional[start:end]))
            start = end
        return out

    # ------------------------------------------------------------------ events

    def start(self, proposal: CandidateSet, now_ns: int) -> list[RenderRequest]:
        """Begin a round for ``proposal``: the first request.

        Args:
            proposal: from :meth:`PIPlanner.propose`, not ``spin_only``.
            now_ns: current time, ns (the request's deadline is ``now_ns + render_timeout_s``).

        Raises:
            PlannerError: the proposal is a spin in place (nothing to render; use
                :meth:`PIPlanner.spin_record`).
        """
        if proposal.spin_only:
            raise PlannerError(
                "a spin-only proposal has no views to render; record it with "
                "PIPlanner.spin_record instead of starting a render round"
            )
        self.proposal = proposal
        self.views = np.concatenate([proposal.all_views(), proposal.reference])
        self.scored = []
        self.attempts = 0
        self._requests = 0
        self._choose_s = 0.0
        self._result = None
        self._started_s = self._clock()
        return [self._request(now_ns, new=True)]

    def ignore(self, request_id: int) -> None:
        """Count a reply that is not to the outstanding request (stale or unknown id)."""
        del request_id  # only counted: a late reply to a re-sent request changes nothing
        self.stale_replies += 1

    def on_reply(
        self, request_id: int, entropies: ViewEntropies, now_ns: int
    ) -> list[RenderRequest]:
        """Take the reply to a request: the next request, or none when the round is done.

        A reply whose id is not the outstanding request's is ignored (counted in
        :attr:`stale_replies`).

        Args:
            request_id: the reply's id (its header.stamp), ns.
            entropies: (K, 4) entropies of the request's K views.
            now_ns: current time, ns.

        Raises:
            PlannerError: the reply does not have one entry per requested view (the round
                goes on waiting for a good reply or the timeout).
        """
        if not self.expects(request_id):
            self.ignore(request_id)
            return []
        expected = len(self._pending_views())
        if len(entropies.marginal) != expected:
            raise PlannerError(
                f"render reply has {len(entropies.marginal)} points, expected {expected}"
            )
        self.scored.append(entropies)
        if len(self.scored) == self.requests_needed:
            self._choose("replied")
            return []
        return [self._request(now_ns, new=True)]

    def on_timeout(self, now_ns: int) -> list[RenderRequest]:
        """Check the outstanding request's deadline: re-send it, or end the round.

        Call it on every timer tick; before the deadline (or with no round rendering) it
        does nothing and returns ``[]``. After the deadline the request is re-sent under a
        new id while it has been tried at most ``render_retries`` times; after that the
        round ends (see the module docstring) and :attr:`done` is set.
        """
        if not self.active or now_ns < self.deadline_ns:
            return []
        if self.attempts <= self.config.render_retries:
            return [self._request(now_ns, new=False)]
        if self.scored and len(self.received().marginal) >= self.n_candidate_views:
            self._choose("reference_missing")
            return []
        rec = self.planner.fallback(
            self.proposal,
            self.complete_candidates(),
            f"no render reply after {self.config.render_retries + 1} tries",
        )
        self._end(rec, "timed_out", "")
        return []

    # ------------------------------------------------------------------ internals

    def _pending_views(self) -> npt.NDArray[np.float64]:
        """Views of the next request: the next ``views_per_request`` of the round."""
        n = self.config.views_per_request
        k = len(self.scored)
        return self.views[k * n:(k + 1) * n]

    def _next_id(self, now_ns: int) -> int:
        if self._new_id is not None:
            return int(self._new_id())
        self._last_id = max(int(now_ns), self._last_id + 1)
        return self._last_id

    def _request(self, now_ns: int, *, new: bool) -> RenderRequest:
        replaces = None if new else self.request_id
        self.attempts = 1 if new else self.attempts + 1
        self.request_id = self._next_id(now_ns)
        self.deadline_ns = int(now_ns) + int(self.config.render_timeout_s * 1e9)
        self._requests += 1
        return RenderRequest(self.request_id, self._pending_views(), self.attempts, replaces)

    def _choose(self, ending: str) -> None:
        """Choose from the candidates' replies (and the reference views' when they came)."""
        n_cand = self.n_candidate_views
        t_choose = self._clock()
        got = self.received()
        reference = None
        # Only a complete reference is scored: its windows of n_views must be whole, and a
        # partial one would count the termination rule on views other than those drawn.
        if len(got.marginal) == len(self.views) > n_cand:
            reference = ViewEntropies(got.marginal[n_cand:], got.conditional[n_cand:])
        error = ""
        try:
            rec = self.planner.choose(
                self.proposal,
                ViewEntropies(got.marginal[:n_cand], got.conditional[:n_cand]),
                reference,
            )
        except PlannerError as err:
            error = str(err)
            rec = self.planner.fallback(self.proposal, [], f"scoring failed ({err})")
        self._choose_s += self._clock() - t_choose
        self._end(rec, ending, error)

    def _end(self, rec: IterationRecord, ending: str, error: str) -> None:
        self._result = RoundResult(
            record=rec,
            ending=ending,
            error=error,
            started_s=self._started_s,
            finished_s=self._clock(),
            choose_s=self._choose_s,
            requests=self._requests,
        )
        self.request_id = None
