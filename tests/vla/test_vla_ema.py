"""The moving average of the weights: the update rule, its checkpoints (average for inference, training weights
beside it) and exact resume."""

import pytest
import torch
from safetensors.torch import load_file

from vla.checkpoint import ONLINE, WEIGHTS, load_model, load_online_weights
from vla.config import get_config
from vla.ema import WeightEMA
from vla.train import TrainConfig, TrainError, train


def test_the_average_equals_a_hand_computed_one_on_a_tiny_model():
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    model.register_buffer("count", torch.tensor(0))  # integer buffers are copied, not averaged
    decay = 0.9
    ema = WeightEMA(model, decay)
    history = [model.weight.detach().clone()]
    for k in range(3):
        with torch.no_grad():
            model.weight.add_(torch.full_like(model.weight, 1.0 + k))
            model.count.add_(1)
        history.append(model.weight.detach().clone())
        ema.update(model)
    w0, w1, w2, w3 = history
    by_hand = decay ** 3 * w0 + decay ** 2 * (1 - decay) * w1 + decay * (1 - decay) * w2 + (1 - decay) * w3
    torch.testing.assert_close(ema.state_dict()["weight"], by_hand, rtol=0, atol=1e-6)
    assert int(ema.state_dict()["count"]) == 3
    assert not torch.allclose(ema.state_dict()["weight"], model.weight)  # the model keeps its own weights


@pytest.mark.parametrize("bad", [0.0, 1.0, 1.5, -0.1, float("nan"), True])
def test_a_decay_outside_zero_one_is_refused(bad):
    with pytest.raises(TrainError, match=r"ema_decay=.*\(0, 1\)"):
        TrainConfig(steps=2, ema_decay=bad)


def test_checkpoints_hold_the_average_and_resume_exactly(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    settings = dict(batch_size=4, warmup_steps=2, save_every=100, device="cpu", ema_decay=0.5)
    first = train(cfg, TrainConfig(steps=2, **settings), synthetic, tmp_path / "a", progress=False)
    online_2 = load_online_weights(first.checkpoint)
    average_2 = load_file(str(first.checkpoint / WEIGHTS))
    assert online_2 is not None and (first.checkpoint / ONLINE).is_file()
    key = "action_out_proj.weight"
    assert not torch.equal(online_2[key], average_2[key])  # the average lags the training weights
    resumed = train(None, TrainConfig(steps=4, **settings), synthetic, tmp_path / "a", resume=True, progress=False)
    straight = train(cfg, TrainConfig(steps=4, **{**settings, "save_every": 1, "keep_last": 10}), synthetic,
                     tmp_path / "b", progress=False)
    assert resumed.losses == straight.losses[2:]  # the training weights continued exactly
    a, b = load_model(resumed.checkpoint).state_dict(), load_model(straight.checkpoint).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # and so did their average
    # the inference weights are the average of the steps' training weights, by hand: with decay 0.5,
    # average_4 = 0.5 average_3 + 0.5 w_4 = 0.25 average_2 + 0.25 w_3 + 0.5 w_4
    steps = sorted((tmp_path / "b" / "checkpoints").iterdir())
    online = [load_online_weights(p)[key] for p in steps]
    by_hand = 0.25 * average_2[key] + 0.25 * online[2] + 0.5 * online[3]
    torch.testing.assert_close(b[key], by_hand, rtol=0, atol=1e-6)
    plain = train(cfg, TrainConfig(steps=4, **{**settings, "ema_decay": None}), synthetic, tmp_path / "c",
                  progress=False)
    assert load_online_weights(plain.checkpoint) is None  # no averaging: the weights are the training weights
    assert torch.equal(online[3], load_model(plain.checkpoint).state_dict()[key])  # the same training path


def test_a_run_without_averaging_resumes_as_before(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    settings = dict(batch_size=4, warmup_steps=2, save_every=100, device="cpu")
    train(cfg, TrainConfig(steps=1, **settings), synthetic, tmp_path / "a", progress=False)
    out = train(None, TrainConfig(steps=2, **settings), synthetic, tmp_path / "a", resume=True, progress=False)
    assert out.step == 2 and load_online_weights(out.checkpoint) is None
