"""A relabelled dataset root's token cache from the old root's, without encoding again (issue 32).

A DAgger root re-collected with another labeller (``dagger:CKPT?labeller=expert-survey&hold_at=acceptable``) holds
the same learner states as the old root (the labeller does not act) and other actions. Its frames' tokens are the
old root's, so its cache folder (``vla.token_cache.cache_folder``: named by the root's manifest) is written by
hard-linking every file of the old root's folder but the action chunks, which are computed from the new root.
Refused unless the two roots hold the same frames: every image's PNG bytes, the state, force and stage columns,
the episodes' subjects, tasks and lying positions, and the cache's small columns (goal poses, prompts) equal. The
chunking is checked too: the old root's actions chunked here equal its cached ``actions.npy`` bit for bit.

    python scripts/survey_relabel_cache.py data/lf-survey-train data/s32h-lf-survey-train --encoders runs/s32-enc

``--mask OUT``: for demonstrations, whose trajectories the new labeller changes on some episodes only (it acts).
OLD and NEW are the same plan collected by the old and the new labeller; the episodes whose frames differ are
listed (their subjects: collect them again with the new labeller into a root of their own), and OUT is OLD with
those episodes taken out of the loss: a root of OLD's files (hard links) with its own manifest, whose cache is OLD's
(hard links) with ``action_is_pad`` set on every frame of those episodes, so no chunk of theirs counts in the
training loss (``vla.model``: the flow-matching loss is a mean over the chunks' unpadded steps). A batch still
draws them: ``kept_frames`` says how many count.

    python scripts/survey_relabel_cache.py data/survey-train data/s32h-survey-train --encoders runs/s32-enc \
        --mask data/s32h-mask-survey-train
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from pathlib import Path

import numpy as np

IMAGE_COLUMNS = ("observation.images.wrist", "observation.images.side", "observation.images.ultrasound")
RELABELLED = ("actions", "action_is_pad")  # the cache files a relabelling changes; every other one is linked


def chunks(actions: np.ndarray, frame_end: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's action chunk and its padding, as ``vla.lerobot_loader.LeRobotFrames.__getitem__`` builds them:
    the next ``horizon`` actions of the frame's episode, zeros past its end."""
    steps = np.arange(len(actions))[:, None] + np.arange(horizon)[None, :]
    is_pad = steps >= np.asarray(frame_end)[:, None]
    out = np.zeros((len(actions), horizon, actions.shape[1]), np.float32)
    out[~is_pad] = actions[np.minimum(steps, len(actions) - 1)][~is_pad]
    return out, is_pad


def _images(root: Path, column: str) -> list[bytes]:
    import pyarrow.parquet as pq

    out: list[bytes] = []
    for f in sorted(glob.glob(f"{root}/data/chunk-*/file-*.parquet")):
        table = pq.read_table(f, columns=[column, "index"])
        order = np.argsort(table.column("index").to_numpy(), kind="stable")
        out += [table.column(column)[int(i)].as_py()["bytes"] for i in order]
    return out


def same_frames(old: Path, new: Path, horizon: int) -> list[str]:
    """What differs between the two roots' frames (empty when every image, state, force, stage and episode is the
    same); the actions may differ."""
    from vla.lerobot_loader import LeRobotFrames
    from vla.token_stream import _small_columns

    a, b = LeRobotFrames(old, horizon=horizon), LeRobotFrames(new, horizon=horizon)
    if len(a) != len(b):
        return [f"frames: {len(a)} against {len(b)}"]
    diff = [name for name in ("state", "force", "stage", "_frame_end", "task_index")
            if not np.array_equal(getattr(a, name), getattr(b, name))]
    sa, sb = _small_columns(a, old), _small_columns(b, new)
    diff += [f"cache column {k}" for k in sa if not np.array_equal(sa[k], sb[k])]
    if [a.tasks[int(t)] for t in a.task_index] != [b.tasks[int(t)] for t in b.task_index]:
        diff.append("prompts")
    for column in IMAGE_COLUMNS:
        if _images(old, column) != _images(new, column):
            diff.append(column)
    return diff


def relabel_cache(old: Path, new: Path, encoders: Path, horizon: int) -> Path:
    """Write the new root's cache folder from the old root's (module docstring); returns it."""
    from vla.lerobot_loader import LeRobotFrames
    from vla.token_cache import cache_folder, load_frame_cache, publish_cache

    src, dst = cache_folder(encoders, old, horizon), cache_folder(encoders, new, horizon)
    if load_frame_cache(dst) is not None:
        return dst
    if load_frame_cache(src) is None:
        raise SystemExit(f"survey_relabel_cache: {old} has no cache under {encoders} ({src.name})")
    diff = same_frames(old, new, horizon)
    if diff:
        raise SystemExit(f"survey_relabel_cache: {old} and {new} do not hold the same frames: {', '.join(diff)}")
    a, b = LeRobotFrames(old, horizon=horizon), LeRobotFrames(new, horizon=horizon)
    old_chunks, old_pad = chunks(a.actions, a._frame_end, horizon)
    if not (np.array_equal(old_chunks, np.load(src / "actions.npy")) and
            np.array_equal(old_pad, np.load(src / "action_is_pad.npy"))):
        raise SystemExit(f"survey_relabel_cache: the chunking here does not reproduce {src}/actions.npy")
    new_chunks, new_pad = chunks(b.actions, b._frame_end, horizon)
    tmp = dst.with_name(f"{dst.name}.tmp{os.getpid()}")
    tmp.mkdir()
    for f in sorted(src.iterdir()):
        if f.stem not in RELABELLED and f.name != "prompts.json":
            os.link(f, tmp / f.name)
    np.save(tmp / "actions.npy", new_chunks)
    np.save(tmp / "action_is_pad.npy", new_pad)
    (tmp / "prompts.json").write_bytes((src / "prompts.json").read_bytes())  # last: the folder is complete
    publish_cache(tmp, dst)
    changed = int(np.any(new_chunks != old_chunks, axis=(1, 2)).sum())
    print(json.dumps({"old": str(old), "new": str(new), "cache": str(dst), "from": src.name, "frames": len(b),
                      "chunks_changed": changed, "actions_changed": int(np.any(a.actions != b.actions, axis=1).sum())}))
    return dst


def changed_episodes(old: Path, new: Path, horizon: int) -> list[int]:
    """The episodes of OLD whose frames (length, state, force) differ from NEW's same episode (the same plan)."""
    from vla.lerobot_loader import LeRobotFrames
    from vla.token_stream import _episode_meta

    a, b = LeRobotFrames(old, horizon=horizon), LeRobotFrames(new, horizon=horizon)
    ma, mb = _episode_meta(old), _episode_meta(new)
    if len(ma) != len(mb) or any(ma[e]["subject"] != mb[e]["subject"] or ma[e]["task_id"] != mb[e]["task_id"]
                                 for e in range(len(ma))):
        raise SystemExit(f"survey_relabel_cache: {old} and {new} are not the same plan (episodes, subjects, tasks)")
    out = []
    for e, (sa, sb) in enumerate(zip(_spans(a._frame_end), _spans(b._frame_end))):
        if sa[1] - sa[0] != sb[1] - sb[0] or not (np.array_equal(a.state[slice(*sa)], b.state[slice(*sb)])
                                                  and np.array_equal(a.force[slice(*sa)], b.force[slice(*sb)])):
            out.append(e)
    return out


def _spans(frame_end: np.ndarray) -> list[tuple[int, int]]:
    ends = np.unique(frame_end)
    return list(zip(np.concatenate([[0], ends[:-1]]).tolist(), ends.tolist()))


def mask_root(old: Path, new: Path, out: Path, encoders: Path, horizon: int) -> dict:
    """OLD with the episodes that NEW changes out of the loss (module docstring); returns what was masked."""
    import shutil

    from vla.token_cache import cache_folder, load_frame_cache, publish_cache
    from vla.token_stream import _episode_meta

    src = cache_folder(encoders, old, horizon)
    if load_frame_cache(src) is None:
        raise SystemExit(f"survey_relabel_cache: {old} has no cache under {encoders} ({src.name})")
    changed = changed_episodes(old, new, horizon)
    subjects = [int(_episode_meta(old)[e]["subject"]) for e in changed]
    if not out.exists():
        shutil.copytree(old / "meta", out / "meta")
        for f in sorted(old.glob("data/chunk-*/*.parquet")):
            (out / f.relative_to(old)).parent.mkdir(parents=True, exist_ok=True)
            os.link(f, out / f.relative_to(old))
        manifest = json.loads((out / "meta/forceu_manifest.json").read_text())
        manifest["masked"] = {"root": str(old), "episodes": changed, "subjects": subjects, "changed_by": str(new),
                              "why": "out of the loss in this root's token cache (scripts/survey_relabel_cache.py)"}
        (out / "meta/forceu_manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    dst = cache_folder(encoders, out, horizon)
    episode = np.load(src / "episode.npy")
    pad = np.load(src / "action_is_pad.npy") | np.isin(episode, changed)[:, None]
    if load_frame_cache(dst) is None:
        tmp = dst.with_name(f"{dst.name}.tmp{os.getpid()}")
        tmp.mkdir()
        for f in sorted(src.iterdir()):
            if f.name not in ("action_is_pad.npy", "prompts.json"):
                os.link(f, tmp / f.name)
        np.save(tmp / "action_is_pad.npy", pad)
        (tmp / "prompts.json").write_bytes((src / "prompts.json").read_bytes())
        publish_cache(tmp, dst)
    report = {"old": str(old), "new": str(new), "masked_root": str(out), "cache": dst.name, "episodes": changed,
              "subjects": subjects, "frames": int(len(episode)), "kept_frames": int((~pad.all(axis=1)).sum())}
    print(json.dumps(report))
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path, help="the root whose cache exists")
    parser.add_argument("new", type=Path, help="the same learner episodes, relabelled")
    parser.add_argument("--encoders", type=Path, required=True, help="the encoders folder holding the caches")
    parser.add_argument("--horizon", type=int, default=10, help="the chunk horizon (the model's config)")
    parser.add_argument("--mask", type=Path, default=None, metavar="OUT",
                        help="demonstrations: OLD with the episodes NEW changes out of the loss, written as OUT")
    args = parser.parse_args(argv)
    if args.mask is not None:
        mask_root(args.old, args.new, args.mask, args.encoders, args.horizon)
    else:
        relabel_cache(args.old, args.new, args.encoders, args.horizon)
    return 0


if __name__ == "__main__":
    sys.exit(main())
