"""Held-out offline scores (vla/heldout.py) and the capacity probe (scripts/capacity_probe.py): its split check and
its token cache."""

import pytest
import torch
from safetensors.torch import load_file

from vla.checkpoint import WEIGHTS, load_model, load_online_weights
from vla.config import get_config
from vla.heldout import ONLINE, fixed_batches, heldout_metrics, train_with_averages
from vla.model import VLAModel
from vla.normalize import compute_stats
from vla.train import TrainConfig, train

SETTINGS = dict(batch_size=4, warmup_steps=2, save_every=100, device="cpu")


def test_the_loop_with_averages_is_train_s_loop_and_scores_its_average(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    reference = train(cfg, TrainConfig(steps=3, ema_decay=0.5, **SETTINGS), synthetic, tmp_path / "ref",
                      progress=False)
    torch.manual_seed(0)  # as vla.train does before building a fresh model
    model = VLAModel(cfg, getattr(synthetic, "stats", None) or compute_stats(synthetic))
    batches = fixed_batches(synthetic, range(24, 32), batch_size=4, seed=7)
    at_start = heldout_metrics(model, batches)  # fixed noise: scoring draws nothing from the training generators
    rows = train_with_averages(model, synthetic, TrainConfig(steps=3, **SETTINGS), batches, decays=[0.5],
                               eval_every=2)
    assert [r["step"] for r in rows] == [0, 2, 3] and rows[0]["online"] == at_start
    online = load_online_weights(reference.checkpoint)
    for key, value in model.state_dict().items():  # the same training weights, bit for bit
        assert torch.equal(value, online[key]), key
    average = load_model(reference.checkpoint)  # train's checkpoint holds its average: scored the same
    assert heldout_metrics(average, batches) == rows[-1]["ema-0.5"]
    assert not torch.equal(load_file(str(reference.checkpoint / WEIGHTS))["action_out_proj.weight"],
                           online["action_out_proj.weight"])
    assert rows[-1]["ema-0.5"]["action"] != rows[-1][ONLINE]["action"]


def test_held_out_scores_repeat_exactly_and_depend_on_the_weights(synthetic):
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(synthetic))
    batches = fixed_batches(synthetic, range(8), batch_size=4, seed=3)
    first, again = heldout_metrics(model, batches), heldout_metrics(model, batches)
    assert first == again and set(first) == {"action", "stage", "chunk_mse", "label_var"}
    with torch.no_grad():
        model.action_out_proj.weight.mul_(3.0)
    changed = heldout_metrics(model, batches)
    assert changed["action"] != first["action"] and changed["chunk_mse"] != first["chunk_mse"]
    assert changed["label_var"] == first["label_var"]  # the labels' own spread does not depend on the model
    other_draw = heldout_metrics(model, fixed_batches(synthetic, range(8), batch_size=4, seed=4))
    assert other_draw["action"] != changed["action"]


def test_the_split_refuses_shared_and_protocol_subjects(load_script):
    from scenarios.protocol.pools import SubjectPoolError

    probe = load_script("capacity_probe")
    probe.check_split(range(20, 40), range(10, 20))  # training pool against validation pool: fine
    with pytest.raises(SubjectPoolError, match=r"subjects 15-16 are in both"):
        probe.check_split([0, 15, 16], range(10, 20))
    with pytest.raises(SubjectPoolError, match=r"subject 102 belongs to an evaluation protocol"):
        probe.check_split([0, 1], [10, 102])
    with pytest.raises(SubjectPoolError, match=r"evaluation protocol"):
        probe.check_split([230], [10])


def test_the_start_row_scores_held_out_and_training_frames_and_the_table_shows_missing_sets(synthetic, load_script):
    probe = load_script("capacity_probe")
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(synthetic))
    held, training = (fixed_batches(synthetic, rows, batch_size=4, seed=1) for rows in (range(4), range(8, 12)))
    row = probe.score_start(model, held, training, sample=False)
    assert row["step"] == 0 and row["online"] == heldout_metrics(model, held, sample=False)
    assert row["online_on_training_frames"] == heldout_metrics(model, training, sample=False)
    later = {"step": 5, "train_loss": 0.5, ONLINE: row["online"], "ema-0.9": row["online"]}
    lines = probe.table([row, later]).splitlines()
    assert "ema-0.9" in lines[0] and lines[2].endswith("| — |") and lines[3].count("—") == 1  # no training column


def test_the_probe_caches_a_batch_at_a_time_the_tokens_of_decoding_every_frame(tmp_path, monkeypatch, load_script):
    """``frames_and_tokens`` streams a root's cache (``vla.token_stream``: no root decoded whole, the cache folder
    of ``forceu train --encoders``) and gives the frames and tokens of decoding every frame and encoding them."""
    import dataclasses

    import numpy as np

    import vla.pretrain
    from scenarios.dataset.collect import CollectConfig, collect
    from vla.pretrain import load_encoders, load_frames, pretrain_encoders
    from vla.token_cache import ARRAY_FIELDS, cache_folder, cache_tokens, load_frame_cache

    probe = load_script("capacity_probe")
    root, enc = tmp_path / "demos", tmp_path / "enc"
    collect(CollectConfig(out=root, source="synthetic:frames=40-45", subjects=(0, 1), tasks=(1,), repetitions=1,
                          workers=1, progress=False))
    config = dataclasses.replace(get_config("forceu-vla-tiny"), frozen_encoders=True)
    decoded = load_frames([root], config.horizon, progress=False)
    pretrain_encoders(config, decoded, enc, steps=2, batch_size=8, progress=False)

    def whole(*args, **kwargs):
        raise AssertionError("the probe decoded a root whole to cache it")

    monkeypatch.setattr(vla.pretrain, "load_frames", whole)
    store, tokens = probe.frames_and_tokens(config, [root], enc, pretrain_steps=None)
    monkeypatch.undo()
    assert load_frame_cache(cache_folder(enc, root, config.horizon)) is not None
    encoder = VLAModel(get_config("pi0.5+us", size=config.size, camera_size=config.camera_size,
                                  us_size=config.us_size, width=config.width, heads=config.heads))
    load_encoders(encoder, enc)
    want = cache_tokens(encoder, decoded, progress=False)
    assert len(store) == len(decoded) and store.prompts == decoded.prompts
    for name in ARRAY_FIELDS:
        assert np.array_equal(np.asarray(getattr(store, name)), np.asarray(getattr(decoded, name))), name
    assert sorted(tokens) == sorted(want) and all(torch.equal(tokens[k], want[k]) for k in want)
