"""Continue a view-input checkpoint on new roots: the fine-tune of a DAgger round from the view-input candidate
(issue 32; docs/vla.md, "A DAgger round from the view-input candidate").

    python scripts/view_input_dagger_train.py --data ROOT ... --encoders runs/s32-enc --views runs/vid-views \
        --init-from runs/view-input-ft/checkpoints/00000800 --out runs/vid-ft --steps 1000 --batch-size 64 \
        --warmup-steps 100 --ema-decay 0.99 --data-shares W,... --lr-scale view_proj=10 --threads 1

``scripts/view_input_train.py``'s run (the roots' cached tokens and stored view numbers, the recipe's schedule:
cosine to 2 % at the last step, the batches and noise a function of the seed and step only), with two differences:
``--init-from`` is a checkpoint that has the view input already, so every weight is loaded (the projection
included) and every normalisation statistic is the checkpoint's, ``view`` too (the weights were learned with those
z-scorings; the aggregate's own view statistics are written into the summary beside them); and ``--lr-scale``
(``forceu train --lr-scale``, ``TrainConfig.lr_scales``) can train the view projection at a multiple of the lr.
``--resume`` continues the run exactly. Writes ``OUT/run.json`` and ``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _view_input_train():
    """scripts/view_input_train.py of this tree (its view_dataset)."""
    spec = importlib.util.spec_from_file_location("view_input_train", Path(__file__).with_name("view_input_train.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="dataset roots (token caches under --encoders)")
    p.add_argument("--encoders", required=True)
    p.add_argument("--views", required=True, help="folder of the roots' view numbers (scripts/view_input_data.py)")
    p.add_argument("--init-from", required=True, help="a checkpoint with the view input")
    p.add_argument("--out", required=True)
    p.add_argument("--steps", type=int, default=1000)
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


def projection_size(model) -> dict:
    """Mean |w| per input of the view projection and of the action input projection (the comparison of
    docs/results/view-input)."""
    view = model.view_proj.weight.detach().abs().mean(dim=0)
    action = model.action_in_proj.weight.detach().abs().mean(dim=0)
    return {"view_proj": [round(float(x), 5) for x in view], "action_in_proj": [round(float(x), 5) for x in action]}


def main(argv=None) -> int:
    """Train; returns 0."""
    import torch

    from scenarios.commands.train import _shares, lr_scales, shares_record
    from scenarios.commands.train_recipe import learner_stats
    from vla.checkpoint import load_config, load_model
    from vla.pretrain import load_encoders
    from vla.train import TrainConfig, train

    args = parse(argv)
    torch.set_num_threads(args.threads)
    base = load_config(args.init_from)
    if not base.view_input:
        raise SystemExit(f"view_input_dagger_train: {args.init_from} has no view input (scripts/view_input_train.py)")
    config = dataclasses.replace(base, frozen_encoders=True)
    dataset, sizes, view = _view_input_train().view_dataset(args, config.horizon)
    stats = learner_stats(args.init_from)
    shares = _shares(args.data_shares) if args.data_shares else None
    scales = lr_scales(args.lr_scale)

    def prepare(model):
        model.load_state_dict(load_model(args.init_from).state_dict())  # strict: the projection included
        load_encoders(model, Path(args.encoders))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = {"data": args.data, "encoders": args.encoders, "views": args.views, "init_from": args.init_from,
           "data_shares": list(shares) if shares else None, "lr_scales": scales, "seed": args.seed,
           "stride": args.stride}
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
               "view_stats_used": stats.get("view"), "view_stats_of_the_aggregate": view,
               "projections": {"start": projection_size(load_model(args.init_from)),
                               "end": projection_size(load_model(result.checkpoint))},
               "cpu_s": time.process_time() - c0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
