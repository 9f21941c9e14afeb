"""Semantic NeRF field: hash grid -> density MLP -> colour head (with view) and class head."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from ap_mapper.config import MapperConfig
from ap_mapper.hashgrid import HashGrid, member_hash_design


class FieldOutput(NamedTuple):
    """Field values at N points."""

    density: Tensor
    """(N,) volume density, 1/m."""
    rgb: Tensor
    """(N, 3) colour in [0, 1]."""
    logits: Tensor
    """(N, C) class logits."""


def sh_encode(d: Tensor) -> Tensor:
    """Real spherical harmonics up to degree 2 of unit directions.

    Args:
        d: (N, 3) unit directions.

    Returns:
        (N, 9) SH basis values.
    """
    x, y, z = d.unbind(-1)
    return torch.stack(
        [
            torch.full_like(x, 0.28209479177387814),
            -0.48860251190291987 * y,
            0.48860251190291987 * z,
            -0.48860251190291987 * x,
            1.0925484305920792 * x * y,
            -1.0925484305920792 * y * z,
            0.94617469575755997 * z * z - 0.31539156525252005,
            -1.0925484305920792 * x * z,
            0.54627421529603959 * (x * x - y * y),
        ],
        dim=-1,
    )


class _TruncExp(torch.autograd.Function):
    """exp with a clamped forward and a clamped but never zero gradient (Instant-NGP)."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # noqa: D102
        ctx.save_for_backward(x)
        return torch.exp(x.clamp(max=15.0))

    @staticmethod
    def backward(ctx, g: Tensor) -> Tensor:  # noqa: D102
        (x,) = ctx.saved_tensors
        return g * torch.exp(x.clamp(-15.0, 15.0))


def trunc_exp(x: Tensor) -> Tensor:
    """exp(min(x, 15)) whose gradient stays exp(clamp(x, -15, 15)) (no dead zone)."""
    return _TruncExp.apply(x)


_ROW_BUCKET = 2048


def _pad_rows(x: Tensor, enabled: bool) -> Tensor:
    """Pad (N, F) with zero rows to a multiple of _ROW_BUCKET when enabled.

    The CPU's bf16 matrix kernels (oneDNN) are compiled per shape; a varying number of
    samples would recompile them at almost every call, which costs more than it saves.
    """
    if not enabled or x.device.type != "cpu":
        return x
    n = x.shape[0]
    pad = -n % _ROW_BUCKET
    return torch.cat([x, x.new_zeros(pad, *x.shape[1:])]) if pad else x


class SemanticField(nn.Module):
    """One ensemble member: density MLP of two hidden layers, colour and class heads.

    `width` multiplies the hidden widths (1.0: 128 / 64 units; 0.5: the half-width member);
    `member` of `n_members` picks the hash design (cfg.member_hash).
    """

    def __init__(
        self, cfg: MapperConfig, width: float = 1.0, member: int = 0, n_members: int = 1
    ) -> None:
        super().__init__()
        self.width = float(width)
        self.mixed = False
        """Run the MLPs under bf16 autocast (set by the Ensemble from cfg.precision)."""
        self.num_classes = cfg.num_classes
        self.encoding = HashGrid(
            cfg.bounds_min, cfg.bounds_max, n_levels=cfg.hash_levels,
            n_features=cfg.hash_features, log2_table=cfg.hash_log2_table,
            cell_size=cfg.hash_cell_size, level_scale=cfg.hash_level_scale,
            **dict(zip(("primes", "offset"), member_hash_design(
                member, n_members, cfg.member_hash == "independent"
            ), strict=True)),
        )
        hidden = max(4, round(cfg.density_hidden * width))
        head = max(4, round(cfg.head_hidden * width))
        self.geo_features = cfg.geo_features
        self.density_mlp = nn.Sequential(
            nn.Linear(self.encoding.out_dim, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, 1 + cfg.geo_features),
        )
        self.color_head = nn.Sequential(
            nn.Linear(cfg.geo_features + 9, head), nn.ReLU(inplace=True), nn.Linear(head, 3),
        )
        self.class_head = nn.Sequential(
            nn.Linear(cfg.geo_features, head), nn.ReLU(inplace=True),
            nn.Linear(head, cfg.num_classes),
        )

    def density(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Density and geometry features.

        Args:
            x: (N, 3) world points, metres.

        Returns:
            density (N,) 1/m and geometry features (N, G).
        """
        enc = self.encoding(x)
        n = enc.shape[0]
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.mixed):
            h = self.density_mlp(_pad_rows(enc, self.mixed))
        h = h[:n].float()
        # Truncated exponential with a negative bias: a fresh field is thin (~0.37 / m).
        sigma = trunc_exp(h[:, 0] - 1.0)
        return sigma, h[:, 1:]

    def heads(self, geo: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """Colour and class logits from geometry features and unit view directions.

        Args:
            geo: (N, G) geometry features.
            d: (N, 3) unit view directions.

        Returns:
            rgb (N, 3) in [0, 1] and logits (N, C).
        """
        n = geo.shape[0]
        geo_p = _pad_rows(geo, self.mixed)
        d_p = _pad_rows(sh_encode(d), self.mixed)
        with torch.autocast(geo.device.type, dtype=torch.bfloat16, enabled=self.mixed):
            c = self.color_head(torch.cat([geo_p, d_p], dim=-1))
            logits = self.class_head(geo_p)
        return torch.sigmoid(c[:n].float()), logits[:n].float()

    def forward(self, x: Tensor, d: Tensor) -> FieldOutput:
        """All field values at points x seen along unit directions d, both (N, 3)."""
        sigma, geo = self.density(x)
        rgb, logits = self.heads(geo, d)
        return FieldOutput(sigma, rgb, logits)


__all__ = [
    "FieldOutput",
    "SemanticField",
    "sh_encode",
    "trunc_exp",
]
