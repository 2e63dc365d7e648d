"""The view input of data roots (issue 32; ``vla.view_input``, ``vla.view_input_data``): computed once per root
from its token cache and stored in ``--out`` beside the other roots' (``view-<cache digest>-s<stride>.npy``).

    python scripts/view_input_data.py data/s32-markov-t14 data/s32h-lf-survey-train ... \
        --encoders runs/s32-enc --out runs/view-input-enc

Each root's frames are read from its token cache under ``--encoders`` (memory-mapped: the decoded B-mode, state and
force), its episodes' task, body type, lying position and seed from its episodes table; the shipped segmenter runs
on every ``--stride``-th frame of an episode (the policy's chunk requests at ``replan_steps`` = 2). A root already
stored is skipped. The AVX2 kernels of the selection records are pinned (``twin.cpu_kernels``), as the closed loop
runs under them. Prints per root its frames, featured frames and CPU seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from twin.cpu_kernels import ask_avx2  # noqa: E402  (standard library only: before numpy and torch)

ask_avx2()


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("roots", nargs="+", help="dataset roots whose token caches are under --encoders")
    p.add_argument("--encoders", required=True, help="the encoders folder holding the roots' token caches")
    p.add_argument("--out", required=True, help="folder of the stored view numbers")
    p.add_argument("--stride", type=int, default=2, help="frames between two chunk requests (replan_steps)")
    p.add_argument("--horizon", type=int, default=10, help="the token caches' chunk horizon")
    args = p.parse_args(argv)
    if args.stride < 1:
        p.error("--stride must be >= 1")
    return args


def main(argv=None) -> int:
    """Compute and store each root's view numbers; returns 0."""
    import torch

    from scenarios.dataset.describe import episode_rows
    from vla.token_cache import cache_folder, load_frame_cache
    from vla.view_input import shipped_perception
    from vla.view_input_data import root_view_inputs, save_view_inputs, view_cache_path

    args = parse(argv)
    torch.set_num_threads(1)
    perception = shipped_perception()
    for root in args.roots:
        path = view_cache_path(args.out, root, args.horizon, args.stride)
        if path.is_file():
            print(f"{root}: stored already ({path.name})", flush=True)
            continue
        cached = load_frame_cache(cache_folder(args.encoders, root, args.horizon))
        if cached is None:
            raise SystemExit(f"view_input_data: {root} has no token cache under {args.encoders} (forceu train "
                             "--prepare-only makes it)")
        store = cached[0]
        episodes = episode_rows(Path(root), json.loads((Path(root) / "meta" / "info.json").read_text()))
        c0 = time.process_time()
        values = root_view_inputs(store, episodes, args.stride, perception)
        save_view_inputs(path, values)
        located = float(values[:, 2].mean()) if len(values) else 0.0
        print(f"{root}: {len(values)} frames ({-(-len(values) // args.stride)} or so featured), located on "
              f"{located:.0%}, {time.process_time() - c0:.0f} CPU-s -> {path.name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
