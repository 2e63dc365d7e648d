"""``forceu train``: train a VLA preset on a LeRobot dataset, or on the synthetic generator when --data is omitted.

torch and the vla model code are imported inside :func:`main`, never at import time.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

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
    parser.add_argument("--data", metavar="DIR", help="LeRobot dataset root (omit: synthetic data)")
    parser.add_argument("--out", metavar="DIR", required=True, help="run folder for checkpoints and the loss log")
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


def _fail(message: str) -> int:
    print(f"forceu train: error: {message}", file=sys.stderr)
    return 2


def _dataset(data: str | None, horizon: int, config, items: int, seed: int):
    if data is None:
        from vla.synthetic import SyntheticScans

        return SyntheticScans(items, horizon=horizon, camera_size=config.camera_size, us_size=config.us_size,
                              seed=seed)
    try:
        from vla.lerobot_loader import LeRobotFrames
    except ModuleNotFoundError as exc:
        if exc.name in ("vla.lerobot_loader", "vla"):
            raise ValueError("--data needs vla.lerobot_loader.LeRobotFrames, which this installation does not "
                             "have yet; omit --data to train on the synthetic generator") from exc
        raise
    return LeRobotFrames(data, horizon=horizon)


def _plan(args: argparse.Namespace, out: Path):
    """(model config, run record) for a fresh run or a resumed one; raises ValueError naming the problem."""
    from vla.checkpoint import list_checkpoints, load_config
    from vla.config import get_config

    overrides = {"horizon": args.horizon} if args.horizon else {}
    run = {"data": args.data, "synthetic_items": args.synthetic_items, "seed": args.seed}
    if args.resume:
        found = list_checkpoints(out)
        if not found:
            raise ValueError(f"nothing to resume in {str(out)!r} (no checkpoints/<step>/ folders)")
        config = load_config(found[-1])
        if args.config is not None:
            asked = get_config(args.config, **overrides)
            if (asked.name, asked.size, asked.horizon) != (config.name, config.size, config.horizon):
                raise ValueError(f"--config {args.config} (horizon {asked.horizon}) does not match the "
                                 f"checkpoint's preset {config.name!r} ({config.size}, horizon {config.horizon})")
        if (out / RUN_FILE).is_file():
            run = {**run, **json.loads((out / RUN_FILE).read_text()), **({"data": args.data} if args.data else {})}
        return config, run
    if args.config is None:
        raise ValueError("--config NAME is required (or --resume)")
    config = get_config(args.config, **overrides)
    if list_checkpoints(out):
        raise ValueError(f"{str(out)!r} already has checkpoints: pass --resume, or choose another --out")
    return config, run


def main(args: argparse.Namespace) -> int:
    """Run the verb; returns the exit status."""
    import torch

    from twin.spec import UnknownNameError
    from vla.checkpoint import CheckpointError
    from vla.config import get_config
    from vla.train import TrainConfig, TrainError, train

    out = Path(args.out)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        config, run = _plan(args, out)
        dataset = _dataset(run["data"], config.horizon, config, run["synthetic_items"], run["seed"])
        if not args.resume:  # image sizes follow the data (e.g. cameras recorded at another resolution)
            item = dataset[0]
            sizes = {"camera_size": tuple(item["wrist_image"].shape[:2]), "us_size": tuple(item["ultrasound"].shape)}
            if sizes != {"camera_size": config.camera_size, "us_size": config.us_size}:
                config = get_config(args.config, horizon=config.horizon, **sizes)
            out.mkdir(parents=True, exist_ok=True)
            (out / RUN_FILE).write_text(json.dumps(run, indent=1) + "\n")
        train_config = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                                   warmup_steps=args.warmup_steps, seed=args.seed, bf16=args.bf16,
                                   device=args.device, save_every=args.save_every, workers=args.workers)
        result = train(None if args.resume else config, train_config, dataset, out, resume=args.resume,
                       progress=not args.no_progress)
    except (UnknownNameError, CheckpointError, TrainError, ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    summary = {"preset": config.name, "size": config.size, "step": result.step, "loss": result.loss,
               "seconds_per_step": result.seconds_per_step, "checkpoint": str(result.checkpoint),
               "data": run["data"] or f"synthetic ({run['synthetic_items']} items)"}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"trained {config.name} ({config.size}) to step {result.step} on {summary['data']}: "
              f"loss {result.loss:.4f}, {result.seconds_per_step:.3f} s/step; checkpoint {result.checkpoint}")
    return 0
