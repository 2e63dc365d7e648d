"""The token cache of a dataset root written in bounded chunks: decode, encode and append a batch at a time.

``vla.token_cache.save_frame_cache`` writes a cache from a :class:`vla.pretrain.FrameStore` holding every decoded
frame, and ``vla.token_cache.cache_tokens`` holds every token, so caching a root takes memory in proportion to its
frames (47,316 frames of ``data/demos-pool``: 15.2 GB at the peak). :func:`stream_frame_cache` writes the very same
files (byte for byte: the same headers, the same frames, the tokens of the same batches of ``batch_size`` frames)
one batch at a time, so its memory is one batch plus the dataset's small numeric columns whatever the size.

An interrupted write resumes: the files grow in ``FOLDER.tmp<pid>``, and after each batch is on disk
``progress.json`` there records how many rows are. A later write of the folder adopts a dead run's leftover whose
progress matches (same frames, batch size and encoders) and goes on from that row; any other leftover is removed
and the write starts over. Only the final rename makes the folder a cache (``prompts.json`` inside it), so a
half-written cache is never read as complete.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from torch import nn

from twin.errors import ForceuError
from vla.pretrain import ENCODERS_FILE, FrameStore, _episode_meta, goal_frame_poses
from vla.token_cache import (_alive, cache_folder, cache_tokens, cached_frames, load_frame_cache, publish_cache,
                             save_frame_cache)

PROGRESS = "progress.json"
STREAMED = ("wrist", "side", "ultrasound", "actions", "action_is_pad")  # written a batch at a time
FORMAT = 1  # of progress.json


class TokenCacheError(ForceuError, ValueError):
    """A dataset root that cannot be cached (no frames); the message names it."""


class _Chunk:
    """The images of one batch of frames, in the shape ``cache_tokens`` reads."""

    def __init__(self, wrist: np.ndarray, side: np.ndarray, ultrasound: np.ndarray):
        self.wrist, self.side, self.ultrasound = wrist, side, ultrasound

    def __len__(self) -> int:
        return len(self.wrist)


class _NpyAppender:
    """One ``.npy`` file of known shape whose rows are written in order (``np.save``'s header, byte for byte)."""

    def __init__(self, path: Path, dtype: np.dtype, shape: tuple[int, ...], resume_rows: int = 0):
        self.path, self.dtype, self.shape = path, np.dtype(dtype), tuple(int(s) for s in shape)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        if resume_rows:
            self.fh = path.open("r+b")
            np.lib.format.read_magic(self.fh)
            if np.lib.format.read_array_header_1_0(self.fh) != (self.shape, False, self.dtype):
                raise ValueError(f"{path}: another shape or dtype than the resumed write expects")
            self.offset = self.fh.tell()
            self.fh.seek(self.offset + resume_rows * self.row_bytes)
            self.fh.truncate()
        else:
            self.fh = path.open("wb")
            np.lib.format.write_array_header_1_0(self.fh, header)
            self.offset = self.fh.tell()

    def append(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.shape[1:]:
            raise ValueError(f"{self.path}: rows of shape {rows.shape[1:]}, the file holds {self.shape[1:]}")
        self.fh.write(rows.tobytes())

    def sync(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.fh.close()


def _small_columns(frames, root: Path) -> dict[str, np.ndarray]:
    """The per-frame columns that are not images or chunks, as ``vla.pretrain.load_frames`` builds them."""
    meta = _episode_meta(root)
    ends = np.unique(frames._frame_end)
    starts = np.concatenate([[0], ends[:-1]])
    goal, episode, subjects = [], [], []
    for e, (a, b) in enumerate(zip(starts, ends)):
        m = meta[e]
        goal.append(goal_frame_poses(frames.state[a:b], int(m["subject"]), int(m["task_id"]), str(m["lying_position"])))
        episode.append(np.full(b - a, e))
        subjects.append(np.full(b - a, int(m["subject"])))
    return {"state": frames.state, "force": frames.force, "stage": frames.stage, "goal_pose": np.concatenate(goal),
            "episode": np.concatenate(episode), "subjects": np.concatenate(subjects)}


def _encoders_key(folder: Path) -> str:
    """The digest of the encoders beside the cache folder: a leftover written with other encoders is not resumed."""
    weights = folder.parent / ENCODERS_FILE
    return hashlib.sha256(weights.read_bytes()).hexdigest()[:16] if weights.is_file() else ""


def _adopt(folder: Path, tmp: Path, want: dict[str, Any]) -> int:
    """Remove dead runs' leftovers of ``folder``, moving the first whose progress matches ``want`` to ``tmp``.

    Returns:
        The rows already written in ``tmp`` (0 when nothing was adopted: ``tmp`` is then empty).
    """
    rows = 0
    leftovers = sorted(folder.parent.glob(folder.name + ".tmp*"), key=lambda p: p != tmp)  # this run's own first
    for stale in leftovers:
        if stale != tmp and _alive(stale.name.rpartition(".tmp")[2]):
            continue  # another run is writing it
        try:
            done = json.loads((stale / PROGRESS).read_text())
        except (OSError, ValueError):
            done = {}
        if not rows and {k: done.get(k) for k in want} == want and _complete(stale, want["frames"], done):
            try:
                if stale != tmp:
                    stale.rename(tmp)  # atomic: of two runs adopting the same leftover, one wins
                rows = int(done["rows"])
                continue
            except OSError:
                pass
        shutil.rmtree(stale, ignore_errors=True)
    if not rows:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    return rows


def _complete(tmp: Path, n: int, done: dict[str, Any]) -> bool:
    """Whether every streamed file in ``tmp`` holds ``n`` rows by its header and the recorded rows on disk."""
    rows = int(done.get("rows", 0))
    names = (*STREAMED, "camera_tokens")
    if rows <= 0 or not all((tmp / f"{name}.npy").is_file() for name in names):
        return False
    for path in tmp.glob("*.npy"):
        with path.open("rb") as fh:
            try:
                np.lib.format.read_magic(fh)
                shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
            except ValueError:
                return False
            offset = fh.tell()
        row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        if not shape or shape[0] != n or path.stat().st_size < offset + rows * row_bytes:
            return False
    return True


def stream_frame_cache(folder: str | Path, root: str | Path, horizon: int, model: nn.Module, batch_size: int = 256,
                       progress: bool = True) -> Path:
    """Write the cache folder of one dataset root a batch of frames at a time (what ``save_frame_cache`` writes).

    Args:
        folder: the cache folder (``vla.token_cache.cache_folder``); returned as is if already complete.
        model: a model with the frozen encoders (``camera_tokens`` / ``us_tokens``, as for ``cache_tokens``).
        batch_size: frames encoded together; the tokens equal ``cache_tokens``'s bit for bit at the same value.

    Raises:
        TokenCacheError: a root without frames.
        vla.lerobot_loader.DatasetFormatError: a root that is not a readable dataset.
    """
    from tqdm.auto import tqdm

    from vla.lerobot_loader import LeRobotFrames

    folder, root = Path(folder), Path(root)
    if load_frame_cache(folder) is not None:
        return folder
    frames = LeRobotFrames(root, horizon=horizon, image_cache_mb=32)  # read in order: a few row groups suffice
    n = len(frames)
    if n == 0:
        raise TokenCacheError(f"{root} holds no frames to cache; collect episodes with `forceu collect` first")
    want = {"format": FORMAT, "frames": n, "horizon": int(horizon), "batch_size": int(batch_size),
            "encoders": _encoders_key(folder)}
    tmp = folder.with_name(f"{folder.name}.tmp{os.getpid()}")
    start = _adopt(folder, tmp, want)
    files: dict[str, _NpyAppender] = {}
    bar = tqdm(total=n, initial=start, desc=f"cache tokens {root.name}", disable=not progress, dynamic_ncols=True)
    try:
        for a in range(start, n, batch_size):
            items = [frames[i] for i in range(a, min(a + batch_size, n))]
            batch = {"wrist": np.stack([it["wrist_image"].numpy() for it in items]),
                     "side": np.stack([it["side_image"].numpy() for it in items]),
                     "ultrasound": np.stack([it["ultrasound"].numpy() for it in items]),
                     "actions": np.stack([it["actions"].numpy() for it in items]),
                     "action_is_pad": np.stack([it["action_is_pad"].numpy() for it in items])}
            tokens = cache_tokens(model, _Chunk(batch["wrist"], batch["side"], batch["ultrasound"]), batch_size,
                                  progress=False)
            batch.update({name: value.numpy() for name, value in tokens.items()})
            for name, rows in batch.items():
                if name not in files:
                    files[name] = _NpyAppender(tmp / f"{name}.npy", rows.dtype, (n, *rows.shape[1:]), start)
                files[name].append(rows)
            for f in files.values():
                f.sync()  # the rows are on disk before the progress says so
            _write_json(tmp / PROGRESS, {**want, "rows": a + len(items)})
            bar.update(len(items))
    finally:
        bar.close()
        for f in files.values():
            f.close()
    return _finish(folder, tmp, frames, root)


def _finish(folder: Path, tmp: Path, frames, root: Path) -> Path:
    """Write the small columns and the prompts, then rename ``tmp`` to the cache folder (as ``save_frame_cache``)."""
    for name, value in _small_columns(frames, root).items():
        np.save(tmp / f"{name}.npy", np.asarray(value))
    (tmp / PROGRESS).unlink()
    (tmp / "prompts.json").write_text(json.dumps([frames.tasks[int(t)] for t in frames.task_index]))
    publish_cache(tmp, folder)
    return folder


def _write_json(path: Path, value: dict) -> None:
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(value))
    os.replace(part, path)


def streamed_frames(roots: Sequence[str | Path], horizon: int, encoders: str | Path, model: nn.Module,
                    decoded: dict[str, FrameStore] | None = None, batch_size: int = 256,
                    progress: bool = True) -> tuple[FrameStore, dict[str, Any], list[Path]]:
    """``vla.token_cache.cached_frames`` with each missing root's cache streamed (:func:`stream_frame_cache`).

    ``decoded``: roots (by ``str(root)``) already decoded in memory (the encoders were just pretrained on them),
    encoded from that store rather than decoded again, and popped from the dict once cached (freeing them).
    Returns (frames, tokens, the folders in order), memory-mapped.
    """
    decoded = {} if decoded is None else decoded
    for root in roots:
        folder = cache_folder(encoders, root, horizon)
        store = decoded.pop(str(root), None)
        if load_frame_cache(folder) is not None:
            continue
        if store is not None:
            save_frame_cache(folder, store, cache_tokens(model, store, batch_size, progress=progress))
        else:
            stream_frame_cache(folder, root, horizon, model, batch_size, progress=progress)
        del store

    def written(_):
        raise AssertionError("every root's cache was written above")

    return cached_frames(roots, horizon, encoders, encode=written, decode=written)
