"""A frozen copy of the trainer's model, rendered while training goes on.

A planning round must be scored on one model (all candidates of a round on the same
parameters, issue 11). Holding ``Trainer.lock`` for a whole round did that, but stalled the
optimiser and the map publisher for as long as the round took (tens of seconds under load,
docs/benchmarks.md "Faults and load"). Instead the node's render thread copies the members'
weights and occupancy grids into a second, preallocated :class:`Ensemble` under the lock (a
few milliseconds: in-place copies, no allocation) and renders the round from that copy with
no lock held, so training steps continue meanwhile and the round still sees one snapshot.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from ap_mapper.ensemble import Ensemble
from ap_mapper.rendering import RenderOutput
from ap_mapper.trainer import Trainer


class RenderSnapshot:
    """A copy of ``trainer``'s ensemble and observed mask, refreshed by :meth:`take`.

    Quacks like a Trainer for rendering (``cfg``, ``render_views``), so
    ``information.render_information(snapshot, ...)`` scores a round on it. One thread uses
    it at a time (the node's render thread); :meth:`take` is what synchronises with training.
    """

    def __init__(self, trainer: Trainer) -> None:
        self.trainer = trainer
        self.cfg = trainer.cfg
        # Its random initialisation is overwritten by the first take(); fork_rng keeps the
        # global torch generator where the trainer left it.
        with torch.random.fork_rng(devices=[]):
            self.ensemble = Ensemble(trainer.cfg, trainer.device)
        self.ensemble.requires_grad_(False)
        self.steps = -1
        """Trainer.steps when the snapshot was taken (-1: never)."""
        self.observed: torch.Tensor | None = None

    def take(self) -> int:
        """Copy the trainer's current parameters and buffers; returns its step count then.

        Holds ``trainer.lock`` only for the copy, so no optimiser step is half in it.
        """
        tr = self.trainer
        with tr.lock:
            # load_state_dict copies into the existing tensors (same shapes): no allocation.
            self.ensemble.load_state_dict(tr.ensemble.state_dict())
            self.steps = tr.steps
        self.observed = tr.information_observed()
        return self.steps

    @torch.no_grad()
    def render_views(
        self, T_world_cam: np.ndarray, width: int, height: int, K: np.ndarray,
        *, information: bool = False,
    ) -> RenderOutput:
        """As :meth:`Trainer.render_views`, on the snapshot, with no lock held."""
        if self.steps < 0:
            self.take()
        return self.ensemble.render_views(
            T_world_cam, width, height, K, lock=contextlib.nullcontext,
            observed=self.observed if information else None, information=information,
        )


__all__ = ["RenderSnapshot"]
