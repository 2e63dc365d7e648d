"""The frozen encoders' tokens of every frame, cached on disk once per dataset root.

A training step of the recipe reads each frame's cached camera and ultrasound tokens instead of running the two
ViTs (``vla.pretrain``). The cache of a dataset root is one folder ``ENCODERS/frames-<digest>/`` of ``.npy`` files
(the decoded frames, their numeric columns and their tokens), named by the root's manifest and the chunk horizon,
so that a DAgger round — a new root beside the old ones — encodes only its own frames: the old roots' folders are
reused, and every frame is stored once whatever set of roots a run trains on (a cache per *set* of roots, as
before, stored every frame again for each round: about 132 kB a frame).

The folders are loaded memory-mapped and joined without copying the large arrays (:class:`RowConcat`), so runs
side by side share the pages.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn

from vla.pretrain import FrameStore

ARRAY_FIELDS = ("wrist", "side", "ultrasound", "state", "force", "actions", "action_is_pad", "stage", "goal_pose",
                "episode", "subjects")
LARGE_FIELDS = ("wrist", "side", "ultrasound")  # joined lazily; the other columns are small and concatenated
TOKEN_FIELDS = ("camera_tokens", "us_tokens")


@torch.no_grad()
def cache_tokens(model: nn.Module, store: FrameStore, batch_size: int = 256,
                 progress: bool = True) -> dict[str, torch.Tensor]:
    """Run a model's (frozen) encoders over every frame once.

    Returns:
        ``camera_tokens`` float32 (n, 2, Tc, d) and, when the model has an ultrasound encoder, ``us_tokens``
        (n, m, d) — exactly what ``VLAModel.camera_tokens`` / ``us_tokens`` compute from the images.
    """
    from tqdm.auto import tqdm

    cams, uss = [], []
    has_us = hasattr(model, "us_encoder")
    for a in tqdm(range(0, len(store), batch_size), desc="cache tokens", disable=not progress, dynamic_ncols=True):
        sl = slice(a, a + batch_size)
        batch = {"wrist_image": torch.from_numpy(np.asarray(store.wrist[sl])),
                 "side_image": torch.from_numpy(np.asarray(store.side[sl])),
                 "ultrasound": torch.from_numpy(np.asarray(store.ultrasound[sl]))}
        b = len(batch["wrist_image"])
        t = model.camera_tokens(batch)
        cams.append(torch.stack([t[:b], t[b:]], dim=1))
        if has_us:
            uss.append(model.us_tokens(batch))
    out = {"camera_tokens": torch.cat(cams)}
    if has_us:
        out["us_tokens"] = torch.cat(uss)
    return out


def data_digest(roots: Sequence[str | Path], horizon: int) -> str:
    """A short key of the datasets (their manifests' checksums) and the horizon: the name of a frame cache."""
    import hashlib

    h = hashlib.sha256(f"h{horizon}".encode())
    for root in roots:
        info = Path(root) / "meta/info.json"
        h.update(info.read_bytes() if info.is_file() else str(root).encode())
        manifest = Path(root) / "meta/forceu_manifest.json"
        if manifest.is_file():
            h.update(manifest.read_bytes())
    return h.hexdigest()[:16]


def cache_folder(encoders: str | Path, root: str | Path, horizon: int) -> Path:
    """The cache folder of one dataset root under an encoders folder."""
    return Path(encoders) / f"frames-{data_digest([root], horizon)}"


def save_frame_cache(folder: str | Path, store: FrameStore, tokens: dict[str, torch.Tensor]) -> None:
    """Write the decoded frames and their tokens as .npy files (loaded memory-mapped, shared between runs).

    Written into ``FOLDER.tmp<pid>`` and renamed at the end, so a killed run leaves no half-written cache (its
    leftover is removed by the next write of that folder) and two runs caching the same root side by side do not
    write into each other's files: the first to finish wins, the other discards its copy.
    """
    import os
    import shutil

    folder = Path(folder)
    for stale in folder.parent.glob(folder.name + ".tmp*"):
        if not _alive(stale.name.rpartition(".tmp")[2]):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = folder.with_name(f"{folder.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in ARRAY_FIELDS:
        np.save(tmp / f"{name}.npy", np.asarray(getattr(store, name)))
    for name, value in tokens.items():
        np.save(tmp / f"{name}.npy", value.numpy())
    (tmp / "prompts.json").write_text(json.dumps(store.prompts))
    publish_cache(tmp, folder)


def publish_cache(tmp: Path, folder: Path) -> None:
    """Rename a fully written ``tmp`` folder to the cache ``folder``; where another run wrote the same cache first
    (same data, same encoders: its ``prompts.json``, written last, is there) ``tmp`` is discarded instead."""
    import shutil

    try:
        tmp.rename(folder)
    except OSError:
        if not (folder / "prompts.json").is_file():
            raise
        shutil.rmtree(tmp, ignore_errors=True)


def _alive(pid: str) -> bool:
    """Whether ``pid`` (text) names a running process (a non-number, e.g. an old ``.tmp`` suffix, is not; nor is 0
    or a number beyond what a pid can be, which ``os.kill`` would take for the process group or refuse)."""
    import os

    if not pid.isdecimal() or int(pid) == 0:
        return False
    try:
        os.kill(int(pid), 0)
    except (ProcessLookupError, OverflowError):  # no such process; a number no pid_t holds
        return False
    except PermissionError:
        return True
    return True


def load_frame_cache(folder: str | Path) -> tuple[FrameStore, dict[str, torch.Tensor]] | None:
    """The frames and tokens written by :func:`save_frame_cache` (memory-mapped), or None if absent."""
    folder = Path(folder)
    if not (folder / "prompts.json").is_file():
        return None
    arrays = {name: np.load(folder / f"{name}.npy", mmap_mode="r") for name in ARRAY_FIELDS}
    store = FrameStore(prompts=json.loads((folder / "prompts.json").read_text()), **arrays)
    import warnings

    with warnings.catch_warnings():  # read-only memory maps: items are copied before use (CachedFrames)
        warnings.simplefilter("ignore", UserWarning)
        tokens = {name: torch.from_numpy(np.load(folder / f"{name}.npy", mmap_mode="r"))
                  for name in TOKEN_FIELDS if (folder / f"{name}.npy").is_file()}
    return store, tokens


class RowConcat:
    """Several arrays (or tensors) with the same row shape, read as one along the first axis without a copy.

    Supports ``len``, ``shape``, ``dtype`` and indexing by an int (a row of the part holding it), a slice or an
    index array (rows gathered into a new array or tensor).
    """

    def __init__(self, parts: Sequence[Any]):
        if not parts:
            raise ValueError("RowConcat needs at least one part")
        self.parts = list(parts)
        self.offsets = np.cumsum([0] + [len(p) for p in self.parts])
        self._torch = isinstance(self.parts[0], torch.Tensor)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self), *tuple(self.parts[0].shape[1:]))

    @property
    def dtype(self):
        return self.parts[0].dtype

    def _row(self, i: int):
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"row {i} out of range for {n} rows")
        i %= n
        k = int(np.searchsorted(self.offsets, i, side="right")) - 1
        return self.parts[k][i - int(self.offsets[k])]

    def __getitem__(self, index):
        if isinstance(index, (int, np.integer)):
            return self._row(int(index))
        rows = np.arange(len(self))[index]
        picked = [self._row(int(i)) for i in rows]
        if self._torch:
            return torch.stack(picked) if picked else self.parts[0][:0].clone()
        return np.stack(picked) if picked else np.asarray(self.parts[0][:0])

    def __array__(self, dtype=None, copy=None):
        out = np.concatenate([np.asarray(p) for p in self.parts])
        return out if dtype is None else out.astype(dtype)


def concat_stores(stores: Sequence[FrameStore], lazy: bool = False,
                  rows: Sequence[np.ndarray] | None = None) -> FrameStore:
    """One FrameStore of several, episode indices renumbered to follow one another (as ``load_frames`` numbers
    the episodes of several roots). ``lazy``: the images are joined by :class:`RowConcat` (for memory-mapped
    caches), else copied into one array (pretraining indexes them at random). ``rows``: a boolean mask per store,
    keeping only those rows (copied field by field, so the peak memory is the stores plus the result); the
    episodes are renumbered over the whole stores all the same."""
    if len(stores) == 1 and rows is None:
        return stores[0]
    offsets = np.cumsum([0] + [int(np.max(s.episode)) + 1 if len(s.episode) else 0 for s in stores[:-1]])
    masks = [slice(None)] * len(stores) if rows is None else [np.asarray(m, bool) for m in rows]
    fields: dict[str, Any] = {}
    for name in ARRAY_FIELDS:
        parts = [getattr(s, name) for s in stores]
        if name in LARGE_FIELDS and lazy and rows is None:
            fields[name] = RowConcat(parts)
            continue
        picked = [np.asarray(p)[m] for p, m in zip(parts, masks)]
        fields[name] = np.concatenate([p + o for p, o in zip(picked, offsets)] if name == "episode" else picked)
    prompts = [str(p) for s, m in zip(stores, masks) for p in np.asarray(s.prompts, dtype=object)[m]]
    return FrameStore(prompts=prompts, **fields)


def concat_tokens(tokens: Sequence[dict[str, torch.Tensor]]) -> dict[str, Any]:
    """The token columns of several caches joined by :class:`RowConcat` (only the columns every cache has)."""
    if len(tokens) == 1:
        return tokens[0]
    names = [n for n in TOKEN_FIELDS if all(n in t for t in tokens)]
    return {n: RowConcat([t[n] for t in tokens]) for n in names}


def cached_frames(roots: Sequence[str | Path], horizon: int, encoders: str | Path,
                  encode: Callable[[FrameStore], dict[str, torch.Tensor]],
                  decode: Callable[[str | Path], FrameStore]) -> tuple[FrameStore, dict[str, Any], list[Path]]:
    """The frames and tokens of ``roots``: each root's cache folder is read if present, else the root is decoded
    (``decode``), encoded (``encode``) and its folder written. Returns (frames, tokens, the folders in order)."""
    folders = [cache_folder(encoders, root, horizon) for root in roots]
    parts = []
    for root, folder in zip(roots, folders):
        cached = load_frame_cache(folder)
        if cached is None:
            store = decode(root)
            save_frame_cache(folder, store, encode(store))
            del store
            cached = load_frame_cache(folder)
        parts.append(cached)
    store = concat_stores([p[0] for p in parts], lazy=True)
    return store, concat_tokens([p[1] for p in parts]), folders


def previous_rows(episode: np.ndarray, offset: int) -> np.ndarray:
    """For every frame, the row of the frame ``offset`` steps earlier in the same episode (the episode's first
    frame where there is none): what a policy with ``us_history`` saw at its previous chunk request.

    The frames of an episode are consecutive rows in time order (``vla.pretrain.load_frames``)."""
    episode = np.asarray(episode)
    rows = np.arange(len(episode))
    if not len(rows):
        return rows
    new_episode = np.r_[True, episode[1:] != episode[:-1]]
    first = np.maximum.accumulate(np.where(new_episode, rows, 0))
    return np.maximum(rows - int(offset), first)


class CachedFrames(torch.utils.data.Dataset):
    """Training items with cached encoder tokens in place of the images (``vla.data`` format otherwise).

    ``history_offset`` > 0 adds ``us_tokens_prev``: the cached B-mode tokens of the frame that many steps earlier
    in the same episode (:func:`previous_rows`), for models with ``us_history``."""

    def __init__(self, store: FrameStore, tokens: dict[str, Any], indices: np.ndarray | None = None,
                 history_offset: int = 0):
        self.store, self.tokens = store, tokens
        self.indices = np.arange(len(store)) if indices is None else np.asarray(indices)
        self.previous = None
        if history_offset:
            if "us_tokens" not in tokens:
                raise ValueError("history_offset needs the frames' us_tokens (a model with an ultrasound input)")
            self.previous = previous_rows(store.episode, history_offset)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> dict[str, Any]:
        j = int(self.indices[i])
        s = self.store
        item = {key: value[j].clone() for key, value in self.tokens.items()}
        if self.previous is not None:
            item["us_tokens_prev"] = self.tokens["us_tokens"][int(self.previous[j])].clone()
        row = lambda a: torch.from_numpy(np.array(a[j]))  # noqa: E731  (a copy: the arrays may be memory-mapped)
        item.update(state=row(s.state), force=row(s.force), prompt=s.prompts[j], actions=row(s.actions),
                    action_is_pad=row(s.action_is_pad), stage=torch.tensor(int(s.stage[j]), dtype=torch.int64))
        return item
