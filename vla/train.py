"""Training loop: AdamW, warmup + cosine learning rate, bf16 autocast option, checkpoints, exact resume.

Exact resume: the learning rate is a function of the step only (its horizon ``decay_steps`` does not depend on
how many steps a run asks for), the batch order is a function of (seed, step) only, and the flow-matching
noise comes from one ``torch.Generator`` whose state is saved with the optimizer state. A run of 2 steps
resumed to 4 therefore ends with the same weights as a run of 4 steps. With ``ema_decay`` the checkpoints hold the
moving average of the weights (``vla.ema``; the training weights beside it), and so does a resumed run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from twin.errors import ForceuError
from vla.checkpoint import (CheckpointError, list_checkpoints, load_model, load_online_weights, load_trainer_state,
                            save_checkpoint, step_dir)
from vla.config import VLAConfig
from vla.data import collate, resolve_device, to_device
from vla.ema import WeightEMA, check_decay
from vla.normalize import STAGE_KEYS, compute_stats
from vla.sampling import SharedStepBatchSampler, check_shares

LOG_FILE = "train_log.jsonl"


class TrainError(ForceuError, ValueError):
    """A training request that cannot run (dataset mismatch, nothing to resume, ...)."""


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings. The paper fine-tunes pretrained weights with AdamW at lr 5e-5, batch 8, for 30k
    iterations; the small models here train from scratch, so the peak lr is higher (3e-4) with a warmup."""

    steps: int = 30_000  # stop after this many optimiser steps (total, counting resumed ones)
    batch_size: int = 8  # the paper's batch size
    lr: float = 3e-4  # peak learning rate
    warmup_steps: int = 500
    decay_steps: int = 30_000  # cosine horizon; fixed so that the schedule does not depend on `steps`
    final_lr_ratio: float = 0.1  # lr at and after decay_steps, relative to the peak
    weight_decay: float = 1e-4  # on weight matrices only (not on norms, biases, tau, gamma)
    betas: tuple[float, float] = (0.9, 0.95)
    grad_clip_norm: float = 1.0
    seed: int = 0
    bf16: bool = False  # bf16 autocast of the forward pass (weights and optimiser stay float32)
    device: str = "auto"
    save_every: int = 1000
    keep_last: int = 3  # checkpoints kept in the run folder (older ones are deleted)
    workers: int = 0  # DataLoader worker processes
    ema_decay: float | None = None  # moving average of the weights (vla.ema), saved as the checkpoints' weights
    # a weight per data source (vla.sampling): each batch's share of each source; None: uniform over the frames
    data_shares: tuple[float, ...] | None = None
    # (parameter-name prefix, factor) pairs: those parameters train at factor x the scheduled lr (e.g.
    # (("view_proj", 10.0),): a new zero-initialised input projection in a fine-tune); () : every parameter at the lr
    lr_scales: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "betas", tuple(self.betas))
        object.__setattr__(self, "lr_scales", check_lr_scales(self.lr_scales))
        try:
            object.__setattr__(self, "ema_decay", check_decay(self.ema_decay))
            object.__setattr__(self, "data_shares", check_shares(self.data_shares))
        except ValueError as exc:
            raise TrainError(str(exc)) from None
        if min(self.steps, self.batch_size, self.save_every, self.keep_last) < 1:
            raise TrainError("steps, batch_size, save_every and keep_last must be >= 1")
        if not self.lr > 0:
            raise TrainError(f"lr must be > 0, got {self.lr}")

    def lr_at(self, step: int) -> float:
        """Learning rate of optimiser step ``step`` (0-based): linear warmup then cosine decay."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / (self.warmup_steps + 1)
        progress = min((step - self.warmup_steps) / max(self.decay_steps - self.warmup_steps, 1), 1.0)
        floor = self.lr * self.final_lr_ratio
        return floor + (self.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


@dataclass
class TrainResult:
    """What a run did: final step, last loss, the checkpoint written and the time per step [s]."""

    step: int
    loss: float
    checkpoint: Path
    seconds_per_step: float
    losses: list[float]


class StepBatchSampler(torch.utils.data.Sampler):
    """Batches of indices for steps ``start`` .. ``end - 1``; a fresh permutation per epoch from (seed, epoch)."""

    def __init__(self, n: int, batch_size: int, seed: int, start: int, end: int):
        self.n, self.batch_size, self.seed, self.start, self.end = n, batch_size, seed, start, end

    def _perm(self, epoch: int) -> torch.Tensor:
        return torch.randperm(self.n, generator=torch.Generator().manual_seed(self.seed * 100_003 + epoch))

    def __len__(self) -> int:
        return max(self.end - self.start, 0)

    def __iter__(self):
        cache: dict[int, torch.Tensor] = {}
        for step in range(self.start, self.end):
            batch = []
            for position in range(step * self.batch_size, (step + 1) * self.batch_size):
                epoch = position // self.n
                if epoch not in cache:
                    cache = {epoch: self._perm(epoch)}
                batch.append(int(cache[epoch][position % self.n]))
            yield batch


def check_lr_scales(scales) -> tuple[tuple[str, float], ...]:
    """``lr_scales`` as a tuple of (prefix, factor > 0) pairs (lists, as a stored run holds them, accepted)."""
    out = []
    for pair in scales or ():
        prefix, factor = pair
        if not isinstance(prefix, str) or not prefix or isinstance(factor, bool) or not float(factor) > 0 \
                or not math.isfinite(float(factor)):
            raise TrainError(f"lr_scales: each entry is (parameter-name prefix, factor > 0), got {pair!r}")
        out.append((prefix, float(factor)))
    if len({p for p, _ in out}) != len(out):
        raise TrainError(f"lr_scales: a prefix is named twice in {out}")
    return tuple(out)


def _param_groups(model: torch.nn.Module, weight_decay: float,
                  lr_scales: tuple[tuple[str, float], ...] = ()) -> list[dict[str, Any]]:
    """AdamW's groups: weight matrices decayed, the rest not; with ``lr_scales`` the parameters whose name starts
    with a prefix in their own pair of groups (``lr_scale`` the factor; the first matching prefix wins). Without
    it the two groups of before, in the same order (so older runs' optimiser states load)."""
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    scale_of = {n: next((f for prefix, f in lr_scales if n.startswith(prefix)), None) for n, _ in named}
    unmatched = [prefix for prefix, _ in lr_scales if not any(n.startswith(prefix) for n, _ in named)]
    if unmatched:
        raise TrainError(f"lr_scales: no trainable parameter's name starts with {unmatched}")
    groups = []
    for factor in [None, *(f for _, f in lr_scales)]:
        if factor is not None and any(g.get("lr_scale") == factor for g in groups):
            continue  # two prefixes at one factor share the groups
        mine = [(n, p) for n, p in named if scale_of[n] == factor]
        for dim_ok, wd in ((lambda d: d >= 2, weight_decay), (lambda d: d < 2, 0.0)):
            params = [p for _, p in mine if dim_ok(p.dim())]
            if factor is None:
                groups.append({"params": params, "weight_decay": wd})
            elif params:
                groups.append({"params": params, "weight_decay": wd, "lr_scale": factor})
    return groups


def _check_dataset(dataset, config: VLAConfig) -> None:
    if len(dataset) == 0:
        raise TrainError("the dataset is empty")
    item = dataset[0]
    images = ("camera_tokens", "us_tokens") if "camera_tokens" in item else ("wrist_image", "side_image", "ultrasound")
    if "camera_tokens" in item and config.ultrasound == "none":
        images = ("camera_tokens",)
    missing = [k for k in (*images, "state", "force", "prompt", "actions") if k not in item]
    if missing:
        raise TrainError(f"dataset items lack {missing}; they have {sorted(item)}")
    shape = tuple(torch.as_tensor(item["actions"]).shape)
    if shape != (config.horizon, config.action_dim):
        raise TrainError(f"dataset actions have shape {list(shape)} but the model wants "
                         f"[{config.horizon}, {config.action_dim}] (horizon H x 6): build the dataset with "
                         f"horizon={config.horizon}")
    for key, want in (("wrist_image", (*config.camera_size, 3)), ("side_image", (*config.camera_size, 3)),
                      ("ultrasound", tuple(config.us_size))) if "wrist_image" in item else ():
        got = tuple(torch.as_tensor(item[key]).shape)
        if got != want:
            raise TrainError(f"dataset {key} has shape {list(got)} but the config wants {list(want)}: build the "
                             "config with camera_size=(H, W) / us_size=(rows, columns) of the data")
    if config.us_history and not {"us_tokens_prev", "ultrasound_prev"} & set(item):
        raise TrainError("us_history models need each item's previous B-mode frame ('us_tokens_prev' or "
                         "'ultrasound_prev'): train them with --encoders (vla.token_cache.CachedFrames with "
                         "history_offset = replan_steps)")
    if config.view_input and "view" not in item:
        raise TrainError("view_input models need each item's view numbers ('view', vla.view_input.VIEW_INPUTS): "
                         "train them on vla.view_input_data.WithView (scripts/view_input_train.py)")
    if config.samm and "stage" not in item:
        raise TrainError("SAMM presets need the 'stage' label in every item")


def train(model_config: VLAConfig | None, train_config: TrainConfig, dataset, out_dir: str | Path, *,
          resume: bool = False, stats: dict[str, Any] | None = None, progress: bool = True,
          prepare_model: Any = None, on_checkpoint: Any = None, source_sizes: Any = None) -> TrainResult:
    """Train a preset on a dataset of training items, writing checkpoints under ``out_dir``.

    Args:
        model_config: the model to build; with ``resume`` it may be None (the checkpoint's is used) and must
            otherwise equal the checkpoint's.
        train_config: optimisation settings. When resuming, the stored settings are kept except ``steps``,
            ``save_every``, ``keep_last``, ``device`` and ``workers``.
        dataset: a torch Dataset of items in the training format (``vla.data``).
        out_dir: run folder; checkpoints go to ``out_dir/checkpoints/<step>/``, the loss log to
            ``out_dir/train_log.jsonl``.
        resume: continue from the latest checkpoint in ``out_dir``.
        stats: normalisation statistics; default: ``dataset.stats`` if the dataset has them, else computed.
        progress: show a tqdm progress bar with the loss.
        prepare_model: called with a freshly built model before training (e.g. to load frozen encoders).
        on_checkpoint: called with (step, checkpoint folder) after each checkpoint is written (e.g. a closed-loop
            validation that keeps the best checkpoint).
        source_sizes: frames of each data source in dataset order, for ``train_config.data_shares`` (stored ones too).

    Raises:
        TrainError: dataset mismatch or nothing to resume. CheckpointError: an unreadable checkpoint.
    """
    from tqdm.auto import tqdm

    out = Path(out_dir)
    if resume:
        train_config, start, model, device, trainer_state, ema = _resumed(out, train_config, model_config, dataset)
    else:
        (model, device, ema), start, trainer_state = _fresh(model_config, train_config, dataset, stats,
                                                            prepare_model), 0, None
    config = model.config
    model.train()
    optimizer = torch.optim.AdamW(_param_groups(model, train_config.weight_decay, train_config.lr_scales),
                                  lr=train_config.lr, betas=train_config.betas)
    generator = torch.Generator(device=device).manual_seed(train_config.seed)
    if trainer_state is not None:  # the optimiser and both generators exactly where the checkpoint left them
        optimizer.load_state_dict(trainer_state["optimizer"])
        generator.set_state(trainer_state["rng"]["generator"]), torch.set_rng_state(trainer_state["rng"]["torch"])
    loader = _loader(dataset, train_config, start, device, source_sizes)

    out.mkdir(parents=True, exist_ok=True)
    log = (out / LOG_FILE).open("a")
    bar = tqdm(total=train_config.steps, initial=start, desc=f"train {config.name}", disable=not progress,
               dynamic_ncols=True)
    run = _Run(out, model, optimizer, generator, train_config, start, ema)
    t0 = time.perf_counter()
    try:
        for batch in loader:
            run.step_on(batch, device, log, bar, on_checkpoint)
    finally:
        bar.close()
        log.close()
    step, losses, checkpoint = run.step, run.losses, run.checkpoint
    if checkpoint is None:  # nothing to do (already at `steps`): the latest checkpoint stands
        checkpoint = list_checkpoints(out)[-1] if list_checkpoints(out) else run.save()
    return TrainResult(step=step, loss=losses[-1] if losses else float("nan"), checkpoint=checkpoint,
                       seconds_per_step=(time.perf_counter() - t0) / max(step - start, 1), losses=losses)


def _loader(dataset, train_config: "TrainConfig", start: int, device, source_sizes=None):
    """The batches of steps ``start`` to ``train_config.steps`` (a resumed run continues the same sequence), each
    source's share fixed with ``data_shares`` (``vla.sampling``)."""
    cfg = train_config
    if cfg.data_shares is None:
        sampler = StepBatchSampler(len(dataset), cfg.batch_size, cfg.seed, start, cfg.steps)
    else:
        sizes = [int(n) for n in source_sizes] if source_sizes is not None else None
        if sizes is None or len(sizes) != len(cfg.data_shares) or sum(sizes) != len(dataset):
            raise TrainError(f"data_shares {list(cfg.data_shares)} need the frames of each of their "
                             f"{len(cfg.data_shares)} data sources adding up to the dataset's {len(dataset)}; got "
                             f"{sizes} (a resumed run keeps its shares: give it the same --data)")
        try:
            sampler = SharedStepBatchSampler(sizes, cfg.data_shares, cfg.batch_size, cfg.seed, start, cfg.steps)
        except ValueError as exc:
            raise TrainError(str(exc)) from None
    return torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate,
                                       num_workers=cfg.workers, pin_memory=device.type == "cuda")


def _resumed(out: Path, train_config: "TrainConfig", model_config: VLAConfig | None, dataset):
    """(train config, start step, model, device, trainer state, weight average or None) of a run continued from
    its latest checkpoint."""
    found = list_checkpoints(out)
    if not found:
        raise TrainError(f"nothing to resume: {str(out)!r} has no checkpoints (train without --resume first)")
    train_state, trainer_state = load_trainer_state(found[-1])
    try:
        stored = TrainConfig(**train_state["train_config"])
        start = int(train_state["step"])
        trainer_state["rng"]["generator"], trainer_state["rng"]["torch"]  # noqa: B018 (present, or a KeyError)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"training state of {str(found[-1])!r} is incomplete: {exc!r}") from exc
    train_config = dataclasses.replace(stored, steps=train_config.steps, save_every=train_config.save_every,
                                       keep_last=train_config.keep_last, device=train_config.device,
                                       workers=train_config.workers)
    device = resolve_device(train_config.device)
    model = load_model(found[-1], device=device)  # with averaging: the average, continued below
    ema = None
    if train_config.ema_decay:
        online = load_online_weights(found[-1])
        if online is None:
            raise CheckpointError(f"{str(found[-1])!r} was trained with ema_decay but lacks its training weights "
                                  "(online.safetensors): it cannot be resumed exactly")
        ema = WeightEMA(model, train_config.ema_decay, shadow=model.state_dict())
        model.load_state_dict(online, strict=True)
    if model_config is not None and model_config != model.config:
        raise CheckpointError(f"cannot resume {str(found[-1])!r} (preset {model.config.name!r}, "
                              f"{model.config.size}) as {model_config.name!r} ({model_config.size}): "
                              "configs differ")
    _check_dataset(dataset, model.config)
    if model.config.frozen_encoders:
        for name in ("vision", "us_encoder"):
            if hasattr(model, name):
                getattr(model, name).requires_grad_(False)
    return train_config, start, model, device, trainer_state, ema


def _fresh(model_config: VLAConfig | None, train_config: "TrainConfig", dataset, stats, prepare_model):
    """(model, device, weight average or None) of a new run: statistics, the seeded initialisation,
    ``prepare_model``, then the average (``train_config.ema_decay``) starting from the prepared weights."""
    if model_config is None:
        raise TrainError("a model config is needed to start a run")
    device = resolve_device(train_config.device)
    _check_dataset(dataset, model_config)
    stats = stats or getattr(dataset, "stats", None) or compute_stats(dataset)
    if model_config.stage_norm and not all(k in stats for k in STAGE_KEYS):
        stats = compute_stats(dataset)  # a dataset's meta/stats.json has no per-stage action statistics
    torch.manual_seed(train_config.seed)
    from vla.model import VLAModel

    model = VLAModel(model_config, stats).to(device)
    if prepare_model is not None:
        prepare_model(model)
    return model, device, WeightEMA(model, train_config.ema_decay) if train_config.ema_decay else None


def _step(model, optimizer, batch, generator, device, train_config: "TrainConfig") -> tuple[float, dict]:
    """One optimiser step; returns the loss and its parts."""
    with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=train_config.bf16):
        loss, parts = model.compute_loss(batch, generator=generator)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), train_config.grad_clip_norm)
    optimizer.step()
    return float(loss.detach()), parts


class _Run:
    """The state of a training loop: its step, losses and last checkpoint, and what one batch does."""

    def __init__(self, out: Path, model, optimizer, generator, train_config: "TrainConfig", start: int,
                 ema: WeightEMA | None = None):
        self.out, self.model, self.optimizer, self.generator = out, model, optimizer, generator
        self.config, self.step, self.losses, self.checkpoint = train_config, start, [], None
        self.ema = ema

    def save(self) -> Path:
        """Write the checkpoint of this step (weights, optimiser, generators) and drop the oldest."""
        rng = {"generator": self.generator.get_state(), "torch": torch.get_rng_state()}
        state = {"step": self.step, "train_config": dataclasses.asdict(self.config),
                 "loss": self.losses[-1] if self.losses else None}
        written = save_checkpoint(step_dir(self.out, self.step), self.model, self.optimizer, rng, state,
                                  averaged=self.ema.state_dict() if self.ema is not None else None)
        for old in list_checkpoints(self.out)[:-self.config.keep_last]:
            shutil.rmtree(old)
        return written

    def step_on(self, batch, device, log, bar, on_checkpoint) -> None:
        """One batch: the scheduled learning rate, an optimiser step, the log line, a checkpoint when due."""
        lr = self.config.lr_at(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group.get("lr_scale", 1.0)
        value, parts = _step(self.model, self.optimizer, to_device(batch, device), self.generator, device,
                             self.config)
        if self.ema is not None:
            self.ema.update(self.model)
        self.step += 1
        if not math.isfinite(value):
            raise TrainError(f"loss became {value} at step {self.step}; lower --lr or disable --bf16")
        self.losses.append(value)
        log.write(json.dumps({"step": self.step, "loss": value, "lr": lr,
                              **{k: float(v) for k, v in parts.items()}}) + "\n")
        bar.update(1)
        bar.set_postfix(loss=f"{value:.4f}", lr=f"{lr:.2e}", refresh=False)
        if self.step % self.config.save_every == 0 or self.step == self.config.steps:
            self.checkpoint = self.save()
            if on_checkpoint is not None:
                bar.clear()
                on_checkpoint(self.step, self.checkpoint)
