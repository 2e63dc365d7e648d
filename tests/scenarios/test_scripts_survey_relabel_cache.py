"""scripts/survey_relabel_cache.py: a relabelled root's token cache linked from the old root's with its own action
chunks, refused when the two roots' frames differ; its chunking is the loader's."""

import json
import shutil

import numpy as np
import pytest
import torch

HORIZON = 10


@pytest.fixture(scope="module")
def relabel(load_script):
    return load_script("survey_relabel_cache")


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    """A synthetic root with a cache of stand-in tokens, and a copy whose actions (only) are changed."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from scenarios.dataset.collect import CollectConfig, collect
    from vla.pretrain import load_frames
    from vla.token_cache import cache_folder, save_frame_cache

    tmp = tmp_path_factory.mktemp("relabel")
    old, new, enc = tmp / "old", tmp / "new", tmp / "enc"
    collect(CollectConfig(out=old, source="synthetic:frames=30-35", subjects=(0, 1), tasks=(5,), repetitions=1,
                          workers=1, progress=False))
    store = load_frames([old], HORIZON, progress=False)
    tokens = {"camera_tokens": torch.randn(len(store), 2, 3, 4), "us_tokens": torch.randn(len(store), 2, 4)}
    save_frame_cache(cache_folder(enc, old, HORIZON), store, tokens)
    shutil.copytree(old, new)
    for f in sorted(new.glob("data/chunk-*/file-*.parquet")):
        table = pq.read_table(f)
        actions = np.stack(table.column("action").to_numpy(zero_copy_only=False))
        actions[::3] = 0.0  # "the hold" on every third frame
        i = table.schema.get_field_index("action")
        table = table.set_column(i, table.schema.field(i), pa.array(list(actions), type=table.schema.field(i).type))
        pq.write_table(table, f)
    manifest = json.loads((new / "meta/forceu_manifest.json").read_text())
    manifest["relabelled"] = True  # a new manifest: a new cache folder name
    (new / "meta/forceu_manifest.json").write_text(json.dumps(manifest))
    return old, new, enc


def test_chunks_are_the_next_actions_of_the_episode_padded_with_zeros(relabel):
    actions = np.arange(10, dtype=np.float32).reshape(5, 2)
    out, pad = relabel.chunks(actions, np.array([3, 3, 3, 5, 5]), 3)
    np.testing.assert_array_equal(out[1], [[2, 3], [4, 5], [0, 0]])
    np.testing.assert_array_equal(pad[1], [False, False, True])
    np.testing.assert_array_equal(out[3], [[6, 7], [8, 9], [0, 0]])


def test_the_relabelled_cache_shares_the_tokens_and_has_the_new_chunks(relabel, roots):
    from vla.lerobot_loader import LeRobotFrames
    from vla.token_cache import cache_folder, load_frame_cache

    old, new, enc = roots
    folder = relabel.relabel_cache(old, new, enc, HORIZON)
    src = cache_folder(enc, old, HORIZON)
    assert folder != src and (folder / "us_tokens.npy").stat().st_ino == (src / "us_tokens.npy").stat().st_ino
    frames, tokens = load_frame_cache(folder)
    loader = LeRobotFrames(new, horizon=HORIZON)
    for i in (0, 1, len(loader) - 1):
        np.testing.assert_array_equal(frames.actions[i], loader[i]["actions"].numpy())
        np.testing.assert_array_equal(frames.action_is_pad[i], loader[i]["action_is_pad"].numpy())
    assert not np.array_equal(frames.actions, load_frame_cache(src)[0].actions)
    np.testing.assert_array_equal(frames.state, load_frame_cache(src)[0].state)


def test_roots_of_other_frames_are_refused(relabel, roots, tmp_path):
    import pyarrow.parquet as pq

    old, new, enc = roots
    other = tmp_path / "other"
    shutil.copytree(new, other)
    f = sorted(other.glob("data/chunk-*/file-*.parquet"))[0]
    table = pq.read_table(f)
    i = table.schema.get_field_index("observation.images.ultrasound")
    images = table.column(i).to_pylist()
    images[0] = images[1]  # one ultrasound frame differs
    table = table.set_column(i, table.schema.field(i), __import__("pyarrow").array(images, table.schema.field(i).type))
    pq.write_table(table, f)
    (other / "meta/forceu_manifest.json").write_text("{}")
    with pytest.raises(SystemExit, match="same frames: observation.images.ultrasound"):
        relabel.relabel_cache(old, other, enc, HORIZON)


def test_mask_takes_the_changed_episodes_out_of_the_loss(relabel, roots, tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vla.token_cache import cache_folder, load_frame_cache

    old, _, enc = roots
    new = tmp_path / "new"
    shutil.copytree(old, new)  # the same plan, episode 1's trajectory changed
    for f in sorted(new.glob("data/chunk-*/file-*.parquet")):
        table = pq.read_table(f)
        state = np.stack(table.column("observation.state").to_numpy(zero_copy_only=False))
        state[table.column("episode_index").to_numpy() == 1, 0] += 1e-3
        i = table.schema.get_field_index("observation.state")
        table = table.set_column(i, table.schema.field(i), pa.array(list(state), type=table.schema.field(i).type))
        pq.write_table(table, f)
    assert relabel.changed_episodes(old, old, HORIZON) == []
    report = relabel.mask_root(old, new, tmp_path / "masked", enc, HORIZON)
    assert report["episodes"] == [1] and report["subjects"] == [1]
    frames, _ = load_frame_cache(cache_folder(enc, tmp_path / "masked", HORIZON))
    source, _ = load_frame_cache(cache_folder(enc, old, HORIZON))
    in_one = np.asarray(frames.episode) == 1
    assert np.asarray(frames.action_is_pad)[in_one].all() and report["kept_frames"] == int((~in_one).sum())
    np.testing.assert_array_equal(np.asarray(frames.action_is_pad)[~in_one], np.asarray(source.action_is_pad)[~in_one])
    np.testing.assert_array_equal(frames.actions, source.actions)
    manifest = json.loads((tmp_path / "masked/meta/forceu_manifest.json").read_text())
    assert manifest["masked"]["episodes"] == [1]
