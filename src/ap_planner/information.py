"""Predictive information of candidate trajectories, and the termination rule.

Per view and modality ``m`` the mapper reports the marginal entropy of the ensemble's
mixture prediction and the mean entropy of the members' predictions (the conditional one);
their difference ``I_m = marginal_m - conditional_m`` is the mutual information between the
future observation and the ensemble member, i.e. the predictive information of that view.
Modalities are combined with weights (paper: 1, 1, 3, 2 for rgb, depth, semantic,
occupancy), and a trajectory's score is the **mean** over its views (default) or the sum.
The mean keeps the threshold in nats per view, independent of how many views are sampled;
the choice between candidates is the same either way (every candidate has M views).

The render-info wire schema (field names, modality order :data:`MODALITIES`) and the entropy
formulas (:func:`gaussian_entropy`, :func:`categorical_entropy`, :func:`bernoulli_entropy`)
are ``ap_msgs_py.render_info``'s, re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_msgs_py.errors import MsgError
from ap_msgs_py.render_info import (
    ENTROPY_FIELDS,
    MODALITIES,
    bernoulli_entropy,
    categorical_entropy,
    gaussian_entropy,
    unpack_entropies,
)

from .config import InformationConfig
from .errors import PlannerError

__all__ = [
    "MODALITIES",
    "CandidateScores",
    "Termination",
    "ViewEntropies",
    "bernoulli_entropy",
    "categorical_entropy",
    "gaussian_entropy",
    "predictive_information",
    "score_candidates",
    "score_views",
    "view_totals",
]

class ViewEntropies(NamedTuple):
    """Per-view entropies in modality order (rgb, depth, semantic, occupancy), nats."""

    marginal: npt.NDArray[np.float64]
    """(K, 4) entropy of the ensemble's mixture prediction."""
    conditional: npt.NDArray[np.float64]
    """(K, 4) mean over members of each member's entropy."""

    @classmethod
    def from_structured(cls, arr: np.ndarray) -> ViewEntropies:
        """From the render-info cloud's structured array (``ap_msgs_py.render_info``).

        The fields are ``<modality>_marginal`` and ``<modality>_conditional`` (see
        docs/INTERFACES.md).

        Raises:
            PlannerError: a field is missing.
        """
        names = arr.dtype.names or ()
        try:
            marg, cond = unpack_entropies(arr)
        except MsgError as err:
            raise PlannerError(
                f"render info lacks entropy fields: has {names}, expected {list(ENTROPY_FIELDS)}"
            ) from err
        return cls(marg, cond)


def predictive_information(entropies: ViewEntropies) -> npt.NDArray[np.float64]:
    """(K, 4) ``I_m = marginal_m - conditional_m`` per view and modality, nats.

    Raises:
        PlannerError: shapes disagree or values are not finite.
    """
    marg = np.asarray(entropies.marginal, dtype=np.float64)
    cond = np.asarray(entropies.conditional, dtype=np.float64)
    if marg.shape != cond.shape or marg.ndim != 2 or marg.shape[1] != len(MODALITIES):
        raise PlannerError(
            f"entropies must be two (K, 4) arrays, got {marg.shape} and {cond.shape}"
        )
    if not (np.all(np.isfinite(marg)) and np.all(np.isfinite(cond))):
        raise PlannerError("entropies contain nan or inf")
    return marg - cond


class CandidateScores(NamedTuple):
    """Scores of N candidates with M views each."""

    per_view: npt.NDArray[np.float64]
    """(N, M, 4) predictive information per view and modality, nats."""
    per_modality: npt.NDArray[np.float64]
    """(N, 4) aggregated over each candidate's views (unweighted), nats."""
    total: npt.NDArray[np.float64]
    """(N,) weighted sum of ``per_modality`` (``excess``: see :func:`score_candidates`), nats."""
    best: int
    """Index of the highest ``total``."""


def score_candidates(
    entropies: ViewEntropies,
    n_candidates: int,
    config: InformationConfig | None = None,
    floor: float = 0.0,
) -> CandidateScores:
    """Score candidates from the entropies of their views, candidate-major order.

    Aggregation over a candidate's views (``config.aggregate``): ``mean`` or ``sum`` of the
    weighted information; ``excess``: the mean over its views of the weighted information in
    excess of ``floor`` (clipped at 0), so views no better than the floor (the ensemble's
    disagreement on seen space) add nothing and one view into unknown space is not averaged
    away by the others. ``per_modality`` is the plain mean in every case.

    Args:
        entropies: (N * M, 4) arrays, views of candidate 0 first.
        n_candidates: N.
        config: weights and aggregation.
        floor: weighted information per view counted as nothing new (``excess`` only), nats.

    Raises:
        PlannerError: the number of views is not a multiple of N.
    """
    config = config or InformationConfig()
    info = predictive_information(entropies)
    if n_candidates < 1 or len(info) % n_candidates or len(info) == 0:
        raise PlannerError(
            f"{len(info)} view entropies do not split into {n_candidates} candidates"
        )
    per_view = info.reshape(n_candidates, -1, len(MODALITIES))
    weights = np.asarray(config.weights, dtype=np.float64)
    agg = per_view.sum(axis=1) if config.aggregate == "sum" else per_view.mean(axis=1)
    if config.aggregate == "excess":
        total = np.maximum(per_view @ weights - float(floor), 0.0).mean(axis=1)
    else:
        total = agg @ weights
    return CandidateScores(per_view, agg, total, int(np.argmax(total)))


def view_totals(entropies: ViewEntropies, config: InformationConfig | None = None) -> np.ndarray:
    """(V,) weighted predictive information of each view, nats."""
    config = config or InformationConfig()
    return predictive_information(entropies) @ np.asarray(config.weights, dtype=np.float64)


def score_views(entropies: ViewEntropies, config: InformationConfig | None = None) -> float:
    """One set of views scored like a candidate: weighted, aggregated information, nats.

    Raises:
        PlannerError: no views, or bad entropies.
    """
    return float(score_candidates(entropies, 1, config).total[0])


@dataclass
class Termination:
    """Stop when the best score is low on ``patience`` of the last ``window`` iterations.

    Low means below ``threshold`` or, with ``relative`` > 0, below ``relative`` times the
    highest score of the run so far (its peak): a scale-free rule that holds whatever the
    information's absolute scale (scene, members, profile) is. ``window`` 0 (or equal to
    ``patience``) is the rule "``patience`` low iterations in a row"; a longer window lets
    one or two high iterations pass without starting the count again.
    """

    threshold: float = 0.15
    """Score below which an iteration counts as low, nats."""
    patience: int = 5
    """Low iterations (within the window) that terminate."""
    relative: float = 0.0
    """Share of the run's peak score below which an iteration counts as low too (0: off)."""
    window: int = 0
    """Iterations the rule looks back over (0: ``patience``, i.e. low ones in a row)."""
    low_count: int = field(default=0, init=False)
    """Low iterations counted now: the current run of them (in a row), or those within the
    window."""
    terminated: bool = field(default=False, init=False)
    """Whether the rule has fired (it stays fired)."""
    peak: float = field(default=-np.inf, init=False)
    """Highest score recorded so far."""
    _recent: list[bool] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.patience < 1:
            raise PlannerError(f"termination patience must be >= 1, got {self.patience}")
        if not 0.0 <= self.relative < 1.0:
            raise PlannerError(f"termination relative must lie in [0, 1), got {self.relative}")
        if self.window != 0 and self.window < self.patience:
            raise PlannerError(
                f"termination window must be 0 or >= patience ({self.patience}), got "
                f"{self.window}"
            )

    @property
    def level(self) -> float:
        """Score below which the next iteration counts as low, nats."""
        return max(self.threshold, self.relative * self.peak) if self.relative > 0 else (
            self.threshold
        )

    def update(self, best: float) -> bool:
        """Record one iteration's best score; returns whether exploration has terminated."""
        if not self.terminated:
            self.peak = max(self.peak, best)
            low = best < self.level
            window = self.window or self.patience
            if window == self.patience:
                self.low_count = self.low_count + 1 if low else 0
            else:
                self._recent = [*self._recent, low][-window:]
                self.low_count = sum(self._recent)
            self.terminated = self.low_count >= self.patience
        return self.terminated
