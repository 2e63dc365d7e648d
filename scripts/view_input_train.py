"""Fine-tune a checkpoint with the view input switched on (issue 32; ``VLAConfig.view_input``, docs/vla.md).

    python scripts/view_input_train.py --data ROOT ... --encoders runs/s32-enc --views runs/view-input-enc \
        --init-from checkpoints/forceu-vla+pool-dagger --out runs/view-input-ft --steps 800 --batch-size 64 \
        --warmup-steps 100 --ema-decay 0.99 --data-shares W,... --threads 1

What ``forceu train --encoders --init-from`` does (the cached tokens of the roots, the recipe's schedule: cosine to
2 % at the last step; the starting checkpoint's normalisation statistics; the batches and noise a function of the
seed and step only), with three differences: the model is the checkpoint's config with ``view_input=True``; every
item carries its ``view`` numbers, stored per root by ``scripts/view_input_data.py`` in ``--views``; the statistics
gain ``view``, the mean and standard deviation of those numbers over the frames in the loss (a frame whose whole
chunk is padded counts for nothing). The starting weights are the checkpoint's, the new projection's at zero
(``VLAModel.view_proj``), so step 0 is the checkpoint's model (tests/vla/test_vla_view_input.py). An
``--init-from`` that has the view input already is continued (a DAgger round from it,
scripts/view_input_dagger.sh train): every weight loaded, the projection included, and every statistic its own,
``view`` too (the aggregate's are written into the summary beside them). ``--lr-scale`` (``forceu train
--lr-scale``, ``TrainConfig.lr_scales``) trains the parameters a prefix names at a multiple of the lr, e.g. the view
projection. ``--resume`` continues the run exactly (``vla.train``). Writes ``OUT/run.json`` and ``OUT/summary.json``.

``--config NAME`` instead of ``--init-from`` trains from scratch (issue 32's final fit, scripts/final_fit.sh view):
fresh weights of the preset with ``view_input=True`` (seeded as ``forceu train --config`` seeds them; the view
projection, built last, at zero, so every other weight is the plain preset's), every statistic computed over the
aggregate as ``forceu train --encoders`` computes it (``vla.pretrain.store_stats``) and ``view`` beside it; only
the frozen encoders are loaded. Exactly one of ``--config`` and ``--init-from`` is given; a ``--resume`` must name
the start its run was begun with (``OUT/run.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="dataset roots (token caches under --encoders)")
    p.add_argument("--encoders", required=True)
    p.add_argument("--views", required=True, help="folder of the roots' view numbers (scripts/view_input_data.py)")
    start = p.add_mutually_exclusive_group(required=True)
    start.add_argument("--init-from",
                       help="the checkpoint to start from (without the view input; with it: continued, every weight "
                            "and statistic its own)")
    start.add_argument("--config", metavar="NAME",
                       help="train this preset from scratch with the view input (statistics from the aggregate)")
    p.add_argument("--out", required=True)
    p.add_argument("--steps", type=int, default=800)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--warmup-steps", type=int, default=100)
    p.add_argument("--ema-decay", type=float, default=None)
    p.add_argument("--data-shares", default=None, help="one weight per --data root (vla.sampling)")
    p.add_argument("--lr-scale", action="append", default=[], metavar="PREFIX=FACTOR",
                   help="forceu train --lr-scale (e.g. view_proj=10)")
    p.add_argument("--save-every", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stride", type=int, default=2, help="the view numbers' chunk-request spacing")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--resume", action="store_true")
    return p.parse_args(argv)


def view_dataset(args, horizon: int):
    """(dataset with view numbers, frames per root, the view statistics) of the roots."""
    import numpy as np

    from vla.token_cache import CachedFrames, cached_frames

    def absent(root):
        raise SystemExit(f"view_input_train: {root} has no token cache under {args.encoders} (forceu train "
                         "--prepare-only makes it)")

    from vla.view_input import view_stats
    from vla.view_input_data import WithView, load_view_inputs, view_cache_path

    store, tokens, folders = cached_frames(args.data, horizon, args.encoders, encode=absent, decode=absent)
    sizes = [int(np.load(f / "episode.npy", mmap_mode="r").shape[0]) for f in folders]
    views = [load_view_inputs(view_cache_path(args.views, root, horizon, args.stride), n)
             for root, n in zip(args.data, sizes)]
    counted = ~np.asarray(store.action_is_pad).all(axis=1)
    stats = view_stats(np.concatenate([np.asarray(v) for v in views]), counted)
    return WithView(CachedFrames(store, tokens), views), sizes, stats


def projection_size(model) -> dict:
    """Mean |w| per input of the view projection and of the action input projection (the comparison of
    docs/results/view-input)."""
    view = model.view_proj.weight.detach().abs().mean(dim=0)
    action = model.action_in_proj.weight.detach().abs().mean(dim=0)
    return {"view_proj": [round(float(x), 5) for x in view], "action_in_proj": [round(float(x), 5) for x in action]}


def view_config(base):
    """``base`` with the view input on and the encoders frozen (their tokens come from the cache): the model
    either start trains."""
    return dataclasses.replace(base, view_input=True, frozen_encoders=True)


def starting_point(args):
    """(model config, continued, normalisation statistics, prepare_model, dataset, frames per root, the aggregate's
    view statistics) of the run's start: a checkpoint (``--init-from``; continued when it has the view input) or a
    preset from scratch (``--config``)."""
    from scenarios.commands.train_recipe import learner_stats
    from vla.checkpoint import load_config, load_model
    from vla.pretrain import load_encoders, store_stats

    if args.config is not None:
        from vla.config import get_config

        try:
            config = view_config(get_config(args.config))
        except (KeyError, ValueError) as exc:  # an unknown preset (UnknownNameError) or an inconsistent config
            raise SystemExit(f"view_input_train: --config {args.config}: {exc}") from exc
        dataset, sizes, view = view_dataset(args, config.horizon)
        stats = {**store_stats(dataset.dataset.store), "view": view}  # forceu train --encoders' own, and view
        return config, False, stats, lambda model: load_encoders(model, Path(args.encoders)), dataset, sizes, view
    base = load_config(args.init_from)
    continued = base.view_input  # a view-input checkpoint continued (a DAgger round from it)
    config = view_config(base)
    dataset, sizes, view = view_dataset(args, config.horizon)
    # continued: the checkpoint's own statistics, view too (its weights were learned with those z-scorings)
    stats = learner_stats(args.init_from) if continued else {**learner_stats(args.init_from), "view": view}

    def prepare(model):
        previous = load_model(args.init_from)
        if continued:
            model.load_state_dict(previous.state_dict())  # strict: the projection included
        else:
            missing, unexpected = model.load_state_dict(previous.state_dict(), strict=False)
            if unexpected or set(missing) != {"view_proj.weight", "view_proj.bias"}:
                raise SystemExit(f"view_input_train: {args.init_from}'s weights do not fit (missing {missing}, "
                                 f"unexpected {unexpected})")
        load_encoders(model, Path(args.encoders))

    return config, continued, stats, prepare, dataset, sizes, view


def check_resume(args, out: Path) -> None:
    """Refuse a ``--resume`` whose start (``--init-from`` or ``--config``) is not the one its run was begun with."""
    stored = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else None
    if args.resume and stored is not None:
        begun = {"init_from": stored.get("init_from"), "config": stored.get("config")}
        if begun != {"init_from": args.init_from, "config": args.config}:
            start = f"--config {begun['config']}" if begun["config"] else f"--init-from {begun['init_from']}"
            raise SystemExit(f"view_input_train: the run in {out} was begun with {start}: resume with that")


def main(argv=None) -> int:
    """Train; returns 0."""
    import torch

    from scenarios.commands.train import _shares, lr_scales, shares_record
    from vla.checkpoint import load_model
    from vla.train import TrainConfig, train

    args = parse(argv)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    check_resume(args, out)
    config, continued, stats, prepare, dataset, sizes, view = starting_point(args)
    shares = _shares(args.data_shares) if args.data_shares else None
    scales = lr_scales(args.lr_scale)
    out.mkdir(parents=True, exist_ok=True)
    run = {"data": args.data, "encoders": args.encoders, "views": args.views, "init_from": args.init_from,
           "data_shares": list(shares) if shares else None, "lr_scales": scales, "seed": args.seed,
           "stride": args.stride}
    if args.config is not None:  # from scratch (an --init-from run's record keeps its keys)
        run["config"] = args.config
    (out / "run.json").write_text(json.dumps(run, indent=1))
    tc = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, warmup_steps=args.warmup_steps,
                     decay_steps=args.steps, final_lr_ratio=0.02, seed=args.seed, save_every=args.save_every,
                     ema_decay=args.ema_decay, data_shares=shares, lr_scales=scales)
    c0 = time.process_time()
    result = train(None if args.resume else config, tc, dataset, out, resume=args.resume, stats=stats,
                   progress=False, prepare_model=prepare, source_sizes=sizes)
    summary = {"step": result.step, "loss": result.loss, "checkpoint": str(result.checkpoint),
               "seconds_per_step": result.seconds_per_step, "frames": len(dataset), "data": args.data,
               "data_shares": shares_record(list(shares) if shares else None, sizes), "lr_scales": scales,
               "view_stats": stats.get("view"), "view_stats_of_the_aggregate": view,
               "projections": {"start": projection_size(load_model(args.init_from)) if continued else None,
                               "end": projection_size(load_model(result.checkpoint))},
               "cpu_s": time.process_time() - c0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))
    return 0

if __name__ == "__main__":
    sys.exit(main())
