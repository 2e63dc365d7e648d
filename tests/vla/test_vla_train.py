"""Training: exact resume, fitting a small batch, and the `forceu train` command on synthetic data."""

import json

import pytest
import torch

from scenarios import cli
from vla.checkpoint import list_checkpoints, load_model
from vla.config import get_config
from vla.data import collate
from vla.model import VLAModel
from vla.normalize import compute_stats
from vla.synthetic import SyntheticScans
from vla.train import TrainConfig, TrainError, train


def _weights(path):
    return load_model(path).state_dict()


def test_two_steps_then_resume_equals_four_steps(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    settings = dict(batch_size=4, warmup_steps=2, save_every=100, device="cpu")
    first = train(cfg, TrainConfig(steps=2, **settings), synthetic, tmp_path / "a", progress=False)
    assert first.step == 2
    resumed = train(None, TrainConfig(steps=4, **settings), synthetic, tmp_path / "a", resume=True,
                    progress=False)
    straight = train(cfg, TrainConfig(steps=4, **settings), synthetic, tmp_path / "b", progress=False)
    assert resumed.step == straight.step == 4
    assert resumed.losses == straight.losses[2:]  # identical losses at steps 3 and 4
    a, b = _weights(resumed.checkpoint), _weights(straight.checkpoint)
    assert set(a) == set(b)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["action_out_proj.weight"], _weights(first.checkpoint)["action_out_proj.weight"])
    log = [json.loads(line) for line in (tmp_path / "a" / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [1, 2, 3, 4]


def test_resume_without_checkpoint_and_horizon_mismatch(tmp_path, synthetic):
    with pytest.raises(TrainError, match="nothing to resume"):
        train(None, TrainConfig(steps=2), synthetic, tmp_path / "none", resume=True, progress=False)
    with pytest.raises(TrainError, match="horizon=16"):
        train(get_config("pi0-tiny", horizon=16), TrainConfig(steps=1), synthetic, tmp_path / "h", progress=False)


def test_bf16_autocast_trains(tmp_path, synthetic):
    result = train(get_config("forcevla-tiny"), TrainConfig(steps=2, batch_size=2, bf16=True, device="cpu"),
                   synthetic, tmp_path / "bf16", progress=False)
    assert result.step == 2 and all(0.05 < loss < 20.0 for loss in result.losses)
    assert load_model(result.checkpoint).action_out_proj.weight.dtype == torch.float32


def test_tiny_model_fits_a_small_batch():
    """The flow-matching loss on 8 fixed items (fixed evaluation noise and times) falls by at least 90 %."""
    data = SyntheticScans(8, seed=3)
    batch = collate([data[i] for i in range(8)])
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(data))
    gen = torch.Generator().manual_seed(1)
    repeat = {k: (v.repeat(4, *[1] * (v.dim() - 1)) if torch.is_tensor(v) else v * 4) for k, v in batch.items()}
    noise = torch.randn(32, 10, 6, generator=gen)
    time = torch.rand(32, generator=gen).pow(1 / 1.5) * 0.999 + 0.001  # the training distribution Beta(1.5, 1)

    def evaluate():
        with torch.no_grad():
            return float(model.compute_loss(repeat, noise=noise, time=time)[1]["action"])

    schedule = TrainConfig(steps=300, lr=3e-3, warmup_steps=20, decay_steps=300, final_lr_ratio=0.1)
    optimizer = torch.optim.AdamW(model.parameters(), lr=schedule.lr, weight_decay=0.0)
    initial = evaluate()
    for step in range(schedule.steps):
        for group in optimizer.param_groups:
            group["lr"] = schedule.lr_at(step)
        loss, _ = model.compute_loss(batch, generator=gen)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    final = evaluate()
    assert initial > 1.0
    assert final <= 0.1 * initial, (initial, final)


def test_forceu_train_cli_on_synthetic_data(tmp_path, capsys):
    out = tmp_path / "run"
    common = ["--out", str(out), "--batch-size", "2", "--synthetic-items", "8", "--no-progress", "--json"]
    assert cli.main(["train", "--config", "pi0.5+us+f-tiny", "--steps", "2", *common]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["step"] == 2 and first["preset"] == "pi0.5+us+f" and first["size"] == "tiny"
    assert first["data"].startswith("synthetic")
    assert cli.main(["train", "--resume", "--steps", "3", *common]) == 0
    resumed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert resumed["step"] == 3
    assert [p.name for p in list_checkpoints(out)] == ["00000002", "00000003"]
    assert load_model(out).config == get_config("pi0.5+us+f-tiny")
    # errors: a wrong name, an occupied run folder, a dataset loader that does not exist yet
    assert cli.main(["train", "--config", "pi0.55", *common]) == 2
    assert "Did you mean 'pi0.5'" in capsys.readouterr().err
    assert cli.main(["train", "--config", "pi0-tiny", "--steps", "1", *common]) == 2
    assert "already has checkpoints" in capsys.readouterr().err
    try:
        import vla.lerobot_loader  # noqa: F401
    except ModuleNotFoundError:
        assert cli.main(["train", "--config", "pi0-tiny", "--data", str(tmp_path), "--out",
                         str(tmp_path / "other"), "--steps", "1"]) == 2
        assert "vla.lerobot_loader" in capsys.readouterr().err


def test_forceu_train_on_a_collected_lerobot_dataset(tmp_path, capsys):
    collect_module = pytest.importorskip("scenarios.dataset.collect")
    pytest.importorskip("vla.lerobot_loader")
    collect_module.collect(collect_module.CollectConfig(
        out=tmp_path / "data", episodes=3, fmt="v3", source="synthetic:frames=12-16,fail_rate=0.0", workers=1,
        progress=False))
    args = ["train", "--config", "forceu-vla-tiny", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run"),
            "--steps", "2", "--batch-size", "2", "--no-progress", "--json"]
    assert cli.main(args) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 2 and summary["data"] == str(tmp_path / "data")
    stats = load_model(tmp_path / "run").stats
    assert len(stats["state"]["mean"]) == 12 and len(stats["actions"]["std"]) == 6
