"""The view input of recorded frames (``VLAConfig.view_input``, ``vla.view_input``): computed once per data root
from its token cache, stored beside it, and joined to the training items.

A root's numbers are computed from the frames its token cache already holds memory-mapped (``vla.token_cache``:
the decoded B-mode, state and force of every frame), one episode at a time, so memory stays that of one episode's
tracker whatever the root's size; they are written as one small ``.npy`` (24 bytes a frame) named by the same
digest as the cache folder (:func:`view_cache_path`), atomically (a killed computation leaves no file), and read
again by every run that trains on the root. The episode's task, body type, lying position and seed come from the
root's episodes table (the caller reads it: ``scenarios.dataset.describe.episode_rows``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from vla.view_input import VIEW_INPUTS, episode_view_inputs


def view_cache_path(folder: str | Path, root: str | Path, horizon: int, stride: int) -> Path:
    """Where a root's view numbers are stored in ``folder``: ``view-<digest>-s<stride>.npy``, the digest that of
    its token cache (``vla.token_cache.cache_folder``)."""
    from vla.token_cache import data_digest

    return Path(folder) / f"view-{data_digest([root], horizon)}-s{int(stride)}.npy"


def episode_context(meta: dict[str, Any]) -> tuple[int, np.ndarray, np.ndarray]:
    """(task id, T_atlas, estimated T_base_torso) of an episodes-table row (task_id, body_type, lying_position,
    seed), as a policy estimates them from the runner's privileged keys (``vla.view_input.EpisodeView.update``)."""
    from controllers.perception.registration import estimated_registration
    from twin.views.planes import atlas_plane
    from vla.label_fit import torso_in_base  # the torso frame is a translation of the world's

    task = int(meta["task_id"])
    T_atlas = np.asarray(atlas_plane(task, meta["body_type"]).T_torso_probe, float)
    T_est = estimated_registration(torso_in_base(meta["lying_position"]), int(meta["seed"]), T_atlas[:3, 3])
    return task, T_atlas, T_est


def root_view_inputs(store, episodes: Sequence[dict[str, Any]], stride: int, perception: tuple) -> np.ndarray:
    """(n, 6) float32 view numbers of every frame of a root's frame store (its token cache), episode by episode.

    Args:
        store: a ``vla.pretrain.FrameStore`` (``ultrasound``, ``state``, ``force``, ``episode``; memory-mapped).
        episodes: the root's episodes table, indexed by the store's episode numbers.
        stride: the chunk requests' spacing (``replan_steps``).
        perception: (segment, quality) (``vla.view_input.shipped_perception``).
    """
    from vla.view_input import on_skin, probe_pose

    segment, quality = perception
    episode = np.asarray(store.episode)
    out = np.zeros((len(episode), len(VIEW_INPUTS)), np.float32)
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]]) if len(episode) else np.zeros(0, int)
    for a, b in zip(starts, np.r_[starts[1:], len(episode)]):
        task, T_atlas, T_est = episode_context(episodes[int(episode[a])])
        state, force = np.asarray(store.state[a:b]), np.asarray(store.force[a:b])
        poses = np.stack([probe_pose(s) for s in state])
        skin = np.array([on_skin(f) for f in force])
        out[a:b] = episode_view_inputs(segment, quality, _Rows(store.ultrasound, a), poses, skin, task, T_atlas,
                                       T_est, stride)
    return out


class _Rows:
    """Rows ``offset + i`` of a (memory-mapped) array, read one at a time."""

    def __init__(self, array, offset: int):
        self.array, self.offset = array, int(offset)

    def __getitem__(self, i: int) -> np.ndarray:
        return np.asarray(self.array[self.offset + int(i)])


def save_view_inputs(path: str | Path, values: np.ndarray) -> None:
    """Write (n, 6) numbers to ``path`` atomically (a ``.tmp<pid>`` file renamed at the end)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        np.save(fh, np.asarray(values, np.float32))
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(path)


def load_view_inputs(path: str | Path, frames: int) -> np.ndarray:
    """The stored numbers of a root with ``frames`` frames (memory-mapped).

    Raises:
        FileNotFoundError: none stored (compute them with ``scripts/view_input_data.py``).
        ValueError: stored for another frame count or width.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no view numbers at {path}: compute them first (scripts/view_input_data.py)")
    values = np.load(path, mmap_mode="r")
    if values.shape != (int(frames), len(VIEW_INPUTS)):
        raise ValueError(f"{path} holds {values.shape} view numbers, the root {int(frames)} frames x "
                         f"{len(VIEW_INPUTS)}")
    return values


class WithView(torch.utils.data.Dataset):
    """Training items of ``dataset`` (``vla.token_cache.CachedFrames``) with their ``view`` numbers (6,) float32.

    Args:
        dataset: the items, in the frame order of ``views``.
        views: one (n_root, 6) array per root, in the dataset's root order (joined without a copy).
    """

    def __init__(self, dataset, views: Sequence[np.ndarray]):
        from vla.token_cache import RowConcat

        self.dataset, self.views = dataset, RowConcat(list(views))
        if len(self.views) != len(dataset.store):
            raise ValueError(f"{len(self.views)} rows of view numbers for a dataset of {len(dataset.store)} frames")

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = self.dataset[i]
        item["view"] = torch.from_numpy(np.array(self.views[int(self.dataset.indices[i])], np.float32))
        return item
