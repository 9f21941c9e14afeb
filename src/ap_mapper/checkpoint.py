"""Checkpoints of a trainer: models, optimiser, grids, keyframes and counters.

Only tensors and primitive containers are stored; loading uses torch.load(weights_only=True),
so nothing beyond those is ever unpickled.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from ap_mapper.config import MapperConfig
from ap_mapper.errors import MapperError
from ap_mapper.trainer import Trainer

FORMAT = 1


def _config_to_primitive(cfg: MapperConfig) -> dict[str, object]:
    values = dataclasses.asdict(cfg)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}


def config_from_primitive(values: dict[str, object]) -> MapperConfig:
    """Rebuild a MapperConfig from a checkpoint's stored values (unknown keys are ignored)."""
    names = {f.name: f for f in dataclasses.fields(MapperConfig)}
    kwargs = {
        k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items() if k in names
    }
    return MapperConfig(**kwargs)


def save_checkpoint(trainer: Trainer, path: str | os.PathLike) -> Path:
    """Write the trainer's state atomically (temp file + rename).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    kf = trainer.keyframes.state()
    with trainer.lock:
        state = {
            "format": FORMAT,
            "config": _config_to_primitive(trainer.cfg),
            "ensemble": {k: v.detach().cpu().clone() for k, v in
                         trainer.ensemble.state_dict().items()},
            "optimizer": trainer.optimizer.state_dict(),
            "counters": {"steps": trainer.steps, "frames": trainer.frames,
                         "steps_at_last_frame": trainer.steps_at_last_frame},
        }
        state["optimizer"] = {
            "state": {
                k: {n: (t.detach().cpu().clone() if isinstance(t, torch.Tensor) else t)
                    for n, t in v.items()}
                for k, v in state["optimizer"]["state"].items()
            },
            "param_groups": state["optimizer"]["param_groups"],
        }
    with trainer._obs_lock:
        state["observed"] = {k: v.clone() for k, v in trainer.observed.state_dict().items()}
    state["keyframes"] = {
        "rgb": torch.from_numpy(np.asarray(kf["rgb"])),
        "depth": torch.from_numpy(np.asarray(kf["depth"])),
        "semantic": torch.from_numpy(np.asarray(kf["semantic"]).astype(np.int32)),
        "poses": torch.from_numpy(np.asarray(kf["poses"])),
        "order": torch.from_numpy(np.asarray(kf["order"])),
        "boot_counts": torch.from_numpy(np.asarray(kf["boot_counts"])),
        "K": torch.from_numpy(np.asarray(kf["K"], np.float64)),
        "count": int(kf["count"]),
    }
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _read(path: str | os.PathLike) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as err:
        raise MapperError(f"checkpoint {str(path)!r} does not exist") from err
    except Exception as err:  # noqa: BLE001 -- torch raises many types for a bad file
        raise MapperError(f"checkpoint {str(path)!r} could not be read: {err}") from err
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise MapperError(
            f"checkpoint {str(path)!r} is not an ap_mapper checkpoint of format {FORMAT}"
        )
    return state


def restore_checkpoint(trainer: Trainer, path: str | os.PathLike) -> Trainer:
    """Load a checkpoint into an existing trainer (its shapes must match the stored ones)."""
    state = _read(path)
    try:
        with trainer.lock:
            trainer.ensemble.load_state_dict(
                {k: v.to(trainer.device) for k, v in state["ensemble"].items()}
            )
            trainer.optimizer.load_state_dict(state["optimizer"])
            c = state["counters"]
            trainer.steps, trainer.frames = int(c["steps"]), int(c["frames"])
            trainer.steps_at_last_frame = int(c["steps_at_last_frame"])
        with trainer._obs_lock:
            trainer.observed.load_state_dict(state["observed"])
        kf = state["keyframes"]
        trainer.keyframes.load_state({
            "rgb": kf["rgb"].numpy(), "depth": kf["depth"].numpy(),
            "semantic": kf["semantic"].numpy(), "poses": kf["poses"].numpy(),
            "order": kf["order"].numpy(), "boot_counts": kf["boot_counts"].numpy(),
            "K": kf["K"].numpy(), "count": int(kf["count"]),
        })
    except (RuntimeError, KeyError, ValueError) as err:
        raise MapperError(
            f"checkpoint {str(path)!r} does not match this mapper configuration: {err}"
        ) from err
    return trainer


def load_checkpoint(
    path: str | os.PathLike, device: str | None = None, **overrides: object
) -> Trainer:
    """Build a Trainer from a checkpoint's own config and restore its state.

    `overrides` replace config fields that do not change shapes (device, render sizes, ...).
    """
    cfg = config_from_primitive(_read(path)["config"])
    if overrides:
        cfg = dataclasses.replace(cfg, **overrides)
    return restore_checkpoint(Trainer(cfg, device=device), path)
