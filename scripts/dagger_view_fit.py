"""Does an observable view estimate close the label-fit gap? The label fit of ``scripts/dagger_label_fit.py`` with
features from the learned perception (issue 32; ``vla/view_features.py``). A diagnostic, not the closed-loop target.

    python scripts/dagger_view_fit.py --data data/demos-pool runs/recipe/round-1 runs/recipe/round-2 \
        data/s32-val data/s32-lf-val --knn-from data/demos-pool runs/recipe/round-1 \
        --test runs/recipe/round-2 data/s32-val data/s32-lf-val --encoders runs/enc-pool runs/m-enc \
        --normalizer checkpoints/forceu-vla+pool-dagger --stride 3 --out out/view-fit

Every ``--stride``-th frame of each episode gets the view features of ``vla.view_features`` (the learned segmenter
on its B-mode frame, in the episode's estimated registration, its history the episode's earlier strided frames);
they are saved per root in ``OUT/features-*.npz`` (a rerun reuses them), with task 5's score history
(``vla.view_features.ScoreHistory``: the survey's score per approach-angle window visited, the visit's length,
the best view's angle), the ``atlas+history`` space (the atlas pose, the history and the best view's position).
Without ``--encoders`` the roots are read without a token cache (their numeric columns only; the fit uses no
tokens), e.g. the survey labeller's demonstrations (``scripts/survey_label_fit.sh``). Then, for each test root's strided
frames, nearest neighbours (of the same task and contact state, among the ``--knn-from`` roots' strided frames:
other episodes, and for the validation roots other subjects) predict the label in six spaces: the probe pose in
the goal frame (privileged), in the atlas frame, in the located frame (the atlas plane moved to the located
target), located + the view score, atlas + every view feature, and atlas + the goal's window angle
(privileged). Ridge regressions (episode folds) tell the goal's position and the label's hold from the atlas
pose, + view features, the located pose. Writes ``OUT/summary.md``.
"""

from __future__ import annotations

import argparse
import io
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "scripts"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import dagger_label_fit as base  # noqa: E402  (the label fit's loading, annotation and sampling)

US_COLUMN = "observation.images.ultrasound"


def _bmode(png: bytes) -> np.ndarray:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(png)))
    return image[..., 0] if image.ndim == 3 else image  # stored as three identical channels


def root_features(root: str, store, info: dict, stride: int, limit_episodes: int | None = None) -> dict:
    """View features and located poses of every ``stride``-th frame of a root (NaN elsewhere), episode by
    episode in frame order; ``limit_episodes``: only the first episodes (a timing sample)."""
    import pyarrow.parquet as pq

    from controllers.perception.registration import estimated_registration
    from controllers.perception.segmenter import ImageQuality, Segmenter
    from twin.spec import CONTACT_FORCE_N
    from twin.views.planes import atlas_plane
    from vla.label_fit import probe_poses, torso_in_base
    from vla.view_features import HISTORY_FEATURES, VIEW_FEATURES, episode_features

    episodes = base.episode_table(Path(root))
    ep = np.asarray(store.episode)
    first = {int(e): int(np.flatnonzero(ep == e)[0]) for e in np.unique(ep)}
    frame = np.arange(len(ep)) - np.array([first[int(e)] for e in ep])
    wanted = frame % stride == 0
    if limit_episodes is not None:
        wanted &= ep < limit_episodes
    images: dict[int, bytes] = {}
    for path in sorted((Path(root) / "data").glob("*/*.parquet")):
        for batch in pq.ParquetFile(path).iter_batches(batch_size=512, columns=[US_COLUMN, "episode_index",
                                                                               "frame_index"]):
            e, f = batch.column("episode_index").to_numpy(), batch.column("frame_index").to_numpy()
            for j in np.flatnonzero(f % stride == 0):
                row = first[int(e[j])] + int(f[j])
                if wanted[row]:
                    value = batch.column(US_COLUMN)[j].as_py()
                    images[row] = value["bytes"] if isinstance(value, dict) else value
    segmenter = Segmenter()
    quality = ImageQuality(segmenter)
    T_probe = probe_poses(np.asarray(store.state))
    features = np.full((len(ep), len(VIEW_FEATURES)), np.nan)
    located = np.full((len(ep), 6), np.nan)
    history = np.full((len(ep), len(HISTORY_FEATURES)), np.nan)
    for e in sorted(first):
        rows = np.flatnonzero(ep == e)
        if not wanted[rows].any():
            continue
        meta = episodes[e]
        task = int(meta["task_id"])
        T_atlas = atlas_plane(task, meta["body_type"]).T_torso_probe
        T_est = estimated_registration(torso_in_base(meta["lying_position"]), int(meta["seed"]), T_atlas[:3, 3])
        bmodes = [_bmode(images[r]) if r in images else None for r in rows]
        features[rows], located[rows], history[rows] = episode_features(
            segmenter.segment, quality, bmodes, T_probe[rows], info["push"][rows] >= CONTACT_FORCE_N, task, T_atlas,
            T_est, history=True)
    return {"features": features, "located": located, "history": history}


def cached_features(out: Path, root: str, store, info: dict, stride: int, limit: int | None) -> dict:
    """:func:`root_features`, saved in ``out`` and reused when the root's frame count and stride match."""
    name = re.sub(r"[^A-Za-z0-9]+", "-", root).strip("-")
    path = out / f"features-{name}-s{stride}{'' if limit is None else f'-e{limit}'}.npz"
    if path.is_file():
        saved = dict(np.load(path))
        if len(saved["features"]) == len(store.episode) and "history" in saved:
            return saved
    c0 = time.process_time()
    result = root_features(root, store, info, stride, limit)
    np.savez(path, **result)
    done = int(np.isfinite(result["features"][:, 0]).sum())
    print(f"features of {root}: {done} frames, {time.process_time() - c0:.0f} CPU-s", flush=True)
    return result


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="dataset roots (every --knn-from and --test root)")
    p.add_argument("--knn-from", nargs="+", required=True, help="roots whose frames are the neighbours")
    p.add_argument("--test", nargs="+", required=True, help="roots whose frames are predicted")
    p.add_argument("--encoders", nargs="*", default=[],
                   help="encoders folders holding the roots' token caches (none: read the roots without tokens)")
    p.add_argument("--normalizer", required=True, help="checkpoint whose action normaliser scales the labels")
    p.add_argument("--stride", type=int, default=3, help="every STRIDE-th frame of an episode is featured")
    p.add_argument("--limit-episodes", type=int, help="only each root's first episodes (a timing sample)")
    p.add_argument("--per-cell", type=int, default=150, help="test frames per (state bin, task group) and root")
    p.add_argument("--k", type=int, default=8)
    p.add_argument("--probe-frames", type=int, default=3000, help="training frames per task of the ridge probes")
    p.add_argument("--atlas", default=str(base.ATLAS_JSON))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if args.stride < 1 or args.per_cell < 1 or args.k < 1:
        p.error("--stride, --per-cell and --k must be >= 1")
    missing = sorted(set(args.knn_from + args.test) - set(args.data))
    if missing or set(args.knn_from) & set(args.test):
        p.error(f"--knn-from and --test must be disjoint --data roots; not in --data: {missing}")
    return args


def main(argv=None) -> int:
    """Load, feature, fit, write the tables."""
    import torch

    from vla.checkpoint import load_model
    from vla.view_fit import featured, fit_tables

    args = parse(argv)
    torch.set_num_threads(1)
    c0 = time.process_time()
    model = load_model(args.normalizer)
    targets = base.teacher_targets(Path(args.atlas))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    roots = {}
    for root in args.data:
        store, info = load_root(root, args.encoders, model.config.horizon, targets)
        info.update(cached_features(out, root, store, info, args.stride, args.limit_episodes))
        info["labels"] = _labels(model.normalizer, store)
        info["window"] = window_angles(root, info, targets)
        roots[root] = info
    picks = {r: base.sample_cells({**roots[r], "whole": featured(roots[r])}, args.per_cell, args.seed)
             for r in args.test}
    text = fit_tables(roots, args.knn_from, picks, args.k, args.probe_frames, args.seed)
    header = (f"`python scripts/dagger_view_fit.py {' '.join(sys.argv[1:] if argv is None else argv)}`\n\n")
    (out / "summary.md").write_text(header + text)
    print(text)
    print(f"cpu {time.process_time() - c0:.0f} s")
    return 0


class NumericStore:
    """A root's numeric columns as the fit reads them (``state``, ``force``, ``actions`` (n, H, 6),
    ``action_is_pad``, ``stage``, ``episode``): ``vla.pretrain.FrameStore`` without images or tokens."""

    def __init__(self, root: str, horizon: int):
        from vla.lerobot_loader import LeRobotFrames

        frames = LeRobotFrames(Path(root), horizon=horizon, image_cache_mb=0)
        self.state, self.force, self.stage = frames.state, frames.force, frames.stage
        end = np.asarray(frames._frame_end)
        self.episode = np.searchsorted(np.unique(end), end)
        steps = np.arange(len(end))[:, None] + np.arange(horizon)[None, :]
        self.action_is_pad = steps >= end[:, None]
        self.actions = np.where(self.action_is_pad[..., None], 0.0,
                                frames.actions[np.minimum(steps, len(end) - 1)]).astype(np.float32)


def load_root(root: str, encoders: list[str], horizon: int, targets) -> tuple:
    """(store, annotations) of a root: from its token cache under ``encoders`` (``dagger_label_fit.load_root``),
    or, with none given, from its numeric columns (:class:`NumericStore`)."""
    if encoders:
        store, _tokens, info = base.load_root(root, encoders, horizon, targets)
        return store, info
    from vla.label_fit import SLIDE_MM, lateral_follow

    store = NumericStore(root, horizon)
    info = base.annotate(store, base.episode_table(Path(root)), targets)
    info["whole"] = ~store.action_is_pad.any(1)
    info["holds"] = lateral_follow(store.actions, store.actions, ~store.action_is_pad)["label_mm"] < SLIDE_MM
    return store, info


def window_angles(root: str, info: dict, targets) -> np.ndarray:
    """Per frame the rotation [deg] about the atlas plane's normal (the probe's y axis) of its episode's goal
    from the atlas plane: task 5's approach angle about the kidney's axis, the acoustic window the twin chose
    (``twin.views.planes._kidney_candidates``). Privileged: the diagnosis's "what the label is a function of"."""
    from twin.spec import pose_log
    from twin.views.planes import atlas_plane

    out = np.zeros(len(info["episode"]))
    for e, meta in enumerate(base.episode_table(Path(root))):
        task = int(meta["task_id"])
        T_atlas = atlas_plane(task, meta["body_type"]).T_torso_probe
        T_goal = base._target(targets, int(meta["subject"]), meta["body_type"], task)
        out[info["episode"] == e] = np.degrees(pose_log(np.linalg.inv(T_atlas) @ T_goal)[4])
    return out


def _labels(normalizer, store) -> np.ndarray:
    """(n, H, 6) normalised label chunks of every frame of a store."""
    import torch

    parts = []
    for a in range(0, len(store.episode), 4096):
        actions = torch.from_numpy(np.asarray(store.actions[a:a + 4096])).float()
        force = torch.from_numpy(np.asarray(store.force[a:a + 4096])).float()
        parts.append(normalizer.normalize_actions(actions, force).numpy())
    return np.concatenate(parts)


if __name__ == "__main__":
    sys.exit(main())
