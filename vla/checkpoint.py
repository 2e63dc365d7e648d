"""Checkpoints: safetensors weights + JSON config + normalisation stats (+ optimizer, RNG and step to resume).

A checkpoint is a folder::

    model.safetensors    weights (float32)
    config.json          {"format": "forceu-vla", "version": 1, "preset": ..., "size": ..., "config": {...}}
    stats.json           normalisation statistics (vla.normalize)
    train_state.json     step, training config, last loss                      (training checkpoints only)
    trainer_state.pt     optimizer state and RNG states (torch.save, loaded weights_only)   (idem)
    online.safetensors   the training weights, when model.safetensors holds their moving average (vla.ema)

A training run writes ``OUT/checkpoints/<step:08d>/``; :func:`resolve_checkpoint` accepts either a checkpoint
folder or such a run folder (then the latest step). Every problem reading one raises :class:`CheckpointError`
naming the file and what is wrong.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from twin.errors import ForceuError
from twin.spec import UnknownNameError
from vla.config import PRESET_NAMES, SIZES, VLAConfig

FORMAT = "forceu-vla"
VERSION = 1
WEIGHTS, CONFIG, STATS = "model.safetensors", "config.json", "stats.json"
TRAIN_STATE, TRAINER_STATE = "train_state.json", "trainer_state.pt"
ONLINE = "online.safetensors"  # the training weights of a run that averages them (model.safetensors: the average)
RUN_SUBDIR = "checkpoints"


class CheckpointError(ForceuError, RuntimeError):
    """A checkpoint that is missing, corrupted or does not match the model it describes."""


def step_dir(out_dir: str | os.PathLike, step: int) -> Path:
    """Folder of the checkpoint written at ``step`` by a training run in ``out_dir``."""
    return Path(out_dir) / RUN_SUBDIR / f"{step:08d}"


def list_checkpoints(out_dir: str | os.PathLike) -> list[Path]:
    """Checkpoint folders of a training run, oldest first."""
    root = Path(out_dir) / RUN_SUBDIR
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.is_dir() and p.name.isdigit() and (p / WEIGHTS).is_file()),
                  key=lambda p: int(p.name))


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """A checkpoint folder, or the latest checkpoint of a training-run folder.

    Raises:
        CheckpointError: the path does not exist or holds no checkpoint.
    """
    folder = Path(path).expanduser()
    if not folder.exists():
        raise CheckpointError(f"checkpoint path {str(folder)!r} does not exist")
    if (folder / CONFIG).is_file() or (folder / WEIGHTS).is_file():
        return folder
    found = list_checkpoints(folder)
    if not found:
        raise CheckpointError(f"{str(folder)!r} is neither a checkpoint folder (with {WEIGHTS} and {CONFIG}) nor a "
                              f"training run with {RUN_SUBDIR}/<step>/ checkpoints")
    return found[-1]


def _write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file {str(path)!r} is missing")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"checkpoint file {str(path)!r} is not valid JSON: {exc}") from exc


def save_checkpoint(directory: str | os.PathLike, model, optimizer: torch.optim.Optimizer | None = None,
                    rng: dict[str, Any] | None = None, train_state: dict[str, Any] | None = None,
                    averaged: dict[str, torch.Tensor] | None = None) -> Path:
    """Write a checkpoint folder (atomically: into a temporary sibling, then renamed).

    Args:
        directory: the checkpoint folder to create (replaced if it exists).
        model: a :class:`vla.model.VLAModel`.
        optimizer: its optimizer, to resume training.
        rng: RNG states to resume exactly (tensors), saved with the optimizer state.
        train_state: JSON-ready training bookkeeping (step, training config, loss).
        averaged: the moving average of the weights (``vla.ema.WeightEMA.state_dict()``): stored as the
            checkpoint's weights (what inference and validation load), the model's own weights as ``ONLINE``.

    Returns:
        The folder written.
    """
    from safetensors.torch import save_file

    final = Path(directory)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    def flat(state):
        return {k: v.detach().float().contiguous().cpu() for k, v in state.items()}

    save_file(flat(averaged if averaged is not None else model.state_dict()), str(tmp / WEIGHTS),
              metadata={"format": FORMAT})
    if averaged is not None:
        save_file(flat(model.state_dict()), str(tmp / ONLINE), metadata={"format": FORMAT})
    cfg = model.config
    _write_json(tmp / CONFIG, {"format": FORMAT, "version": VERSION, "preset": cfg.name, "size": cfg.size,
                               "config": cfg.to_dict()})
    _write_json(tmp / STATS, model.stats)
    if train_state is not None:
        _write_json(tmp / TRAIN_STATE, train_state)
    if optimizer is not None or rng is not None:
        torch.save({"optimizer": None if optimizer is None else optimizer.state_dict(), "rng": rng or {}},
                   tmp / TRAINER_STATE)
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    return final


def load_config(path: str | os.PathLike) -> VLAConfig:
    """The model config stored in a checkpoint (no weights read).

    Raises:
        CheckpointError: missing/bad config.json, wrong format or version, unknown preset, invalid fields.
    """
    folder = resolve_checkpoint(path)
    meta = _read_json(folder / CONFIG)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{str(folder / CONFIG)!r} is not a {FORMAT} config (format "
                              f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("version") != VERSION:
        raise CheckpointError(f"{str(folder / CONFIG)!r} has version {meta.get('version')!r}; this code reads "
                              f"version {VERSION}")
    preset, size = meta.get("preset"), meta.get("size")
    if preset not in PRESET_NAMES:
        raise CheckpointError(f"{str(folder / CONFIG)!r}: {UnknownNameError('VLA preset', preset, PRESET_NAMES)}")
    if size not in SIZES:
        raise CheckpointError(f"{str(folder / CONFIG)!r}: {UnknownNameError('VLA preset size', size, SIZES)}")
    fields = meta.get("config")
    if not isinstance(fields, dict):
        raise CheckpointError(f"{str(folder / CONFIG)!r} lacks the 'config' object")
    try:
        return VLAConfig.from_dict(fields)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{str(folder / CONFIG)!r}: {exc}") from exc


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu"):
    """Rebuild a :class:`vla.model.VLAModel` from a checkpoint, in eval mode on ``device``.

    Raises:
        CheckpointError: naming the problem (missing file, bad JSON, unknown preset, invalid stats, unreadable
            weights, missing or unexpected weight keys, shape mismatch on a key, NaN or inf weights).
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from vla.model import VLAModel

    folder = resolve_checkpoint(path)
    config = load_config(folder)
    stats = _read_json(folder / STATS)
    try:
        model = VLAModel(config, stats)
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {str(folder)!r} does not build a model: {exc}") from exc
    if not (folder / WEIGHTS).is_file():
        raise CheckpointError(f"checkpoint file {str(folder / WEIGHTS)!r} is missing")
    try:
        weights = load_file(str(folder / WEIGHTS), device="cpu")
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"cannot read weights {str(folder / WEIGHTS)!r}: {exc}") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    if missing or unexpected:
        raise CheckpointError(f"weights {str(folder / WEIGHTS)!r} do not match preset {config.name!r} "
                              f"({config.size}): missing keys {missing[:8]}, unexpected keys {unexpected[:8]}")
    for key, tensor in expected.items():
        if tuple(weights[key].shape) != tuple(tensor.shape):
            raise CheckpointError(f"weights {str(folder / WEIGHTS)!r}: shape mismatch on key {key!r}: checkpoint "
                                  f"{list(weights[key].shape)}, model {list(tensor.shape)}")
    broken = [k for k, t in weights.items() if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if broken:
        raise CheckpointError(f"weights {str(folder / WEIGHTS)!r} hold NaN or inf in {len(broken)} tensors "
                              f"({', '.join(broken[:5])}{', ...' if len(broken) > 5 else ''}): the training run "
                              "diverged or the file was damaged; use an earlier checkpoint")
    model.load_state_dict(weights, strict=True)
    return model.to(device).eval()


def load_trainer_state(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """(train_state.json, trainer_state.pt contents) of a training checkpoint.

    Raises:
        CheckpointError: either file is missing or unreadable.
    """
    folder = resolve_checkpoint(path)
    train_state = _read_json(folder / TRAIN_STATE)
    if not (folder / TRAINER_STATE).is_file():
        raise CheckpointError(f"checkpoint file {str(folder / TRAINER_STATE)!r} is missing (not a training "
                              "checkpoint: it cannot be resumed)")
    try:
        trainer_state = torch.load(folder / TRAINER_STATE, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for a corrupted pickle
        raise CheckpointError(f"cannot read {str(folder / TRAINER_STATE)!r}: {exc}") from exc
    return train_state, trainer_state


def load_online_weights(path: str | os.PathLike) -> dict[str, torch.Tensor] | None:
    """The training weights of a checkpoint whose ``model.safetensors`` is their moving average, else None.

    Raises:
        CheckpointError: the file is there but unreadable.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    file = resolve_checkpoint(path) / ONLINE
    if not file.is_file():
        return None
    try:
        return load_file(str(file), device="cpu")
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"cannot read training weights {str(file)!r}: {exc}") from exc
