"""The two-core recipe: cached tokens equal the frozen encoders', every trainable parameter learns, the
checkpoint names its controller, per-stage normalisation round-trips, privileged keys never reach the network."""

import json
import re

import numpy as np
import pytest
import torch

from scenarios.protocol.model import training_pool
from vla.config import PRESET_NAMES, get_config
from vla.model import VLAModel
from vla.normalize import in_contact


def _store(n=24, seed=0, horizon=10):
    from vla.pretrain import FrameStore

    rng = np.random.default_rng(seed)
    force = np.zeros((n, 6), np.float32)
    force[n // 2:, 2] = -5.0  # half in contact
    actions = rng.normal(0, 0.002, (n, horizon, 6)).astype(np.float32)
    actions[n // 2:] *= 0.1  # small corrections in contact
    return FrameStore(wrist=rng.integers(0, 255, (n, 96, 96, 3), dtype=np.uint8),
                      side=rng.integers(0, 255, (n, 96, 96, 3), dtype=np.uint8),
                      ultrasound=rng.integers(0, 255, (n, 128, 128), dtype=np.uint8),
                      state=rng.normal(0, 1, (n, 12)).astype(np.float32), force=force, actions=actions,
                      action_is_pad=np.zeros((n, horizon), bool), stage=(np.arange(n) >= n // 2).astype(np.int64),
                      prompts=["scan the aorta"] * n, goal_pose=rng.normal(0, 0.01, (n, 6)),
                      episode=np.arange(n) // 8, subjects=np.arange(n) // 8)


def test_cached_tokens_equal_the_frozen_encoders_outputs(tmp_path):
    from vla.pretrain import load_encoders, pretrain_encoders, store_stats
    from vla.token_cache import cache_tokens

    store = _store()
    cfg = get_config("forceu-vla-tiny")
    pretrain_encoders(cfg, store, tmp_path, steps=3, batch_size=8, progress=False)
    model = VLAModel(cfg, store_stats(store))
    load_encoders(model, tmp_path)
    assert not any(p.requires_grad for p in model.vision.parameters())
    tokens = cache_tokens(model, store, batch_size=10, progress=False)
    with torch.no_grad():
        live = model.vision(torch.from_numpy(store.wrist[3:4]))
        live_us = model.us_encoder(torch.from_numpy(store.ultrasound[3:4]))
    torch.testing.assert_close(tokens["camera_tokens"][3, 0], live[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(tokens["us_tokens"][3], live_us[0], rtol=0, atol=1e-6)
    # the model from cached tokens and the model from images give the same loss
    images = {"wrist_image": torch.from_numpy(store.wrist[:4]), "side_image": torch.from_numpy(store.side[:4]),
              "ultrasound": torch.from_numpy(store.ultrasound[:4])}
    common = {"state": torch.from_numpy(store.state[:4]), "force": torch.from_numpy(store.force[:4]),
              "prompt": store.prompts[:4], "actions": torch.from_numpy(store.actions[:4]),
              "stage": torch.from_numpy(store.stage[:4])}
    cached = {"camera_tokens": tokens["camera_tokens"][:4], "us_tokens": tokens["us_tokens"][:4]}
    noise, time = torch.randn(4, 10, 6, generator=torch.Generator().manual_seed(1)), torch.full((4,), 0.5)
    with torch.no_grad():
        a, _ = model.compute_loss({**images, **common}, noise=noise, time=time)
        b, _ = model.compute_loss({**cached, **common}, noise=noise, time=time)
    assert float(a) == pytest.approx(float(b), abs=1e-5)


def test_encoders_of_another_size_are_refused(tmp_path):
    from vla.pretrain import PretrainError, load_encoders, pretrain_encoders

    pretrain_encoders(get_config("pi0-tiny"), _store(), tmp_path, steps=1, batch_size=8, progress=False)
    with pytest.raises(PretrainError, match="other sizes"):
        load_encoders(VLAModel(get_config("pi0", us_size=(128, 128))), tmp_path)
    with pytest.raises(PretrainError, match="no pretrained encoders"):
        load_encoders(VLAModel(get_config("pi0-tiny")), tmp_path / "missing")


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_every_parameter_of_every_preset_receives_a_gradient(name, batch):
    torch.manual_seed(0)
    model = VLAModel(get_config(name, size="tiny"))
    with torch.no_grad():  # zero-initialised projections would block the gradient of what feeds them
        for module_name, p in model.named_parameters():
            if torch.count_nonzero(p) == 0 and p.dim() >= 1:
                p.normal_(0, 0.02)
    loss, _ = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
    loss.backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or torch.count_nonzero(p.grad) == 0]
    if get_config(name).force_moe:  # top-1 routing: an expert not chosen by any sample of the batch gets none
        dead = [n for n in dead if not n.startswith("moe.experts.")]
    assert dead == []


def test_stage_normalisation_uses_each_observations_stage():
    from vla.normalize import Normalizer

    stats = {"state": {"mean": [0.0] * 12, "std": [1.0] * 12}, "force": {"mean": [0.0] * 6, "std": [1.0] * 6},
             "actions": {"mean": [0.0] * 6, "std": [1.0] * 6},
             "actions_free": {"mean": [0.001] * 6, "std": [0.002] * 6},
             "actions_contact": {"mean": [0.0] * 6, "std": [0.0002] * 6}}
    norm = Normalizer(stats)
    force = torch.tensor([[0, 0, 0, 0, 0, 0], [0, 0, -5.0, 0, 0, 0]])
    assert in_contact(force).tolist() == [False, True]
    raw = torch.full((2, 3, 6), 0.0004)
    z = norm.normalize_actions(raw, force)
    assert z[0, 0, 0].item() == pytest.approx((0.0004 - 0.001) / 0.002)
    assert z[1, 0, 0].item() == pytest.approx(2.0)
    torch.testing.assert_close(norm.unnormalize_actions(z, force), raw)


def test_recipe_training_on_a_tiny_store_lowers_the_loss(tmp_path):
    from vla.pretrain import load_encoders, pretrain_encoders, store_stats
    from vla.token_cache import CachedFrames, cache_tokens
    from vla.train import TrainConfig, train

    store = _store(n=16)
    cfg = get_config("forceu-vla-tiny", frozen_encoders=True)
    pretrain_encoders(cfg, store, tmp_path / "enc", steps=2, batch_size=8, progress=False)
    probe = VLAModel(cfg, store_stats(store))
    load_encoders(probe, tmp_path / "enc")
    data = CachedFrames(store, cache_tokens(probe, store, progress=False))
    result = train(cfg, TrainConfig(steps=120, batch_size=16, lr=3e-3, warmup_steps=5, decay_steps=120,
                                    save_every=120), data, tmp_path / "run", stats=store_stats(store),
                   progress=False, prepare_model=lambda m: load_encoders(m, tmp_path / "enc"))
    assert np.mean(result.losses[-20:]) < 0.7 * np.mean(result.losses[:20])
    from vla.checkpoint import load_model

    model = load_model(result.checkpoint)  # the encoders are inside the checkpoint: images work at run time
    for name in ("vision", "us_encoder"):  # frozen: the trained checkpoint holds the pretrained encoders
        trained, pretrained = getattr(model, name).state_dict(), getattr(probe, name).state_dict()
        assert trained.keys() == pretrained.keys()
        for key in trained:
            torch.testing.assert_close(trained[key], pretrained[key], rtol=0, atol=0)


def test_checkpoint_controller_is_what_run_and_compare_use(tmp_path):
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.sweep.engine import Arm, natural_controller
    from vla.checkpoint import save_checkpoint

    path = tmp_path / "hyb"
    save_checkpoint(path, VLAModel(get_config("pi0-tiny", controller="hybrid")))
    assert json.loads((path / "config.json").read_text())["config"]["controller"] == "hybrid"
    assert default_controller(f"vla:{path}") == "hybrid" == natural_controller(f"vla:{path}")
    assert default_controller(make_policy(f"vla:{path}")) == "hybrid"
    assert Arm(f"vla:{path}", "hybrid").label == "vla:hyb"  # its own controller: no suffix
    assert Arm(f"vla:{path}", "position").label == "vla:hyb [position]"  # another one: a separately named arm
    from scenarios.cli import main

    code = main(["run", "--policy", f"vla:{path}", "--task", "1", "--subject", "0", "--max-duration", "0.5",
                 "--json", "--out", str(tmp_path / "out")])
    assert code == 0
    metrics = json.loads(next((tmp_path / "out").rglob("metrics.json")).read_text())
    found = metrics["controller"] if "controller" in metrics else metrics[0]["controller"]
    assert found == "hybrid"


def test_privileged_keys_never_reach_the_network(monkeypatch):
    import vla.policy as vp
    from controllers.scanners import keys as K
    from twin import spec

    seen = {}
    real = vp.observation_to_batch

    def spy(obs, device="cpu"):
        seen.update(obs)
        return real(obs, device)

    monkeypatch.setattr(vp, "observation_to_batch", spy)
    policy = vp.VLAPolicy(VLAModel(get_config("forceu-vla-tiny")))
    obs = {spec.WRIST_IMAGE: np.zeros((96, 96, 3), np.uint8), spec.SIDE_IMAGE: np.zeros((96, 96, 3), np.uint8),
           spec.ULTRASOUND: np.zeros((128, 128), np.uint8), spec.STATE: np.zeros(12, np.float32),
           spec.FORCE: np.zeros(6, np.float32), spec.PROMPT: "scan", K.STANDARD_PLANE: np.eye(4),
           K.T_BASE_TORSO: np.eye(4)}
    policy.infer(obs)
    assert seen and not any(k.startswith(spec.PRIVILEGED_PREFIX) for k in seen)
    assert not getattr(policy, "privileged", False)


def _frozen_checkpoint(path, name="forceu-vla-tiny", frozen=True, stats=None):
    from vla.checkpoint import save_checkpoint

    torch.manual_seed(3)
    save_checkpoint(path, VLAModel(get_config(name, frozen_encoders=frozen), stats))
    return path


def test_encoders_exported_from_a_checkpoint_are_its_own(tmp_path):
    from vla.checkpoint import load_model
    from vla.pretrain import PretrainError, export_encoders, load_encoders, pretrain_encoders, same_encoders

    ckpt = _frozen_checkpoint(tmp_path / "ckpt")
    export_encoders(ckpt, tmp_path / "enc")
    assert same_encoders(ckpt, tmp_path / "enc")
    fresh = VLAModel(get_config("forceu-vla-tiny"))
    load_encoders(fresh, tmp_path / "enc")
    inside = load_model(ckpt)
    for name in ("vision", "us_encoder"):
        for key, value in getattr(inside, name).state_dict().items():
            torch.testing.assert_close(getattr(fresh, name).state_dict()[key], value, rtol=0, atol=0)
    pretrain_encoders(get_config("forceu-vla-tiny"), _store(), tmp_path / "other", steps=1, batch_size=8,
                      progress=False)
    assert not same_encoders(ckpt, tmp_path / "other")
    with pytest.raises(PretrainError, match="us_encoder"):  # pi0 has no ultrasound encoder to export
        export_encoders(_frozen_checkpoint(tmp_path / "pi0", "pi0-tiny"), tmp_path / "enc-pi0")
    with pytest.raises(PretrainError, match="frozen_encoders"):
        export_encoders(_frozen_checkpoint(tmp_path / "trained", frozen=False), tmp_path / "enc-trained")


def test_a_run_continued_from_a_checkpoint_keeps_its_encoders_and_normalisation(tmp_path):
    """`forceu train --encoders-from CKPT --init-from CKPT`: the tokens come from CKPT's own encoders and the
    statistics stay CKPT's (its weights were learned with both); foreign encoders in DIR are refused."""
    from scenarios.cli import main
    from scenarios.dataset.collect import CollectConfig, collect
    from vla.checkpoint import load_model, resolve_checkpoint
    from vla.normalize import identity_stats
    from vla.pretrain import pretrain_encoders

    collect(CollectConfig(out=tmp_path / "demos", source="synthetic:frames=20-30", subjects=(0,), tasks=(1,),
                          repetitions=2, workers=1, progress=False))
    stats = identity_stats(12, 6, 6)
    for key in ("actions", "actions_free", "actions_contact"):
        stats[key] = {"mean": [0.001] * 6, "std": [0.003] * 6}
    ckpt = _frozen_checkpoint(tmp_path / "ckpt", stats=stats)
    base = ["train", "--config", "forceu-vla-tiny", "--data", str(tmp_path / "demos"), "--init-from", str(ckpt),
            "--encoders-from", str(ckpt), "--steps", "2", "--batch-size", "4", "--warmup-steps", "1",
            "--no-progress"]
    assert main(base + ["--encoders", str(tmp_path / "enc"), "--out", str(tmp_path / "run")]) == 0
    learner, continued = load_model(ckpt), load_model(tmp_path / "run")
    for key, value in learner.vision.state_dict().items():
        torch.testing.assert_close(continued.vision.state_dict()[key], value, rtol=0, atol=0)
    saved = json.loads((resolve_checkpoint(tmp_path / "run") / "stats.json").read_text())
    assert saved["actions"] == learner.stats["actions"] and saved["actions"]["std"] == [0.003] * 6
    pretrain_encoders(get_config("forceu-vla-tiny"), _store(), tmp_path / "other", steps=1, batch_size=8,
                      progress=False)
    assert main(base + ["--encoders", str(tmp_path / "other"), "--out", str(tmp_path / "run2")]) == 2


def test_encoders_pretrain_on_every_training_subject_and_no_other():
    """The wider pool (20-99) is training data too; validation (10-19) and held-out (>= 100) frames never are."""
    from scenarios.commands.train import pretraining_frames
    from twin.errors import UsageError

    store = _store(n=40)
    store.subjects[:] = np.repeat([3, 12, 27, 101, 73], 8)
    kept = pretraining_frames(store)
    assert sorted(set(kept.subjects.tolist())) == [3, 27, 73] and len(kept) == 24
    assert np.array_equal(kept.state, store.state[np.isin(store.subjects, [3, 27, 73])])
    assert len(kept.prompts) == 24
    # several roots' stores: the same rows as their concatenation, episodes numbered one after the other
    from vla.token_cache import concat_stores

    a, b = _store(n=16, seed=1), _store(n=24, seed=2)
    a.subjects[:], b.subjects[:] = np.repeat([12, 5], 8), np.repeat([101, 60, 33], 8)
    joined, together = pretraining_frames([a, b]), pretraining_frames(concat_stores([a, b]))
    assert sorted(set(joined.subjects.tolist())) == [5, 33, 60] and len(joined) == 24
    for name in ("wrist", "ultrasound", "state", "actions", "stage", "goal_pose", "episode", "subjects"):
        np.testing.assert_array_equal(getattr(joined, name), getattr(together, name), err_msg=name)
    assert joined.prompts == together.prompts
    store.subjects[:] = 15
    pool = re.escape(f"({training_pool()})")  # the pool's ranges as every message formats them
    with pytest.raises(UsageError, match=f"no frame of a training subject {pool}.*subjects found: \\[15\\]"):
        pretraining_frames(store)
