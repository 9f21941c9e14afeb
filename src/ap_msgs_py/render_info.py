"""The render-info wire schema (``/mapper/render/info``) and the entropies it carries.

One point per requested pose, in request order, as a ``sensor_msgs/PointCloud2`` with the
float32 fields of :data:`RENDER_INFO_DTYPE`: ``x, y, z`` (the pose's position, metres), then
``<modality>_marginal, <modality>_conditional`` for each modality of :data:`MODALITIES`
(entropies in nats, pixel means per view). The mapper packs (:func:`pack_render_info`), the
planner unpacks (:func:`unpack_render_info`); :func:`render_info_to_cloud` /
:func:`cloud_to_render_info` are the message pair.

Per pixel and modality, *marginal* is the entropy of the ensemble's mixture prediction and
*conditional* the mean of the members' entropies; their difference is the predictive
information of the view. The numpy formulas here (:func:`gaussian_entropy`,
:func:`categorical_entropy`, :func:`bernoulli_entropy`, with the floors
:data:`CATEGORICAL_FLOOR` and :data:`BERNOULLI_FLOOR`) define those entropies; the mapper
evaluates the same formulas on torch tensors (``ap_mapper.information``, on the training
device without a round trip through numpy) with these constants, and
test/test_msgs_render_info.py checks that both agree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import PointCloud2

from ap_msgs_py.errors import fail
from ap_msgs_py.point_cloud import array_to_cloud, cloud_to_array
from ap_msgs_py.stamps import StampLike

__all__ = [
    "BERNOULLI_FLOOR",
    "CATEGORICAL_FLOOR",
    "ENTROPY_FIELDS",
    "ENTROPY_KINDS",
    "LOG_2PI_E",
    "MODALITIES",
    "POSITION_FIELDS",
    "RENDER_INFO_DTYPE",
    "RenderInfo",
    "bernoulli_entropy",
    "categorical_entropy",
    "cloud_to_render_info",
    "entropy_field",
    "gaussian_entropy",
    "pack_render_info",
    "render_info_to_cloud",
    "unpack_entropies",
    "unpack_render_info",
]

MODALITIES = ("rgb", "depth", "semantic", "occupancy")
"""Modality order: the columns of every (K, 4) entropy or information array."""
ENTROPY_KINDS = ("marginal", "conditional")
"""The two entropies per modality: of the mixture, and the members' mean."""
POSITION_FIELDS = ("x", "y", "z")
"""Fields holding the requested pose's position, metres."""


def entropy_field(modality: str, kind: str) -> str:
    """Field name of one entropy: ``entropy_field("depth", "marginal") == "depth_marginal"``.

    Raises:
        MsgError: an unknown modality or kind.
    """
    if modality not in MODALITIES:
        raise fail("modality", f"one of {list(MODALITIES)}", modality)
    if kind not in ENTROPY_KINDS:
        raise fail("kind", f"one of {list(ENTROPY_KINDS)}", kind)
    return f"{modality}_{kind}"


ENTROPY_FIELDS = tuple(f"{m}_{k}" for m in MODALITIES for k in ENTROPY_KINDS)
"""``rgb_marginal, rgb_conditional, depth_marginal, ...``: the entropy fields, in order."""

RENDER_INFO_DTYPE = np.dtype(
    [(n, np.float32) for n in POSITION_FIELDS] + [(n, np.float32) for n in ENTROPY_FIELDS]
)
"""Structured dtype of one render-info point (all float32, packed, no padding)."""


class RenderInfo(NamedTuple):
    """The render-info cloud as arrays (K views, modality order :data:`MODALITIES`)."""

    position: npt.NDArray[np.float64]
    """(K, 3) position of each requested pose, metres."""
    marginal: npt.NDArray[np.float64]
    """(K, 4) entropy of the ensemble's mixture prediction, nats."""
    conditional: npt.NDArray[np.float64]
    """(K, 4) mean over members of each member's entropy, nats."""

    def information(self) -> npt.NDArray[np.float64]:
        """(K, 4) predictive information ``marginal - conditional``, nats."""
        return self.marginal - self.conditional


def pack_render_info(
    position: npt.ArrayLike, marginal: npt.ArrayLike, conditional: npt.ArrayLike
) -> npt.NDArray[np.void]:
    """(K,) structured array of :data:`RENDER_INFO_DTYPE` (values cast to float32).

    Args:
        position: (K, 3) metres.
        marginal: (K, 4) nats, columns in :data:`MODALITIES` order.
        conditional: (K, 4) nats.

    Raises:
        MsgError: shapes that do not match.
    """
    p = np.asarray(position)
    marg, cond = np.asarray(marginal), np.asarray(conditional)
    if p.ndim != 2 or p.shape[1] != len(POSITION_FIELDS):
        raise fail("position", "shape (K, 3)", p.shape)
    for name, a in (("marginal", marg), ("conditional", cond)):
        if a.shape != (len(p), len(MODALITIES)):
            raise fail(name, f"shape ({len(p)}, {len(MODALITIES)})", a.shape)
    out = np.zeros(len(p), RENDER_INFO_DTYPE)
    for i, n in enumerate(POSITION_FIELDS):
        out[n] = p[:, i]
    for i, m in enumerate(MODALITIES):
        out[f"{m}_marginal"] = marg[:, i]
        out[f"{m}_conditional"] = cond[:, i]
    return out


def _require(a: np.ndarray, fields: tuple[str, ...]) -> None:
    names = a.dtype.names or ()
    missing = [n for n in fields if n not in names]
    if missing:
        raise fail(
            "render info fields", f"{list(fields)}", f"{list(names)} (missing {missing})",
            quote=False,
        )


def unpack_entropies(
    arr: npt.NDArray[np.void],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(..., 4) float64 marginal and conditional entropies of a render-info structured array.

    Only the :data:`ENTROPY_FIELDS` are read (others are ignored); the leading shape is kept.

    Raises:
        MsgError: an entropy field is missing.
    """
    a = np.asarray(arr)
    _require(a, ENTROPY_FIELDS)
    marg = np.stack([a[f"{m}_marginal"] for m in MODALITIES], axis=-1)
    cond = np.stack([a[f"{m}_conditional"] for m in MODALITIES], axis=-1)
    return marg.astype(np.float64), cond.astype(np.float64)


def unpack_render_info(arr: npt.NDArray[np.void]) -> RenderInfo:
    """:class:`RenderInfo` (float64) of a render-info structured array (leading shape kept).

    Extra fields are ignored.

    Raises:
        MsgError: a field of :data:`RENDER_INFO_DTYPE` is missing.
    """
    a = np.asarray(arr)
    _require(a, RENDER_INFO_DTYPE.names)
    pos = np.stack([a[n] for n in POSITION_FIELDS], axis=-1)
    return RenderInfo(pos.astype(np.float64), *unpack_entropies(a))


def render_info_to_cloud(
    info: RenderInfo, stamp: StampLike = None, frame_id: str = ""
) -> PointCloud2:
    """PointCloud2 (unorganised, K points) of ``info``.

    Raises:
        MsgError: shapes that do not match (see :func:`pack_render_info`).
    """
    return array_to_cloud(
        pack_render_info(info.position, info.marginal, info.conditional), stamp, frame_id
    )


def cloud_to_render_info(msg: PointCloud2) -> RenderInfo:
    """:class:`RenderInfo` of a render-info PointCloud2 (K points, flattened).

    Raises:
        MsgError: an invalid cloud or a missing field.
    """
    return unpack_render_info(cloud_to_array(msg).reshape(-1))


# ---------------------------------------------------------------- the entropies, nats

LOG_2PI_E = math.log(2 * math.pi * math.e)
"""``log(2 pi e)``: a Gaussian of variance v has entropy ``0.5 * (LOG_2PI_E + log v)``."""
CATEGORICAL_FLOOR = 1e-12
"""Probabilities are raised to at least this before ``p log p`` (0 log 0 = 0)."""
BERNOULLI_FLOOR = 1e-6
"""Bernoulli probabilities are clipped to [floor, 1 - floor] (float32-safe)."""


def gaussian_entropy(variance: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Differential entropy of a Gaussian of ``variance``, nats (float64)."""
    return 0.5 * (LOG_2PI_E + np.log(np.asarray(variance, dtype=np.float64)))


def categorical_entropy(probs: npt.ArrayLike, axis: int = -1) -> npt.NDArray[np.float64]:
    """Entropy of categorical distributions along ``axis``, nats (float64)."""
    p = np.maximum(np.asarray(probs, dtype=np.float64), CATEGORICAL_FLOOR)
    return -(p * np.log(p)).sum(axis=axis)


def bernoulli_entropy(p: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Entropy of Bernoulli variables with success probability ``p``, nats (float64)."""
    q = np.clip(np.asarray(p, dtype=np.float64), BERNOULLI_FLOOR, 1 - BERNOULLI_FLOOR)
    return -(q * np.log(q) + (1 - q) * np.log(1 - q))
