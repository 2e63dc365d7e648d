"""The token cache: one folder per dataset root, reused by every set of roots that contains it, joined without
copying; the joined frames and tokens are those of the roots decoded and encoded together."""

import json

import numpy as np
import pytest
import torch

from vla.pretrain import FrameStore


def _root(tmp_path, name, frames):
    root = tmp_path / name
    (root / "meta").mkdir(parents=True)
    (root / "meta/info.json").write_text(json.dumps({"name": name, "total_frames": frames}))
    return root


def _store(n, seed, episodes=3, horizon=4):
    rng = np.random.default_rng(seed)
    return FrameStore(wrist=rng.integers(0, 255, (n, 8, 8, 3), dtype=np.uint8),
                      side=rng.integers(0, 255, (n, 8, 8, 3), dtype=np.uint8),
                      ultrasound=rng.integers(0, 255, (n, 6, 6), dtype=np.uint8),
                      state=rng.normal(0, 1, (n, 12)).astype(np.float32),
                      force=rng.normal(0, 1, (n, 6)).astype(np.float32),
                      actions=rng.normal(0, 1, (n, horizon, 6)).astype(np.float32),
                      action_is_pad=rng.random((n, horizon)) < 0.1, stage=rng.integers(0, 2, n),
                      prompts=[f"prompt {seed} {i}" for i in range(n)], goal_pose=rng.normal(0, 1, (n, 6)),
                      episode=np.sort(rng.integers(0, episodes, n)), subjects=np.full(n, seed))


def _encode(store):
    """A stand-in for the frozen encoders: tokens that are a function of each frame's images."""
    wrist = torch.from_numpy(np.asarray(store.wrist)).float()
    side = torch.from_numpy(np.asarray(store.side)).float()
    us = torch.from_numpy(np.asarray(store.ultrasound)).float()
    return {"camera_tokens": torch.stack([wrist.mean(-1), side.mean(-1)], dim=1),  # (n, 2, 8, 8)
            "us_tokens": us}


def test_row_concat_reads_like_the_concatenated_array():
    from vla.token_cache import RowConcat

    parts = [np.arange(12).reshape(3, 4), np.arange(12, 16).reshape(1, 4), np.arange(16, 28).reshape(3, 4)]
    whole = np.concatenate(parts)
    joined = RowConcat(parts)
    assert len(joined) == 7 and joined.shape == (7, 4) and joined.dtype == whole.dtype
    for i in (0, 2, 3, 4, 6, -1, -7):
        np.testing.assert_array_equal(joined[i], whole[i])
    np.testing.assert_array_equal(joined[1:6], whole[1:6])
    np.testing.assert_array_equal(joined[np.array([6, 0, 3])], whole[[6, 0, 3]])
    np.testing.assert_array_equal(np.asarray(joined), whole)
    with pytest.raises(IndexError, match="row 7 out of range for 7 rows"):
        joined[7]
    tensors = RowConcat([torch.from_numpy(p) for p in parts])
    assert torch.equal(tensors[4], torch.from_numpy(whole[4])) and torch.equal(tensors[2:5], torch.from_numpy(whole[2:5]))


def test_each_root_is_encoded_once_and_reused_by_a_larger_set(tmp_path):
    from vla.token_cache import CachedFrames, cached_frames, concat_stores

    stores = {"demos": _store(10, 0), "round-1": _store(7, 1), "round-2": _store(5, 2)}
    roots = {name: _root(tmp_path, name, len(s)) for name, s in stores.items()}
    decoded, encoded = [], []

    def decode(root):
        decoded.append(root.name)
        return stores[root.name]

    def encode(store):
        encoded.append(len(store))
        return _encode(store)

    enc = tmp_path / "enc"
    first, _, folders = cached_frames([roots["demos"], roots["round-1"]], 4, enc, encode, decode)
    assert decoded == ["demos", "round-1"] and encoded == [10, 7] and len(first) == 17
    assert len({f.name for f in folders}) == 2 and all(f.parent == enc for f in folders)
    # a DAgger round later: only the new root is decoded and encoded
    store, tokens, folders = cached_frames([roots["demos"], roots["round-1"], roots["round-2"]], 4, enc, encode,
                                           decode)
    assert decoded == ["demos", "round-1", "round-2"] and encoded == [10, 7, 5]
    assert sorted(p.name for p in enc.iterdir()) == sorted(f.name for f in folders)  # each frame stored once
    # the joined frames are those of the three roots decoded together (episodes numbered one after the other)
    together = concat_stores(list(stores.values()))
    for name in ("state", "force", "actions", "action_is_pad", "stage", "goal_pose", "subjects", "wrist",
                 "ultrasound"):
        np.testing.assert_array_equal(np.asarray(getattr(store, name)), getattr(together, name), err_msg=name)
    assert store.prompts == together.prompts
    np.testing.assert_array_equal(store.episode, np.concatenate([stores["demos"].episode,
                                                                 stores["round-1"].episode + 3,
                                                                 stores["round-2"].episode + 6]))
    whole = _encode(together)
    lazy, eager = CachedFrames(store, tokens), CachedFrames(together, whole)
    for i in (0, 9, 10, 16, 17, 21):
        a, b = lazy[i], eager[i]
        assert a.keys() == b.keys()
        for key, value in a.items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value, b[key]), (i, key)
            else:
                assert value == b[key], (i, key)


def test_a_changed_root_is_cached_again_and_a_killed_write_leaves_no_cache(tmp_path):
    from vla.token_cache import cache_folder, cached_frames, load_frame_cache

    root = _root(tmp_path, "demos", 6)
    enc = tmp_path / "enc"
    calls = []

    def decode(r):
        calls.append(r.name)
        return _store(6, len(calls))

    cached_frames([root], 4, enc, _encode, decode)
    before = cache_folder(enc, root, 4)
    (root / "meta/info.json").write_text(json.dumps({"name": "demos", "total_frames": 6, "re-collected": True}))
    cached_frames([root], 4, enc, _encode, decode)
    assert calls == ["demos", "demos"] and cache_folder(enc, root, 4) != before
    # a half-written folder (FOLDER.tmp<pid>, a run killed while writing) is not a cache, and the next write of
    # that folder removes it; a live run's folder is left alone
    import os

    dead = enc / "frames-0123456789abcdef.tmp999999999"
    dead.mkdir()
    (dead / "state.npy").write_bytes(b"")
    assert load_frame_cache(enc / "frames-0123456789abcdef") is None
    live = enc / f"frames-0123456789abcdef.tmp{os.getppid()}"
    live.mkdir()
    from vla.token_cache import save_frame_cache

    save_frame_cache(enc / "frames-0123456789abcdef", _store(4, 9), _encode(_store(4, 9)))
    assert not dead.exists() and live.is_dir() and load_frame_cache(enc / "frames-0123456789abcdef") is not None
    # a second run finishing the same cache later keeps the first one's folder and discards its own
    save_frame_cache(enc / "frames-0123456789abcdef", _store(4, 9), _encode(_store(4, 9)))
    assert sorted(p.name for p in enc.glob("frames-0123456789abcdef*")) == ["frames-0123456789abcdef", live.name]


@pytest.mark.parametrize("suffix", [str(2**31), str(2**32 + 7), "9" * 30, "0", "²", "abc", ""])
def test_a_leftover_whose_suffix_is_no_pid_is_stale_and_removed(tmp_path, suffix):
    """A ``.tmp`` suffix beyond the pid range (os.kill raises OverflowError), 0 (os.kill's process group) or not a
    number names no running process: the next write removes the leftover instead of failing."""
    import os

    from vla.token_cache import _alive, load_frame_cache, save_frame_cache

    assert not _alive(suffix)
    assert _alive(str(os.getpid()))
    folder = tmp_path / "enc" / "frames-0123456789abcdef"
    stale = folder.with_name(f"{folder.name}.tmp{suffix}")
    stale.mkdir(parents=True)
    save_frame_cache(folder, _store(4, 9), _encode(_store(4, 9)))
    assert not stale.exists() and load_frame_cache(folder) is not None


def test_forceu_train_pretrains_then_caches_each_root_and_a_new_round_adds_one_folder(tmp_path, capsys):
    """`forceu train --prepare-only` end to end on two collected roots, then on those two plus a third."""
    from scenarios.cli import main
    from scenarios.dataset.collect import CollectConfig, collect

    for name, subject in (("demos", 0), ("round-1", 1), ("round-2", 2)):
        collect(CollectConfig(out=tmp_path / name, source="synthetic:frames=40-45", subjects=(subject,), tasks=(1,),
                              repetitions=1, workers=1, progress=False))
    enc = tmp_path / "enc"
    base = ["train", "--config", "forceu-vla-tiny", "--encoders", str(enc), "--prepare-only", "--no-progress"]
    assert main([*base, "--pretrain-encoders", "--pretrain-steps", "1", "--data", str(tmp_path / "demos"),
                 str(tmp_path / "round-1")]) == 0
    first = sorted(p.name for p in enc.glob("frames-*"))
    assert len(first) == 2 and (enc / "encoders.safetensors").is_file()
    assert json.loads((enc / "encoders.json").read_text())["subjects"] == [0, 1]
    weights = (enc / "encoders.safetensors").read_bytes()
    stamps = {p.name: (p / "us_tokens.npy").stat().st_mtime_ns for p in enc.glob("frames-*")}
    assert main([*base, "--data", str(tmp_path / "demos"), str(tmp_path / "round-1"), str(tmp_path / "round-2")]) == 0
    out = capsys.readouterr().out
    now = sorted(p.name for p in enc.glob("frames-*"))
    assert len(now) == 3 and set(first) < set(now) and "(one folder a data root)" in out
    assert {n: (enc / n / "us_tokens.npy").stat().st_mtime_ns for n in first} == stamps  # not written again
    assert (enc / "encoders.safetensors").read_bytes() == weights  # the encoders are not pretrained again
