"""``us_history``: the B-mode frame of the previous chunk request joins the model's input (a documented deviation)."""

import json

import numpy as np
import pytest
import torch

from twin import spec
from vla.config import get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.token_cache import CachedFrames, previous_rows

HISTORY_PRESETS = ("forceu-vla", "pi0.5+us", "pi0+us+f")  # FUSFM with SAMM, prefix tokens, FUSFM on pi0


def _model(name: str, seed: int = 0, **overrides) -> VLAModel:
    torch.manual_seed(seed)
    model = VLAModel(get_config(name, size="tiny", us_history=True, **overrides))
    with torch.no_grad():  # away from the zero-initialised gates, so that every branch contributes
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


def _with_previous(batch):
    return {**batch, "ultrasound_prev": torch.flip(batch["ultrasound"], dims=[1])}


def test_previous_rows_stay_inside_each_episode():
    episode = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    assert previous_rows(episode, 2).tolist() == [0, 0, 0, 3, 3, 5, 5, 5, 6]
    assert previous_rows(episode, 1).tolist() == [0, 0, 1, 3, 3, 5, 5, 6, 7]
    assert previous_rows(np.array([], int), 2).tolist() == []


def test_the_config_needs_an_ultrasound_input_and_the_prefix_grows_only_for_prefix_tokens():
    with pytest.raises(ValueError, match="us_history=True needs an ultrasound input"):
        get_config("pi0.5", us_history=True)
    plain, hist = get_config("pi0.5+us"), get_config("pi0.5+us", us_history=True)
    assert hist.prefix_len == plain.prefix_len + plain.us_tokens
    assert get_config("forceu-vla", us_history=True).prefix_len == get_config("forceu-vla").prefix_len
    assert VLAModel(get_config("pi0.5+us-tiny", us_history=True)).prefix_pos.shape[1] == \
        get_config("pi0.5+us-tiny", us_history=True).prefix_len


@pytest.mark.parametrize("name", HISTORY_PRESETS)
def test_every_parameter_learns_and_the_previous_frame_changes_the_prediction(name, batch):
    model = _model(name)
    loss, _ = model.compute_loss(_with_previous(batch), generator=torch.Generator().manual_seed(0))
    loss.backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or torch.count_nonzero(p.grad) == 0]
    assert dead == []
    noise = torch.randn(4, model.config.horizon, 6, generator=torch.Generator().manual_seed(1))
    model.eval()
    same = model.sample_actions({**batch, "ultrasound_prev": batch["ultrasound"]}, noise=noise)
    other = model.sample_actions(_with_previous(batch), noise=noise)
    assert not torch.allclose(same, other)
    with pytest.raises(KeyError, match="ultrasound_prev"):
        model.sample_actions(batch, noise=noise)


def test_cached_previous_tokens_equal_the_encoded_previous_image(batch):
    model = _model("forceu-vla").eval()
    with torch.no_grad():
        prev = model.us_encoder(torch.flip(batch["ultrasound"], dims=[1]))
    noise = torch.randn(4, model.config.horizon, 6, generator=torch.Generator().manual_seed(1))
    a = model.sample_actions(_with_previous(batch), noise=noise)
    b = model.sample_actions({**batch, "us_tokens_prev": prev}, noise=noise)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


def test_cached_frames_give_the_tokens_of_the_frame_replan_steps_earlier():
    from vla.pretrain import FrameStore

    n = 6
    episode = np.array([0, 0, 0, 0, 1, 1])
    zeros = lambda *shape: np.zeros(shape, np.float32)  # noqa: E731
    store = FrameStore(wrist=np.zeros((n, 2, 2, 3), np.uint8), side=np.zeros((n, 2, 2, 3), np.uint8),
                       ultrasound=np.zeros((n, 2, 2), np.uint8), state=zeros(n, 12), force=zeros(n, 6),
                       actions=zeros(n, 10, 6), action_is_pad=np.zeros((n, 10), bool), stage=np.zeros(n, np.int64),
                       prompts=["scan"] * n, goal_pose=zeros(n, 6), episode=episode, subjects=np.zeros(n, int))
    tokens = {"camera_tokens": torch.zeros(n, 2, 1, 4), "us_tokens": torch.arange(n, dtype=torch.float32)[:, None,
                                                                                                         None]}
    data = CachedFrames(store, tokens, history_offset=2)
    assert [float(data[i]["us_tokens_prev"]) for i in range(n)] == [0, 0, 0, 1, 4, 4]
    assert "us_tokens_prev" not in CachedFrames(store, tokens)[3]
    with pytest.raises(ValueError, match="us_tokens"):
        CachedFrames(store, {"camera_tokens": tokens["camera_tokens"]}, history_offset=2)


def test_the_policy_feeds_the_previous_requests_frame_and_forgets_it_on_reset(monkeypatch):
    from vla.bench import _observation

    model = _model("forceu-vla").eval()
    policy = VLAPolicy(model, trace=False)
    seen = []
    real = model.sample_actions

    def spy(batch, **kwargs):
        seen.append((batch["ultrasound"][0].clone(), batch["ultrasound_prev"][0].clone()))
        return real(batch, **kwargs)

    monkeypatch.setattr(model, "sample_actions", spy)
    frames = [_observation(model.config, k) for k in range(3)]
    for obs in frames:
        policy.infer(obs)
    policy.reset()
    policy.infer(frames[2])
    us = [torch.from_numpy(np.asarray(o["observation/ultrasound"])) for o in frames]
    assert not torch.equal(us[0], us[1])
    assert torch.equal(seen[0][1], us[0])  # the first request sees its own frame as the previous one
    assert torch.equal(seen[1][1], us[0]) and torch.equal(seen[2][1], us[1])
    assert torch.equal(seen[3][1], us[2])  # after reset: the episode starts afresh
    with pytest.raises(spec.SpecError):  # a refused observation does not become the previous frame
        policy.infer({**frames[1], "observation/ultrasound": np.zeros((8, 8), np.uint8)})
    policy.infer(frames[0])
    assert torch.equal(seen[4][1], us[2])


def test_traced_history_chunks_equal_eager_ones():
    from vla.bench import _observation

    model = _model("forceu-vla").eval()
    eager, traced = VLAPolicy(model, seed=3, trace=False), VLAPolicy(model, seed=3)
    for k in range(3):
        obs = _observation(model.config, k)
        assert np.array_equal(eager.infer(obs)["actions"], traced.infer(obs)["actions"])
    assert traced._prefix.failed is None and len(traced._prefix._traces) == 1


def test_another_replan_interval_is_refused():
    model = _model("forceu-vla").eval()
    with pytest.raises(ValueError, match="re-plan every 2 steps"):
        VLAPolicy(model, trace=False, replan_steps=1)
    assert VLAPolicy(model, trace=False, replan_steps=2).replan_steps == 2


def _demos_and_checkpoint(tmp_path):
    """A tiny synthetic dataset and a tiny forceu-vla checkpoint with frozen encoders (without the history)."""
    from scenarios.dataset.collect import CollectConfig, collect
    from vla.checkpoint import save_checkpoint

    collect(CollectConfig(out=tmp_path / "demos", source="synthetic:frames=20-30", subjects=(0,), tasks=(1,),
                          repetitions=2, workers=1, progress=False))
    torch.manual_seed(3)
    ckpt = tmp_path / "ckpt"
    save_checkpoint(ckpt, VLAModel(get_config("forceu-vla-tiny", frozen_encoders=True)))
    return ckpt


def test_forceu_train_adds_the_history_to_a_checkpoint_without_it(tmp_path, capsys):
    from scenarios.cli import main
    from vla.checkpoint import load_model

    ckpt = _demos_and_checkpoint(tmp_path)
    base = ["train", "--config", "forceu-vla-tiny", "--data", str(tmp_path / "demos"), "--init-from", str(ckpt),
            "--encoders-from", str(ckpt), "--encoders", str(tmp_path / "enc"), "--steps", "1", "--batch-size", "4",
            "--warmup-steps", "1", "--lr", "1e-12", "--no-progress"]
    assert main(["train", "--config", "forceu-vla-tiny", "--out", str(tmp_path / "x"), "--us-history"]) == 2
    assert "--us-history needs --encoders" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "run"), "--us-history"]) == 0
    before, after = load_model(ckpt), load_model(tmp_path / "run")
    assert after.config.us_history and not before.config.us_history
    assert json.loads((tmp_path / "run" / "checkpoints").joinpath("00000001", "config.json").read_text()
                      )["config"]["us_history"] is True
    for key, value in before.state_dict().items():  # a learning rate of 1e-12: every old weight as it was
        torch.testing.assert_close(after.state_dict()[key], value, rtol=0, atol=1e-9)
    # the other way round is refused with the fix named
    assert main(base[:base.index("--init-from") + 1] + [str(tmp_path / "run")] + base[base.index("--init-from") + 2:]
                + ["--out", str(tmp_path / "run2")]) == 2
    assert "add --us-history" in capsys.readouterr().err


def test_a_longer_history_gap_feeds_the_request_that_many_steps_earlier(monkeypatch):
    """``us_history_gap=6`` with re-planning every 2 steps: request c sees request c - 3's frame (the episode's first
    before that), the token cache gives the row 6 steps earlier, and the config refuses a gap the policy is never
    asked at."""
    from vla.bench import _observation

    model = _model("forceu-vla", us_history_gap=6).eval()
    assert model.config.history_steps == 6 and _model("forceu-vla").config.history_steps == 2
    policy = VLAPolicy(model, trace=False)
    seen = []
    real = model.sample_actions
    monkeypatch.setattr(model, "sample_actions", lambda batch, **kw: seen.append(batch["ultrasound_prev"][0].clone())
                        or real(batch, **kw))
    frames = [_observation(model.config, k) for k in range(6)]
    for obs in frames:
        policy.infer(obs)
    us = [torch.from_numpy(np.asarray(o["observation/ultrasound"])) for o in frames]
    assert all(not torch.equal(us[0], u) for u in us[1:])
    assert [next(j for j, u in enumerate(us) if torch.equal(s, u)) for s in seen] == [0, 0, 0, 0, 1, 2]
    policy.reset()
    policy.infer(frames[5])
    assert torch.equal(seen[-1], us[5])
    for bad, match in ((dict(us_history_gap=3), "multiple of replan_steps"), (dict(us_history_gap=-2), ">= 0")):
        with pytest.raises(ValueError, match=match):
            get_config("forceu-vla", size="tiny", us_history=True, **bad)
    with pytest.raises(ValueError, match="needs us_history=True"):
        get_config("forceu-vla", size="tiny", us_history_gap=4)


def test_forceu_train_records_the_history_gap_and_refuses_it_alone(tmp_path, capsys):
    from scenarios.cli import main
    from vla.checkpoint import load_config

    ckpt = _demos_and_checkpoint(tmp_path)
    base = ["train", "--config", "forceu-vla-tiny", "--data", str(tmp_path / "demos"), "--encoders-from", str(ckpt),
            "--encoders", str(tmp_path / "enc"), "--steps", "1", "--batch-size", "4", "--warmup-steps", "1",
            "--no-progress"]
    assert main(base + ["--out", str(tmp_path / "x"), "--us-history-gap", "8"]) == 2
    assert "--us-history-gap needs --us-history" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "bad"), "--us-history", "--us-history-gap", "5"]) == 2
    assert "multiple of replan_steps" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "run"), "--us-history", "--us-history-gap", "8"]) == 0
    config = load_config(tmp_path / "run")
    assert config.us_history and config.us_history_gap == 8 and config.history_steps == 8
