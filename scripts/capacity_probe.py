"""Held-out offline action loss of one training run, scoring the training weights and EMAs of several decays at
the same steps (issue 32: the EMA decay and the capacity probe, width 128 against 256). A diagnostic, not the
closed-loop target (``vla/heldout.py``).

The training frames come from ``--train`` datasets, the held-out ones from ``--heldout`` datasets of other subjects
(no subject in both; no protocol subject in either, ``scenarios.protocol.pools``). The frozen encoders are read from
``--encoders``; where the folder has none they are pretrained there first at the run's width on the training
frames only (``--pretrain-steps``), so a width-256 run gets width-256 encoders made the same way as a width-128 one.

    # the EMA decays on a round-like fine-tune of the shipped checkpoint (its encoders, its statistics)
    python scripts/capacity_probe.py --train data/s32-snap --heldout data/s32-val --encoders runs/m-enc \
        --init-from checkpoints/forceu-vla+pool-dagger --steps 600 --out runs/s32-probe/ema.jsonl
    # width 128 against 256 from scratch, each on encoders pretrained alike
    python scripts/capacity_probe.py --train data/s32-snap --heldout data/s32-val --encoders runs/s32-enc128 \
        --pretrain-steps 400 --width 128 --steps 400 --out runs/s32-probe/w128.jsonl
    python scripts/capacity_probe.py --train data/s32-snap --heldout data/s32-val --encoders runs/s32-enc256 \
        --pretrain-steps 400 --width 256 --steps 400 --out runs/s32-probe/w256.jsonl

Each scoring is one JSON line of ``--out`` (the last line is the run's summary); a table is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def check_split(train_subjects, heldout_subjects) -> None:
    """Refuse a held-out set sharing a subject with the training set, and any protocol subject in either.

    Raises:
        scenarios.protocol.pools.SubjectPoolError: naming the subjects.
    """
    from scenarios.protocol.pools import SubjectPoolError, id_ranges, refuse_protocol_subjects

    train, heldout = {int(s) for s in train_subjects}, {int(s) for s in heldout_subjects}
    refuse_protocol_subjects(train, "capacity probe --train")
    refuse_protocol_subjects(heldout, "capacity probe --heldout")
    shared = train & heldout
    if shared:
        raise SubjectPoolError(f"capacity probe: subjects {id_ranges(shared)} are in both --train and --heldout; "
                               "the held-out loss must come from subjects the run never trained on")
    if not train or not heldout:
        raise SubjectPoolError("capacity probe: --train and --heldout must each hold frames of some subject")


def dataset_subjects(roots) -> set[int]:
    """The subjects of the episodes of ``roots`` (from their episode tables; no frame is decoded)."""
    from vla.pretrain import _episode_meta

    return {int(row["subject"]) for root in roots for row in _episode_meta(Path(root))}


def model_config(args):
    """The run's config: the checkpoint's with ``--init-from`` (no size change allowed), else the preset's at
    ``--width`` / ``--expert-width``, frozen encoders."""
    import dataclasses

    from vla.checkpoint import load_config
    from vla.config import get_config

    if args.init_from:
        if args.width or args.expert_width:
            raise SystemExit("capacity_probe: --init-from keeps the checkpoint's size; drop --width/--expert-width")
        return load_config(args.init_from)
    sizes = {k: v for k, v in (("width", args.width), ("expert_width", args.expert_width)) if v}
    return dataclasses.replace(get_config(args.config, **sizes), frozen_encoders=True)


def frames_and_tokens(config, roots, encoders: Path, pretrain_steps: int | None):
    """(store, tokens) of ``roots`` under ``encoders``, pretraining them on these frames first if missing. A root
    not cached yet is cached a batch of frames at a time (``vla.token_stream``: bounded memory, the same files as
    decoding every frame at once); the result is memory-mapped."""
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.pretrain import ENCODERS_FILE, load_encoders, load_frames, pretrain_encoders
    from vla.token_stream import streamed_frames

    if not (encoders / ENCODERS_FILE).is_file():
        if not pretrain_steps:
            raise SystemExit(f"capacity_probe: {encoders} holds no encoders; give --pretrain-steps N to make them")
        pretrain_encoders(config, load_frames(roots, config.horizon, progress=False), encoders,
                          steps=pretrain_steps, progress=False)
    probe = VLAModel(get_config("pi0.5+us", size=config.size, camera_size=config.camera_size,
                                us_size=config.us_size, width=config.width, heads=config.heads))
    load_encoders(probe, encoders)
    store, tokens, _ = streamed_frames(roots, config.horizon, encoders, probe, progress=False)
    return store, tokens


def build_model(config, store, encoders: Path, init_from: str | None, seed: int):
    """A fresh (seeded) or checkpoint-started model with the frozen encoders loaded; its statistics are the
    checkpoint's or the training frames'."""
    import torch

    from vla.checkpoint import STATS, load_model, resolve_checkpoint
    from vla.model import VLAModel
    from vla.pretrain import load_encoders, store_stats

    stats = json.loads((resolve_checkpoint(init_from) / STATS).read_text()) if init_from else store_stats(store)
    torch.manual_seed(seed)
    model = VLAModel(config, stats)
    if init_from:
        model.load_state_dict(load_model(init_from).state_dict())
    load_encoders(model, encoders)
    return model


def score_start(model, batches, train_batches=None, sample: bool = True) -> dict:
    """The row of an untrained start: its held-out score (``online``) and, given training batches, the same on
    training frames (``online_on_training_frames``)."""
    from vla.heldout import heldout_metrics

    c0 = time.process_time()
    row = {"step": 0, "train_loss": float("nan"), "online": heldout_metrics(model, batches, sample)}
    if train_batches is not None:
        row["online_on_training_frames"] = heldout_metrics(model, train_batches, sample)
    row["cpu_s"] = time.process_time() - c0
    return row


def run(args) -> dict:
    """The probe: data, split check, model, training with averages; returns the summary."""
    import torch

    from vla.heldout import fixed_batches, train_with_averages
    from vla.token_cache import CachedFrames
    from vla.train import TrainConfig

    torch.set_num_threads(args.threads)
    t0, c0 = time.perf_counter(), time.process_time()
    check_split(dataset_subjects(args.train), dataset_subjects(args.heldout))  # before any encoder sees a frame
    config = model_config(args)
    encoders = Path(args.encoders)
    train_store, train_tokens = frames_and_tokens(config, args.train, encoders, args.pretrain_steps)
    held_store, held_tokens = frames_and_tokens(config, args.heldout, encoders, None)
    if config.ultrasound == "none":
        train_tokens, held_tokens = ({"camera_tokens": t["camera_tokens"]} for t in (train_tokens, held_tokens))
    train_set = CachedFrames(train_store, train_tokens, history_offset=config.history_steps)
    held_set = CachedFrames(held_store, held_tokens, history_offset=config.history_steps)
    picked = np.sort(np.random.default_rng(args.seed).choice(len(held_set), min(args.eval_frames, len(held_set)),
                                                             replace=False))
    batches = fixed_batches(held_set, picked, seed=args.seed + 1, horizon=config.horizon,
                            action_dim=config.action_dim)
    model = build_model(config, train_store, encoders, args.init_from, args.seed)
    train_config = TrainConfig(steps=max(args.steps, 1), batch_size=args.batch_size, lr=args.lr,
                               warmup_steps=args.warmup_steps, decay_steps=args.steps, final_lr_ratio=0.02,
                               seed=args.seed, device="cpu")  # the recipe's schedule (forceu train --encoders)
    prepared_cpu_s = time.process_time() - c0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w") as log:
        write = lambda row: (log.write(json.dumps(row) + "\n"), log.flush())  # noqa: E731
        if args.steps == 0:  # the start's score alone (e.g. the checkpoint a fine-tune starts from)
            train_batches = None
            if args.score_train:  # the same score on training frames: the gap to held-out shows under- or overfit
                some = np.sort(np.random.default_rng(args.seed).choice(len(train_set), min(args.score_train,
                                                                                           len(train_set)), False))
                train_batches = fixed_batches(train_set, some, seed=args.seed + 1, horizon=config.horizon,
                                              action_dim=config.action_dim)
            rows = [score_start(model, batches, train_batches, not args.no_sample)]
            write(rows[0])
        else:
            rows = train_with_averages(model, train_set, train_config, batches, decays=args.decays,
                                       eval_every=args.eval_every, sample=not args.no_sample, log=write)
        summary = {"summary": True, "width": config.width, "expert_width": config.expert_width,
                   "parameters": sum(p.numel() for p in model.parameters() if p.requires_grad),
                   "init_from": args.init_from, "encoders": str(encoders), "steps": args.steps,
                   "batch_size": args.batch_size, "train_frames": len(train_set), "heldout_frames": len(picked),
                   "train_subjects": sorted(int(s) for s in np.unique(train_store.subjects)),
                   "heldout_subjects": sorted(int(s) for s in np.unique(held_store.subjects)),
                   "prepare_cpu_s": prepared_cpu_s, "cpu_s": time.process_time() - c0,
                   "wall_s": time.perf_counter() - t0, "threads": args.threads, "final": rows[-1]}
        log.write(json.dumps(summary) + "\n")
    return summary


def table(rows) -> str:
    """Markdown rows: step, training loss, then each weight set's held-out action loss / chunk error."""
    names = list(dict.fromkeys(k for row in rows for k in row if isinstance(row[k], dict)))
    head = "| step | train loss | " + " | ".join(f"{n}: action / chunk" for n in names) + " |"
    lines = [head, "|" + "---|" * (2 + len(names))]
    for row in rows:
        cells = [f"{row[n]['action']:.4f} / {row[n].get('chunk_mse', float('nan')):.4f}" if n in row else "—"
                 for n in names]
        lines.append(f"| {row['step']} | {row['train_loss']:.4f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train", nargs="+", required=True, help="training datasets (forceu collect folders)")
    p.add_argument("--heldout", nargs="+", required=True, help="held-out datasets, of other subjects")
    p.add_argument("--encoders", required=True, help="frozen encoders folder (made with --pretrain-steps if empty)")
    p.add_argument("--pretrain-steps", type=int, help="pretrain the encoders on the training frames if missing")
    p.add_argument("--init-from", help="start from this checkpoint (its size and statistics), as a DAgger round")
    p.add_argument("--config", default="forceu-vla", help="preset for a fresh run (default forceu-vla)")
    p.add_argument("--width", type=int, help="trunk and encoder token width of a fresh run (preset: 128)")
    p.add_argument("--expert-width", type=int, help="action expert width of a fresh run (preset: 128)")
    p.add_argument("--steps", type=int, default=600, help="optimiser steps (0: only score the start)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--warmup-steps", type=int, default=100)
    p.add_argument("--decays", type=lambda s: [float(v) for v in s.split(",") if v], default=[0.99, 0.999],
                   help="EMA decays scored beside the training weights (default 0.99,0.999; '' for none)")
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--eval-frames", type=int, default=1024, help="held-out frames scored (a seeded subset)")
    p.add_argument("--no-sample", action="store_true", help="skip the sampled-chunk error (halves scoring)")
    p.add_argument("--score-train", type=int, default=0,
                   help="with --steps 0: also score this many training frames (a seeded subset)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="JSON-lines file of the scores")
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the probe and print its table."""
    args = parse(argv)
    summary = run(args)
    rows = [json.loads(line) for line in Path(args.out).read_text().splitlines()][:-1]
    print(table(rows))
    print(json.dumps({k: v for k, v in summary.items() if k != "final"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
