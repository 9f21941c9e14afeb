"""Semantic NeRF field: hash grid -> density MLP -> colour head (with view) and class head."""

from __future__ import annotations

import warnings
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


def _padded_bf16(blocks: tuple[Tensor, ...]) -> Tensor:
    """Column blocks (N, F_i) side by side in one bf16 (N + pad, sum F_i) buffer, zero pad rows.

    The same values as ``_pad_rows(torch.cat(blocks, 1), True).to(torch.bfloat16)`` (each
    element is rounded to bf16 once either way) without the fp32 concatenation and padding
    copies: the inference layers' input in one pass.
    """
    n = blocks[0].shape[0]
    pad = -n % _ROW_BUCKET
    out = torch.empty(n + pad, sum(b.shape[1] for b in blocks), dtype=torch.bfloat16,
                      device=blocks[0].device)
    c = 0
    for b in blocks:
        out[:n, c:c + b.shape[1]] = b
        c += b.shape[1]
    out[n:].zero_()
    return out


def _joined(blocks: tuple[Tensor, ...]) -> Tensor:
    """The column blocks side by side (the one block itself when there is one)."""
    return blocks[0] if len(blocks) == 1 else torch.cat(blocks, dim=-1)


def _fused_cpu_linear() -> bool:
    try:
        return bool(torch.backends.mkldnn.is_available()) and hasattr(
            torch.ops.mkldnn, "_linear_pointwise"
        )
    except (AttributeError, RuntimeError):  # pragma: no cover - builds without oneDNN
        return False


_FUSED_CPU_LINEAR = _fused_cpu_linear()
"""Whether oneDNN's fused linear + ReLU (what torch.compile's CPU backend calls) exists."""


def _mlp_inference(mlp: nn.Sequential, x: Tensor) -> Tensor:
    """Evaluate Linear/ReLU layers in bf16 without autograd: oneDNN linear+ReLU fused.

    The same arithmetic as bf16 autocast (bf16 operands, fp32 accumulation, bf16 outputs;
    the outputs agree bit for bit) without autocast's separate ReLU passes and casts: 3-4x
    faster on the CPU. x must already be padded to a row bucket (oneDNN kernels are planned
    per shape). Returns bf16.
    """
    layers = list(mlp)
    h = x.to(torch.bfloat16)
    i = 0
    while i < len(layers):
        lin = layers[i]
        relu = i + 1 < len(layers) and isinstance(layers[i + 1], nn.ReLU)
        h = torch.ops.mkldnn._linear_pointwise(
            h, lin.weight.to(torch.bfloat16), lin.bias.to(torch.bfloat16),
            "relu" if relu else "none", [], "",
        )
        i += 2 if relu else 1
    return h


class _FusedMLP(torch.autograd.Function):
    """Linear/ReLU layers in bf16 with oneDNN's fused forward and a hand-written backward.

    Differentiable twin of :func:`_mlp_inference` for training: the same operations as bf16
    autocast (bf16 matrix products, ReLU backward on the bf16 outputs, fp32 parameter
    gradients cast from bf16) with the forward's ReLU fused into the products.
    """

    @staticmethod
    def forward(ctx, x: Tensor, relus: tuple[bool, ...], *params: Tensor) -> Tensor:  # noqa: D102
        ws = [p.to(torch.bfloat16) for p in params]
        h = x.to(torch.bfloat16)
        saved = []
        for i, relu in enumerate(relus):
            saved.append(h)
            h = torch.ops.mkldnn._linear_pointwise(
                h, ws[2 * i], ws[2 * i + 1], "relu" if relu else "none", [], ""
            )
            if relu:
                saved.append(h)
        ctx.relus = relus
        ctx.x_dtype = x.dtype
        ctx.p_dtypes = [p.dtype for p in params]
        ctx.save_for_backward(*saved, *ws[0::2])
        return h

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor | None, ...]:  # noqa: D102
        relus = ctx.relus
        n = len(relus)
        tensors = ctx.saved_tensors
        weights = tensors[-n:]
        acts = tensors[:-n]
        # acts: per layer its input, then its output when it has a ReLU
        layer_in, layer_out, j = [], [], 0
        for relu in relus:
            layer_in.append(acts[j])
            layer_out.append(acts[j + 1] if relu else None)
            j += 2 if relu else 1
        g = g.to(torch.bfloat16)
        grads: list[Tensor | None] = [None] * (2 * n)
        for i in range(n - 1, -1, -1):
            if relus[i]:
                g = torch.ops.aten.threshold_backward(g, layer_out[i], 0)
            grads[2 * i] = (g.t() @ layer_in[i]).to(ctx.p_dtypes[2 * i])
            grads[2 * i + 1] = g.sum(0).to(ctx.p_dtypes[2 * i + 1])
            if i > 0 or ctx.needs_input_grad[0]:
                g = g @ weights[i]
        gx = g.to(ctx.x_dtype) if ctx.needs_input_grad[0] else None
        return (gx, None, *grads)


def _mlp_train(mlp: nn.Sequential, x: Tensor) -> Tensor:
    """Differentiable bf16 evaluation of Linear/ReLU layers (see _FusedMLP); returns bf16."""
    layers = list(mlp)
    relus, params, i = [], [], 0
    while i < len(layers):
        relu = i + 1 < len(layers) and isinstance(layers[i + 1], nn.ReLU)
        relus.append(relu)
        params += [layers[i].weight, layers[i].bias]
        i += 2 if relu else 1
    return _FusedMLP.apply(x, tuple(relus), *params)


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
            density (N,) 1/m and geometry features (N, G): float32 with autograd, else the
            MLP's own dtype (bf16 when self.mixed).
        """
        enc = self.encoding(x)
        n = enc.shape[0]
        h = self._mlp(self.density_mlp, enc)[:n]
        if torch.is_grad_enabled():
            h = h.float()
        # Truncated exponential with a negative bias: a fresh field is thin (~0.37 / m).
        sigma = trunc_exp(h[:, 0].float() - 1.0)
        # Without autograd bf16 features stay bf16 (the heads' inputs are bf16 anyway; the
        # same values, half the bytes to gather and copy).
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
        c = self._mlp(self.color_head, geo, sh_encode(d))
        logits = self._mlp(self.class_head, geo)
        return torch.sigmoid(c[:n].float()), logits[:n].float()

    def _mlp(self, mlp: nn.Sequential, *blocks: Tensor) -> Tensor:
        """Evaluate Linear/ReLU layers on column blocks side by side (bf16 when self.mixed).

        Rows are padded to a bucket when self.mixed. In bf16 on the CPU through the fused
        oneDNN layers (inference or training), else under autocast. A failing fused call
        (an unsupported CPU) falls back for good with one warning.
        """
        global _FUSED_CPU_LINEAR
        if self.mixed and _FUSED_CPU_LINEAR and blocks[0].device.type == "cpu":
            try:
                if torch.is_grad_enabled():
                    return _mlp_train(mlp, _pad_rows(_joined(blocks), True))
                return _mlp_inference(mlp, _padded_bf16(blocks))
            except RuntimeError as err:
                _FUSED_CPU_LINEAR = False
                warnings.warn(f"ap_mapper: oneDNN's fused bf16 layers failed ({err}); "
                              f"using bf16 autocast", stacklevel=2)
        if len({b.dtype for b in blocks}) > 1:
            blocks = tuple(b.float() for b in blocks)
        x = _joined(blocks)
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.mixed):
            return mlp(_pad_rows(x, self.mixed))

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
