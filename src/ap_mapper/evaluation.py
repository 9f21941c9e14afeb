"""Evaluation of the ensemble at test poses against ground-truth frames."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from ap_mapper.errors import MapperError
from ap_mapper.keyframes import Frame
from ap_mapper.rendering import RenderOutput


class EvaluationResult(NamedTuple):
    """Scores over all test views (ensemble mean prediction) and the renders for plots."""

    psnr: float
    """Colour PSNR, dB (colour in [0, 1])."""
    depth_mse: float
    """Mean squared depth error on pixels with finite ground-truth depth, m^2."""
    semantic_ce: float
    """Mean class cross-entropy on pixels with a class id < num_classes, nats."""
    rgb_coverage: float
    """Fraction of colour channels whose truth lies within 1 sigma of the mixture."""
    depth_coverage: float
    """Fraction of valid depth pixels within 1 sigma of the mixture."""
    rgb: np.ndarray
    """(B, H, W, 3) uint8 rendered colour (ensemble mean)."""
    depth: np.ndarray
    """(B, H, W) float32 rendered depth, metres."""
    semantic: np.ndarray
    """(B, H, W) uint16 rendered class ids (argmax of mean probabilities)."""
    depth_std: np.ndarray
    """(B, H, W) float32 mixture standard deviation of depth, metres."""


def evaluate_renders(
    renders: RenderOutput,
    frames: Sequence[Frame],
    *,
    min_rgb_var: float = 1e-4,
    min_depth_var: float = 1e-4,
) -> EvaluationResult:
    """Score member renders (M, B, H, W, ...) against B ground-truth frames of the same size."""
    if len(frames) != renders.depth.shape[1]:
        raise MapperError(f"{len(frames)} frames for {renders.depth.shape[1]} rendered views")
    gt_rgb = np.stack([f.rgb for f in frames]).astype(np.float64) / 255.0
    gt_depth = np.stack([f.depth for f in frames]).astype(np.float64)
    gt_sem = np.stack([f.semantic for f in frames]).astype(np.int64)
    if gt_depth.shape != tuple(renders.depth.shape[1:]):
        raise MapperError(
            f"ground truth {gt_depth.shape} does not match renders {tuple(renders.depth.shape)}"
        )
    rgb_m = renders.rgb.double()
    rgb_mean = rgb_m.mean(0).numpy()
    rgb_var = ((renders.rgb_var.double() + min_rgb_var).mean(0) + rgb_m.var(0, unbiased=False))
    d_m = renders.depth.double()
    depth_mean = d_m.mean(0).numpy()
    depth_var = ((renders.depth_var.double() + min_depth_var).mean(0)
                 + d_m.var(0, unbiased=False)).numpy()
    probs = renders.semantic.double().mean(0).numpy()
    mse = float(np.mean((rgb_mean - gt_rgb) ** 2))
    psnr = float(-10 * np.log10(max(mse, 1e-12)))
    valid = np.isfinite(gt_depth) & (gt_depth > 0)
    err = depth_mean - gt_depth
    depth_mse = float(np.mean(err[valid] ** 2)) if valid.any() else float("nan")
    depth_std = np.sqrt(depth_var)
    depth_cov = float(np.mean(np.abs(err[valid]) <= depth_std[valid])) if valid.any() else 0.0
    rgb_cov = float(np.mean(np.abs(rgb_mean - gt_rgb) <= np.sqrt(rgb_var.numpy())))
    c = probs.shape[-1]
    sem_valid = (gt_sem >= 0) & (gt_sem < c)
    if sem_valid.any():
        p_true = np.take_along_axis(probs, np.clip(gt_sem, 0, c - 1)[..., None], -1)[..., 0]
        ce = float(np.mean(-np.log(np.clip(p_true[sem_valid], 1e-12, None))))
    else:
        ce = float("nan")
    return EvaluationResult(
        psnr, depth_mse, ce, rgb_cov, depth_cov,
        (np.clip(rgb_mean, 0, 1) * 255 + 0.5).astype(np.uint8), depth_mean.astype(np.float32),
        probs.argmax(-1).astype(np.uint16), depth_std.astype(np.float32),
    )


def evaluate(
    renderer: object, poses: np.ndarray, frames: Sequence[Frame], K: np.ndarray
) -> EvaluationResult:
    """Render test poses with a Trainer or Ensemble and score them against ground truth.

    Args:
        renderer: object with `render_views(T, width, height, K)` and `cfg`.
        poses: (B, 4, 4) test poses.
        frames: B ground-truth frames (all the same size as K describes).
        K: (3, 3) intrinsics of the frames.

    Returns:
        EvaluationResult.
    """
    if len(frames) == 0:
        raise MapperError("evaluate needs at least one ground-truth frame")
    h, w = frames[0].depth.shape
    with torch.no_grad():
        renders = renderer.render_views(np.asarray(poses), w, h, K)
    cfg = renderer.cfg
    return evaluate_renders(
        renders, frames, min_rgb_var=cfg.min_rgb_var, min_depth_var=cfg.min_depth_var
    )


__all__ = [
    "EvaluationResult",
    "evaluate",
    "evaluate_renders",
]
