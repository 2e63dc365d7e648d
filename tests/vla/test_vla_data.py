"""Synthetic data, normalisation statistics, collation and the prompt tokenizer."""

import numpy as np
import pytest
import torch

from twin.tasks import TASKS
from vla.config import get_config
from vla.data import OBS_TO_BATCH, collate, observation_to_batch
from vla.normalize import Normalizer, compute_stats, validate_stats
from vla.synthetic import SyntheticScans
from vla.tokenizer import BOS, PAD, STATE, PromptTokenizer


def test_synthetic_items_have_the_training_format_and_are_deterministic():
    data = SyntheticScans(20, horizon=10, seed=5)
    item = data[7]
    assert item["wrist_image"].shape == (96, 96, 3) and item["wrist_image"].dtype == np.uint8
    assert item["side_image"].shape == (96, 96, 3)
    assert item["ultrasound"].shape == (128, 128) and item["ultrasound"].dtype == np.uint8
    assert item["state"].shape == (12,) and item["state"].dtype == np.float32
    assert item["force"].shape == (6,) and item["force"].dtype == np.float32
    assert item["actions"].shape == (10, 6) and item["action_is_pad"].shape == (10,)
    assert item["prompt"] in [t.instruction for t in TASKS.values()]
    again = SyntheticScans(20, horizon=10, seed=5)[7]
    assert all(np.array_equal(item[k], again[k]) for k in item if k != "prompt")
    assert not np.array_equal(SyntheticScans(20, seed=6)[7]["side_image"], item["side_image"])
    with pytest.raises(IndexError):
        data[20]


def test_synthetic_actions_follow_the_contact_stage():
    data = SyntheticScans(200, seed=0)
    items = [data[i] for i in range(200)]
    contact = [it for it in items if it["stage"] == 1]
    free = [it for it in items if it["stage"] == 0]
    assert 60 < len(contact) < 140
    # before contact the probe advances 1.5 mm per step; in contact dz regulates the force towards 5 N
    assert all(it["actions"][0, 2] == pytest.approx(1.5e-3) for it in free)
    assert all(np.linalg.norm(it["force"][:3]) < 2.6 for it in free)
    for it in contact:
        assert it["actions"][0, 2] == pytest.approx(6e-5 * (5.0 - it["force"][2]), abs=1e-8)
    assert sum(bool(it["action_is_pad"].any()) for it in items) > 10


def test_compute_stats_matches_numpy(synthetic):
    stats = compute_stats(synthetic)
    states = np.stack([synthetic[i]["state"] for i in range(len(synthetic))]).astype(np.float64)
    actions = np.concatenate([synthetic[i]["actions"][~synthetic[i]["action_is_pad"]]
                              for i in range(len(synthetic))]).astype(np.float64)
    np.testing.assert_allclose(stats["state"]["mean"], states.mean(0), atol=1e-9)
    np.testing.assert_allclose(stats["state"]["std"], states.std(0), rtol=1e-6)
    np.testing.assert_allclose(stats["actions"]["mean"], actions.mean(0), atol=1e-12)
    np.testing.assert_allclose(stats["actions"]["std"], actions.std(0), rtol=1e-5, atol=1e-12)
    dims = {"state": 12, "force": 6, "actions": 6, "actions_free": 6, "actions_contact": 6}
    assert validate_stats(stats, dims) == stats
    from vla.normalize import in_contact  # per-stage statistics: the actions of frames in / out of contact

    contact = np.array([bool(in_contact(np.asarray(synthetic[i]["force"]))) for i in range(len(synthetic))])
    for key, mask in (("actions_contact", contact), ("actions_free", ~contact)):
        if mask.any():
            part = np.concatenate([synthetic[i]["actions"][~synthetic[i]["action_is_pad"]]
                                   for i in range(len(synthetic)) if mask[i]]).astype(np.float64)
            np.testing.assert_allclose(stats[key]["mean"], part.mean(0), atol=1e-12)
        else:  # no frame of that stage: the pooled statistics stand in
            assert stats[key] == stats["actions"]
    normalizer = Normalizer(stats)
    x = torch.as_tensor(states, dtype=torch.float32)
    z = normalizer.normalize("state", x)
    assert float(z.mean(0).abs().max()) < 1e-5 and float((z.std(0, unbiased=False) - 1).abs().max()) < 1e-4
    assert torch.allclose(normalizer.unnormalize("state", z), x, atol=1e-6)
    with pytest.raises(ValueError, match="empty"):
        compute_stats([])


def test_collate_keeps_prompts_as_a_list(synthetic):
    batch = collate([synthetic[i] for i in range(3)])
    assert isinstance(batch["prompt"], list) and len(batch["prompt"]) == 3
    assert batch["wrist_image"].shape == (3, 96, 96, 3) and batch["wrist_image"].dtype == torch.uint8
    assert batch["actions"].shape == (3, 10, 6) and batch["action_is_pad"].dtype == torch.bool
    assert batch["stage"].dtype == torch.int64 and batch["stage"].shape == (3,)
    obs = {key: synthetic[0][item_key] for key, item_key in OBS_TO_BATCH.items()}
    one = observation_to_batch({**obs, "prompt": "scan"})
    assert one["ultrasound"].shape == (1, 128, 128) and one["prompt"] == ["scan"]


def test_tokenizer_words_hashing_truncation_and_state_bins():
    config = get_config("pi0.5", size="tiny")
    tok = PromptTokenizer(config)
    ids, mask = tok.encode(["acquire the left kidney long-axis view", "Frobnicate   the KIDNEY!"],
                           torch.tensor([[0.0] * 12, [-10.0] + [10.0] * 11]))
    assert ids.shape == (2, config.prompt_len) == (2, 12 + 13)
    assert ids[0, 0] == BOS and ids[0, 1] == tok.word_ids["acquire"]
    assert int(mask[0, :12].sum()) == 1 + 7  # BOS + 7 words ("long-axis" is two words)
    assert ids[1, 1] == tok.word_token("frobnicate") >= tok.hash_offset  # unseen word -> a hash bucket
    assert ids[1, 2] == tok.word_ids["the"] and ids[1, 3] == tok.word_ids["kidney"]
    assert ids[1, 4] == PAD and not mask[1, 4]
    assert ids[0, 12] == STATE and bool(mask[0, 12:].all())
    assert ids[0, 13] == tok.state_offset + 128  # state 0 -> the middle bin of 256
    assert ids[1, 13] == tok.state_offset and ids[1, 14] == tok.state_offset + 255  # clipped at +-3 std
    long_ids, long_mask = tok.encode_words([" ".join(["scan"] * 40)])
    assert int(long_mask.sum()) == config.max_prompt_tokens
    assert PromptTokenizer(get_config("pi0-tiny")).encode(["scan"])[0].shape == (1, 12)
