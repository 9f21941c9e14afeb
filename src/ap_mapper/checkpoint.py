"""Checkpoints of a trainer: models, optimiser, grids, keyframes and counters.

Only tensors and primitive containers are stored; loading uses torch.load(weights_only=True),
so nothing beyond those is ever unpickled.

Format 2 (this version) stores the fields added with it: the per-member hash designs
(`member_hash`) and bootstraps (`bootstrap`), whose non-default values change what the stored
tensors mean (not their shapes), and the render-time `unknown_space`, `unknown_closing`,
`render_background`, `background_depth_var`. A format-1 checkpoint was trained with one shared
hash design and a redrawn bootstrap (this version's defaults): `load_checkpoint` restores it
with those and warns that it now renders with the unknown-space prior and background term;
`restore_checkpoint` into a trainer with `member_hash='independent'` or `bootstrap='fixed'`
refuses it, naming the format and the settings.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from ap_mapper.config import FORMAT_1_SETTINGS, MapperConfig
from ap_mapper.errors import MapperError
from ap_mapper.trainer import Trainer

FORMAT = 2
"""Checkpoint format written by this version."""
READABLE_FORMATS = (1, 2)
"""Formats it can read (1 only with the training settings it was written with)."""
TRAINING_MEANING = ("member_hash", "bootstrap")
"""Config fields that change what stored tensors mean (not their shapes)."""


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
    with trainer._ingest_lock:  # a frame is in the checkpoint entirely or not at all
        state = _snapshot(trainer)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _snapshot(trainer: Trainer) -> dict:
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
    # Optional in format 2 (absent in older files): stamps of the integrated frames, which
    # `explore --resume` compares with the run's bag (docs/recording.md).
    state["frame_stamps"] = torch.from_numpy(trainer.frame_stamps)
    return state


def _read(path: str | os.PathLike) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as err:
        raise MapperError(f"checkpoint {str(path)!r} does not exist") from err
    except pickle.UnpicklingError as err:
        if "Unsupported global" not in str(err):  # not a pickle of objects: a corrupt file
            raise MapperError(
                f"checkpoint {str(path)!r} could not be read: not a torch checkpoint (corrupt, "
                f"truncated or another kind of file)"
            ) from err
        first = next((ln.strip() for ln in str(err).splitlines() if "Unsupported global" in ln),
                     type(err).__name__)
        raise MapperError(
            f"checkpoint {str(path)!r} refused: it holds objects other than tensors and plain "
            f"containers, and loading it would run their unpickling code; ap_mapper checkpoints "
            f"are read with torch.load(weights_only=True) only (was it written by "
            f"save_checkpoint? do not load files from untrusted sources) [{first}]"
        ) from err
    except Exception as err:  # noqa: BLE001 -- torch raises many types for a bad file
        raise MapperError(f"checkpoint {str(path)!r} could not be read: {err}") from err
    if not isinstance(state, dict) or "format" not in state:
        raise MapperError(f"checkpoint {str(path)!r} is not an ap_mapper checkpoint")
    if type(state["format"]) is not int or state["format"] not in READABLE_FORMATS:
        raise MapperError(
            f"checkpoint {str(path)!r} has format {state['format']!r}; this mapper reads "
            f"formats {list(READABLE_FORMATS)} (written by another version of ap_mapper)"
        )
    if not isinstance(state.get("config", {}), dict):
        raise MapperError(f"checkpoint {str(path)!r} has no config mapping")
    return state


def _stored_settings(state: dict) -> dict[str, object]:
    """The training-meaning settings a checkpoint was written with."""
    if state["format"] == 1:
        return {k: FORMAT_1_SETTINGS[k] for k in TRAINING_MEANING}
    stored = state.get("config", {})
    defaults = {f.name: f.default for f in dataclasses.fields(MapperConfig)}
    return {k: stored.get(k, defaults[k]) for k in TRAINING_MEANING}


def _check_meaning(trainer: Trainer, state: dict, path: str | os.PathLike) -> None:
    stored = _stored_settings(state)
    clash = {k: (v, getattr(trainer.cfg, k)) for k, v in stored.items()
             if getattr(trainer.cfg, k) != v}
    if not clash:
        return
    what = ", ".join(f"{k}={a!r} (this mapper: {b!r})" for k, (a, b) in clash.items())
    if state["format"] == 1:
        raise MapperError(
            f"checkpoint {str(path)!r} has format 1 (written before per-member hash designs "
            f"and the fixed bootstrap of format {FORMAT}): its tensors mean {what}; restore "
            f"it with those settings (-p member_hash:=shared -p bootstrap:=redraw) or start "
            f"afresh"
        )
    raise MapperError(
        f"checkpoint {str(path)!r} was trained with {what}; restore it with the settings it "
        f"was written with"
    )


def restore_checkpoint(trainer: Trainer, path: str | os.PathLike) -> Trainer:
    """Load a checkpoint into an existing trainer (its shapes must match the stored ones)."""
    state = _read(path)
    try:
        _check_meaning(trainer, state, path)
        with trainer.lock:
            trainer.ensemble.load_state_dict(
                {k: v.to(trainer.device) for k, v in state["ensemble"].items()}
            )
            trainer.optimizer.load_state_dict(state["optimizer"])
            c = state["counters"]
            trainer.steps, trainer.frames = int(c["steps"]), int(c["frames"])
            trainer.steps_at_last_frame = int(c["steps_at_last_frame"])
        stamps = state.get("frame_stamps")
        trainer.set_frame_stamps(stamps.numpy() if stamps is not None else np.zeros(0))
        with trainer._obs_lock:
            trainer.observed.load_state_dict(state["observed"])
            trainer._closed = None
        kf = state["keyframes"]
        trainer.keyframes.load_state({
            "rgb": kf["rgb"].numpy(), "depth": kf["depth"].numpy(),
            "semantic": kf["semantic"].numpy(), "poses": kf["poses"].numpy(),
            "order": kf["order"].numpy(), "boot_counts": kf["boot_counts"].numpy(),
            "K": kf["K"].numpy(), "count": int(kf["count"]),
        })
    except MapperError:
        raise
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError) as err:
        raise MapperError(
            f"checkpoint {str(path)!r} does not match this mapper configuration: {err}"
        ) from err
    return trainer


def load_checkpoint(
    path: str | os.PathLike, device: str | None = None, **overrides: object
) -> Trainer:
    """Build a Trainer from a checkpoint's own config and restore its state.

    `overrides` replace config fields that do not change shapes (device, render sizes, ...).
    A format-1 checkpoint is loaded with the training settings it was written with
    (`member_hash='shared'`, `bootstrap='redraw'`) and a warning; rendering uses this
    version's defaults unless overridden (`unknown_space='grid', render_background=False`
    reproduce its old renders).
    """
    state = _read(path)
    try:
        cfg = config_from_primitive(state["config"])
        if state["format"] == 1:
            cfg = dataclasses.replace(cfg, **_stored_settings(state))
    except MapperError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as err:
        raise MapperError(f"checkpoint {str(path)!r} has an invalid config: {err!r}") from err
    if state["format"] == 1:
        warnings.warn(
            f"checkpoint {str(path)!r} has format 1 (before format {FORMAT}): loaded with its "
            f"training settings member_hash='shared', bootstrap='redraw'; it renders with this "
            f"version's unknown_space={cfg.unknown_space!r} and "
            f"render_background={cfg.render_background} unless overridden",
            stacklevel=2,
        )
    if overrides:
        cfg = dataclasses.replace(cfg, **overrides)
    return restore_checkpoint(Trainer(cfg, device=device), path)


__all__ = [
    "FORMAT",
    "READABLE_FORMATS",
    "TRAINING_MEANING",
    "config_from_primitive",
    "load_checkpoint",
    "restore_checkpoint",
    "save_checkpoint",
]
