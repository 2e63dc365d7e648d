"""``forceu train``: train a VLA preset on a LeRobot dataset, or on the synthetic generator when --data is omitted.

torch and the vla model code are imported inside :func:`main`, never at import time.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scenarios.commands.train_recipe import Validator, cached_tokens, encoders_from, learner_stats, prepare_model
from scenarios.commands.train_recipe import pretraining_frames  # noqa: F401 (importable from here, as before)
from scenarios.dataset.validation import LAYOUTS
from twin.errors import UsageError
from twin.io import atomic_write_json

RUN_FILE = "run.json"  # how the run's data was chosen, so that --resume rebuilds the same dataset


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    from vla.config import PRESET_NAMES

    parser.description = (
        "Train a VLA preset (ForceU-VLA or a baseline). With --data DIR it reads a LeRobot dataset through "
        "vla.lerobot_loader.LeRobotFrames; WITHOUT --data IT TRAINS ON THE SYNTHETIC GENERATOR "
        "(vla.synthetic.SyntheticScans), for trying the pipeline. Checkpoints go to OUT/checkpoints/<step>/ "
        "(safetensors weights, JSON config, normalisation stats, optimizer and RNG state); --resume continues "
        "the latest one exactly.")
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.add_argument("--config", metavar="NAME",
                        help=f"preset: {', '.join(PRESET_NAMES)}; append '-tiny' for the test size "
                             "(required unless --resume)")
    parser.add_argument("--data", metavar="DIR", nargs="+",
                        help="LeRobot dataset root(s), e.g. the demonstrations and DAgger rounds (omit: synthetic)")
    _recipe_arguments(parser)
    parser.add_argument("--validate", type=int, default=0, metavar="N",
                        help="at each checkpoint run N closed-loop episodes on validation subjects and keep "
                             "the best checkpoint by success in OUT/best (0: off)")
    parser.add_argument("--validate-layout", default="crossed", choices=LAYOUTS,
                        help="the validation episodes (scenarios.dataset.validation): crossed, paired, bodies "
                             "(on 10-19) or stratified (10-19, 160-199; task 5, lying off nominal, obese oversampled)")
    parser.add_argument("--out", metavar="DIR", help="run folder for checkpoints and the loss log (required, except "
                        "with --prepare-only, which writes only --encoders)")
    parser.add_argument("--steps", type=int, default=30_000, help="total optimiser steps (the paper: 30k)")
    parser.add_argument("--batch-size", type=int, default=8, help="batch size (the paper: 8)")
    parser.add_argument("--lr", type=float, default=3e-4, help="peak learning rate (AdamW, warmup + cosine)")
    parser.add_argument("--warmup-steps", type=int, default=500, help="linear warmup steps")
    parser.add_argument("--horizon", type=int, default=None, help="action chunk length H (preset default: 10)")
    parser.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:1, ...")
    parser.add_argument("--bf16", action="store_true", help="bf16 autocast for the forward pass")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    parser.add_argument("--seed", type=int, default=0, help="seed of weights, batch order and noise")
    parser.add_argument("--save-every", type=int, default=1000, help="write a checkpoint every N steps")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (None: torch's choice)")
    parser.add_argument("--synthetic-items", type=int, default=2048, help="items of the synthetic dataset")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--ema-decay", type=float, metavar="D", help="average the weights (vla/ema.py), e.g. 0.999")
    parser.add_argument("--data-shares", metavar="W,...",
                        help="with --encoders: each --data folder's share of every batch, in --data order (weights, "
                             "normalised; e.g. 0.5,0.5 for half the batch from the DAgger round); default: uniform "
                             "over the frames (vla/sampling.py)")
    parser.add_argument("--lr-scale", action="append", default=[], metavar="PREFIX=FACTOR",
                        help="the parameters whose name starts with PREFIX train at FACTOR x the scheduled lr "
                             "(repeatable; e.g. view_proj=10 for a new input projection in a fine-tune); default: "
                             "every parameter at the lr")


def _recipe_arguments(parser: argparse.ArgumentParser) -> None:
    """The recipe's arguments: frozen encoders and their tokens, the starting weights, the B-mode history."""
    parser.add_argument("--encoders", metavar="DIR",
                        help="the recipe (docs/vla.md): frozen pretrained encoders from DIR, their tokens cached "
                             "per frame; with --pretrain-encoders they are made there first if missing")
    parser.add_argument("--pretrain-encoders", action="store_true", help="pretrain --encoders DIR when it has none")
    parser.add_argument("--pretrain-steps", type=int, default=1500, help="encoder pretraining steps")
    parser.add_argument("--encoders-from", metavar="CHECKPOINT",
                        help="make --encoders DIR from this trained checkpoint's frozen encoders when DIR has none "
                             "(continue a shipped checkpoint on the tokens its trunk saw); when DIR has encoders, "
                             "check that they are the checkpoint's")
    parser.add_argument("--prepare-only", action="store_true",
                        help="with --encoders: pretrain the encoders and cache the frames' tokens, then stop")
    parser.add_argument("--init-from", metavar="CHECKPOINT",
                        help="start from this checkpoint's weights (DAgger rounds); same preset and size")
    parser.add_argument("--us-history", action="store_true",
                        help="a deviation from the paper: the model also sees the B-mode frame of its previous "
                             "chunk request (replan_steps steps earlier), so breathing's phase and direction show "
                             "(needs --encoders; with --init-from a checkpoint without it, its marker starts fresh)")
    parser.add_argument("--us-history-gap", type=int, default=None, metavar="STEPS",
                        help="with --us-history: the history frame is this many policy steps old instead of "
                             "replan_steps (a multiple of it; e.g. 8 = 0.53 s, where the breath shows more)")


def lr_scales(values) -> tuple[tuple[str, float], ...]:
    """``--lr-scale PREFIX=FACTOR`` values as ``TrainConfig.lr_scales`` (UsageError naming a bad one)."""
    out = []
    for value in values or ():
        prefix, sep, factor = str(value).partition("=")
        try:
            number = float(factor)
        except ValueError:
            number = float("nan")
        if not sep or not prefix or not number > 0 or number == float("inf"):
            raise UsageError(f"--lr-scale {value!r}: write PREFIX=FACTOR with a factor > 0, e.g. view_proj=10")
        out.append((prefix, number))
    return tuple(out)


def _check_meta(folder: str) -> None:
    """Refuse a --data folder whose meta files are damaged (DatasetError naming the first problem), before any
    loader walks them."""
    from scenarios.dataset.check import check_dataset_meta
    from scenarios.dataset.errors import DatasetError

    problems = check_dataset_meta(folder).problems
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise DatasetError(f"--data {folder!r}: {problems[0]}{more}; run forceu dataset check {folder}")


def _check_args(args: argparse.Namespace) -> None:
    """Refuse bad values before any data is read or any step is trained."""
    from scenarios.commands.checks import check_output_dir

    for flag, value, least in (("--horizon", args.horizon, 1), ("--steps", args.steps, 1),
                               ("--batch-size", args.batch_size, 1), ("--save-every", args.save_every, 1),
                               ("--warmup-steps", args.warmup_steps, 0), ("--workers", args.workers, 0),
                               ("--validate", args.validate, 0), ("--synthetic-items", args.synthetic_items, 1)):
        if value is not None and value < least:
            raise UsageError(f"{flag} {value}: must be an integer >= {least}")
    if not args.lr > 0:
        raise UsageError(f"--lr {args.lr:g}: must be a positive learning rate")
    lr_scales(args.lr_scale)
    for folder in args.data or ():
        if not Path(folder).is_dir():
            raise UsageError(f"--data {folder!r} is not a folder; give a LeRobot dataset written by forceu collect")
    if args.out is None and (not args.prepare_only or args.resume):
        raise UsageError("--out DIR is required: the run folder for checkpoints and the loss log (only "
                         "--prepare-only, which writes nothing but --encoders, runs without it)")
    if args.us_history_gap is not None and not args.us_history:
        raise UsageError("--us-history-gap needs --us-history (it sets how old the history frame is)")
    if args.us_history and not args.encoders:
        raise UsageError("--us-history needs --encoders DIR: the previous frame's tokens come from the token cache")
    if args.prepare_only and not args.encoders:
        raise UsageError("--prepare-only needs --encoders DIR: it pretrains the encoders and caches the tokens there")
    if args.data_shares is not None:
        args.data_shares = _shares(args.data_shares)
        if not args.encoders:
            raise UsageError("--data-shares needs --encoders DIR (several --data folders train on cached tokens)")
        if args.data and len(args.data_shares) != len(args.data):
            raise UsageError(f"--data-shares gives {len(args.data_shares)} shares for {len(args.data)} --data "
                             "folders: give one share per folder, in --data order")
    check_output_dir("--out", args.out)


def _dataset(data, horizon: int, config, items: int, seed: int):
    if isinstance(data, (list, tuple)):
        if len(data) > 1:
            raise UsageError("several --data folders need the recipe's cached tokens: add --encoders DIR")
        data = data[0]
    if data is None:
        from vla.synthetic import SyntheticScans

        return SyntheticScans(items, horizon=horizon, camera_size=config.camera_size, us_size=config.us_size,
                              seed=seed)
    try:
        from vla.lerobot_loader import LeRobotFrames
    except ModuleNotFoundError as exc:
        if exc.name in ("vla.lerobot_loader", "vla"):
            raise UsageError("--data needs vla.lerobot_loader.LeRobotFrames, which this installation does not "
                             "have yet; omit --data to train on the synthetic generator") from exc
        raise
    return LeRobotFrames(data, horizon=horizon)


def _plan(args: argparse.Namespace, out: Path):
    """(model config, run record) for a fresh run or a resumed one; raises ValueError naming the problem."""
    from vla.checkpoint import list_checkpoints, load_config
    from vla.config import get_config

    overrides = {"horizon": args.horizon} if args.horizon is not None else {}
    if args.us_history:
        overrides["us_history"] = True
    if args.us_history_gap is not None:
        overrides["us_history_gap"] = args.us_history_gap
    data = args.data[0] if args.data and len(args.data) == 1 else args.data  # one folder: a plain path
    run = {"data": data, "synthetic_items": args.synthetic_items, "seed": args.seed}
    if args.data_shares is not None:
        run["data_shares"] = list(args.data_shares)
    if args.resume:
        found = list_checkpoints(out)
        if not found:
            raise UsageError(f"nothing to resume in {str(out)!r} (no checkpoints/<step>/ folders)")
        config = load_config(found[-1])
        if args.config is not None:
            asked = get_config(args.config, **overrides)
            if (asked.name, asked.size, asked.horizon) != (config.name, config.size, config.horizon):
                raise UsageError(f"--config {args.config} (horizon {asked.horizon}) does not match the "
                                 f"checkpoint's preset {config.name!r} ({config.size}, horizon {config.horizon})")
        if args.us_history and not config.us_history:
            raise UsageError(f"--us-history: the checkpoints in {str(out)!r} were trained without it; resume "
                             "without --us-history, or start a new --out")
        if args.us_history_gap is not None and args.us_history_gap != config.us_history_gap:
            raise UsageError(f"--us-history-gap {args.us_history_gap}: the checkpoints in {str(out)!r} were trained "
                             f"with a gap of {config.us_history_gap} (0: replan_steps); resume without it")
        stored = json.loads((out / RUN_FILE).read_text()) if (out / RUN_FILE).is_file() else {}
        if args.data_shares is not None and list(args.data_shares) != stored.get("data_shares"):
            raise UsageError(f"--data-shares {','.join(map(repr, args.data_shares))}: the run in {str(out)!r} was "
                             f"trained with shares {stored.get('data_shares')} (None: uniform); resume without "
                             "--data-shares, or start a new --out")
        run = {**run, **stored, **({"data": data} if args.data else {})}
        return config, run
    if args.config is None:
        raise UsageError("--config NAME is required (or --resume)")
    config = get_config(args.config, **overrides)
    if out is not None and list_checkpoints(out):
        raise UsageError(f"{str(out)!r} already has checkpoints: pass --resume, or choose another --out")
    return config, run


def main(args: argparse.Namespace) -> int:
    """Run the verb; returns the exit status."""
    import torch

    from vla.config import get_config
    from vla.train import TrainConfig, train

    _check_args(args)
    for folder in args.data or ():  # the data's own checks, after the arguments' and before any work
        _check_meta(folder)
    out = Path(args.out) if args.out is not None else None
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        config, run = _plan(args, out)
    except UsageError:
        raise
    except ValueError as exc:  # an invalid combination of preset and options (VLAConfig names the problem)
        raise UsageError(str(exc)) from exc
    if args.encoders:
        return _train_recipe(args, out, config, run)
    dataset = _dataset(run["data"], config.horizon, config, run["synthetic_items"], run["seed"])
    if not args.resume:  # image sizes follow the data (e.g. cameras recorded at another resolution)
        item = dataset[0]
        sizes = {"camera_size": tuple(item["wrist_image"].shape[:2]), "us_size": tuple(item["ultrasound"].shape)}
        if sizes != {"camera_size": config.camera_size, "us_size": config.us_size}:
            config = get_config(args.config, horizon=config.horizon, **sizes)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / RUN_FILE, run, indent=1)
    train_config = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                               warmup_steps=args.warmup_steps, seed=args.seed, bf16=args.bf16,
                               device=args.device, save_every=args.save_every, workers=args.workers,
                               ema_decay=args.ema_decay, lr_scales=lr_scales(args.lr_scale))
    result = train(None if args.resume else config, train_config, dataset, out, resume=args.resume,
                   progress=not args.no_progress)
    return _report(args, config, result, data=run["data"] or f"synthetic ({run['synthetic_items']} items)")


def _report(args: argparse.Namespace, config, result, **extra) -> int:
    """Print the run's summary (JSON with --json); returns the exit status 0."""
    summary = {"preset": config.name, "size": config.size, "step": result.step, "loss": result.loss,
               "seconds_per_step": result.seconds_per_step, "checkpoint": str(result.checkpoint), **extra}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"trained {config.name} ({config.size}) to step {result.step} on {summary['data']}: "
              f"loss {result.loss:.4f}, {result.seconds_per_step:.3f} s/step; checkpoint {result.checkpoint}")
    return 0


def _train_recipe(args: argparse.Namespace, out: Path, config, run: dict) -> int:
    """The two-core recipe: frozen pretrained encoders, cached tokens, per-stage normalisation, closed-loop
    validation keeping the best checkpoint (docs/vla.md "Recipe")."""
    import dataclasses

    from vla.pretrain import store_stats
    from vla.token_cache import CachedFrames
    from vla.train import TrainConfig, train

    if not run["data"]:
        raise UsageError("--encoders needs --data (the recipe trains on collected datasets)")
    roots = run["data"] if isinstance(run["data"], list) else [run["data"]]
    encoders = Path(args.encoders)
    if args.encoders_from:
        encoders_from(args.encoders_from, encoders)
    store, tokens, caches = cached_tokens(args, config, roots, encoders)
    config = dataclasses.replace(config, frozen_encoders=True)
    if args.prepare_only:
        print(f"encoders in {encoders}, {len(store)} frames and their tokens cached in "
              f"{', '.join(c.name for c in caches)} (one folder a data root)")
        return 0
    if config.ultrasound == "none":
        tokens = {"camera_tokens": tokens["camera_tokens"]}
    dataset = CachedFrames(store, tokens, history_offset=config.history_steps)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / RUN_FILE, {**run, "encoders": str(encoders)}, indent=1)
    train_config = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                               warmup_steps=args.warmup_steps, decay_steps=args.steps, final_lr_ratio=0.02,
                               seed=args.seed, bf16=args.bf16, device=args.device, save_every=args.save_every,
                               workers=args.workers, ema_decay=args.ema_decay, data_shares=run.get("data_shares"),
                               lr_scales=lr_scales(args.lr_scale))
    validator = Validator(out, args.validate, args.validate_layout) if args.validate else None
    sizes = source_frames(caches)
    result = train(None if args.resume else config, train_config, dataset, out, resume=args.resume,
                   stats=learner_stats(args.init_from) or store_stats(store), progress=not args.no_progress,
                   prepare_model=lambda m: prepare_model(m, encoders, args.init_from), on_checkpoint=validator,
                   source_sizes=sizes)
    return _recipe_summary(args, out, config, result, len(store), roots, validator,
                           shares_record(run.get("data_shares"), sizes))


def _recipe_summary(args: argparse.Namespace, out: Path, config, result, frames: int, roots: list,
                    validator, shares: dict | None = None) -> int:
    """Write OUT/summary.json of a recipe run and print the summary; returns the exit status 0."""
    import torch

    extra = {"frames": frames, "data": roots, "data_shares": shares, "threads": torch.get_num_threads(),
             "validation": validator.history if validator else None,
             "best": str(out / "best") if validator and (out / "best").exists() else None}
    summary = {"preset": config.name, "size": config.size, "step": result.step, "loss": result.loss,
               "seconds_per_step": result.seconds_per_step, "checkpoint": str(result.checkpoint), **extra}
    atomic_write_json(out / "summary.json", summary, indent=1)
    return _report(args, config, result, **extra)


def _shares(text: str | tuple) -> tuple[float, ...]:
    """``0.5,0.5`` -> (0.5, 0.5); raises UsageError naming the problem (``vla.sampling.check_shares``)."""
    from vla.sampling import check_shares

    if isinstance(text, tuple):  # already parsed
        return text
    try:
        values = [float(part) for part in str(text).split(",")]
    except ValueError:
        raise UsageError(f"--data-shares {text!r}: give numbers >= 0 separated by commas, one per --data folder, "
                         "e.g. 0.5,0.5") from None
    try:
        return check_shares(values, "--data-shares")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def source_frames(caches: list) -> list[int]:
    """Frames of each data root's token cache, in --data order (the sources of ``--data-shares``)."""
    from vla.token_cache import load_frame_cache

    return [len(load_frame_cache(folder)[0]) for folder in caches]


def shares_record(weights: list | None, sizes: list[int]) -> dict | None:
    """What summary.json says of the shares: the weights given, each source's share of a batch and its frames."""
    if weights is None:
        return None
    from vla.sampling import normalised

    return {"weights": list(weights), "shares": [round(s, 6) for s in normalised(weights)], "frames": sizes,
            "frame_shares": [round(n / max(sum(sizes), 1), 6) for n in sizes]}
