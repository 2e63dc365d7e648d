"""The streamed token cache: the same files as decoding every frame at once, byte for byte; an interrupted write
is never read as a cache and resumes from its last finished batch; a leftover that does not match starts over."""

import json

import numpy as np
import pytest
import torch

HORIZON = 10


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A collected dataset of two short episodes and a tiny model with (barely) pretrained frozen encoders."""
    from scenarios.dataset.collect import CollectConfig, collect
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.pretrain import load_encoders, load_frames, pretrain_encoders

    tmp = tmp_path_factory.mktemp("stream")
    root = tmp / "demos"
    collect(CollectConfig(out=root, source="synthetic:frames=40-45", subjects=(0, 1), tasks=(1,), repetitions=1,
                          workers=1, progress=False))
    config = get_config("forceu-vla-tiny")
    store = load_frames([root], HORIZON, progress=False)
    pretrain_encoders(config, store, tmp / "enc", steps=2, batch_size=8, progress=False)
    model = VLAModel(get_config("pi0.5+us", size=config.size, camera_size=config.camera_size,
                                us_size=config.us_size))
    load_encoders(model, tmp / "enc")
    return root, tmp / "enc", model, store


def _reference(setup, folder, batch_size):
    """The cache as ``forceu train`` wrote it before streaming: every frame decoded, then encoded, then saved."""
    from vla.token_cache import cache_tokens, save_frame_cache

    _, _, model, store = setup
    save_frame_cache(folder, store, cache_tokens(model, store, batch_size, progress=False))
    return folder


def _same_files(a, b):
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_the_streamed_cache_is_the_decoded_one_byte_for_byte(setup, tmp_path):
    from vla.token_cache import load_frame_cache
    from vla.token_stream import stream_frame_cache

    root, enc, model, store = setup
    assert 64 < len(store) < 100  # several batches of 16 and a partial last one
    ref = _reference(setup, tmp_path / "ref", 16)
    out = stream_frame_cache(enc / "frames-streamed", root, HORIZON, model, batch_size=16, progress=False)
    _same_files(ref, out)
    assert not list(enc.glob("frames-streamed.tmp*"))
    frames, tokens = load_frame_cache(out)
    assert len(frames) == len(store) and tokens["us_tokens"].shape[0] == len(store)


def test_an_interrupted_write_is_no_cache_and_resumes_at_its_last_batch(setup, tmp_path, monkeypatch):
    import vla.token_stream as ts
    from vla.token_cache import load_frame_cache

    root, enc, model, store = setup
    ref = _reference(setup, tmp_path / "ref", 16)
    folder = enc / "frames-resumed"
    encoded = []
    real = ts.cache_tokens

    def dies_at_the_third(model, chunk, *args, **kwargs):
        if len(encoded) == 2:
            raise KeyboardInterrupt("killed")
        encoded.append(len(chunk))
        return real(model, chunk, *args, **kwargs)

    monkeypatch.setattr(ts, "cache_tokens", dies_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        ts.stream_frame_cache(folder, root, HORIZON, model, batch_size=16, progress=False)
    assert load_frame_cache(folder) is None and not folder.exists()
    (leftover,) = enc.glob("frames-resumed.tmp*")
    assert json.loads((leftover / "progress.json").read_text())["rows"] == 32
    leftover.rename(enc / "frames-resumed.tmp999999999")  # as a killed process leaves it
    encoded.clear()
    monkeypatch.setattr(ts, "cache_tokens", lambda m, c, *a, **k: encoded.append(len(c)) or real(m, c, *a, **k))
    ts.stream_frame_cache(folder, root, HORIZON, model, batch_size=16, progress=False)
    assert sum(encoded) == len(store) - 32  # the two finished batches are not encoded again
    _same_files(ref, folder)
    assert not list(enc.glob("frames-resumed.tmp*"))


def test_a_leftover_of_another_batch_size_or_with_missing_rows_starts_over(setup, tmp_path, monkeypatch):
    import vla.token_stream as ts

    root, enc, model, store = setup
    ref = _reference(setup, tmp_path / "ref", 16)
    folder = enc / "frames-restarted"
    ts.stream_frame_cache(folder, root, HORIZON, model, batch_size=16, progress=False)
    for name, change in (("other-batch", {"batch_size": 32}), ("short", {"rows": len(store) + 16})):
        stale = enc / f"frames-restarted.tmp99999999{len(name) % 10}"
        (folder / "prompts.json").rename(tmp_path / "prompts.json")  # the finished cache becomes a leftover
        folder.rename(stale)
        progress = {"format": ts.FORMAT, "frames": len(store), "horizon": HORIZON, "batch_size": 16,
                    "encoders": ts._encoders_key(folder), "rows": 32}
        (stale / "progress.json").write_text(json.dumps({**progress, **change}))
        encoded = []
        real = ts.cache_tokens
        monkeypatch.setattr(ts, "cache_tokens", lambda m, c, *a, **k: encoded.append(len(c)) or real(m, c, *a, **k))
        ts.stream_frame_cache(folder, root, HORIZON, model, batch_size=16, progress=False)
        monkeypatch.setattr(ts, "cache_tokens", real)
        assert sum(encoded) == len(store), name  # nothing taken from the leftover
        assert not stale.exists(), name
        _same_files(ref, folder)


def test_streamed_frames_caches_each_missing_root_and_reads_the_rest(setup, tmp_path):
    from vla.token_cache import cache_folder
    from vla.token_stream import streamed_frames

    root, enc, model, store = setup
    enc2 = tmp_path / "enc"
    (enc2).mkdir()
    (enc2 / "encoders.safetensors").write_bytes((enc / "encoders.safetensors").read_bytes())
    frames, tokens, folders = streamed_frames([root], HORIZON, enc2, model, progress=False)
    assert folders == [cache_folder(enc2, root, HORIZON)] and len(frames) == len(store)
    np.testing.assert_array_equal(np.asarray(frames.wrist), store.wrist)
    with torch.no_grad():
        live = model.us_encoder(torch.from_numpy(store.ultrasound[5:6]))
    torch.testing.assert_close(tokens["us_tokens"][5], live[0], rtol=0, atol=1e-6)
    stamp = (folders[0] / "us_tokens.npy").stat().st_mtime_ns
    streamed_frames([root], HORIZON, enc2, model, progress=False)
    assert (folders[0] / "us_tokens.npy").stat().st_mtime_ns == stamp  # read, not written again
    from vla.lerobot_loader import DatasetFormatError

    with pytest.raises(DatasetFormatError, match="info.json: missing"):
        streamed_frames([tmp_path / "empty"], HORIZON, enc2, model, progress=False)
    assert not list(enc2.glob("*.tmp*"))
