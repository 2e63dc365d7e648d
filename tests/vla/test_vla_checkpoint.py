"""Checkpoints round-trip exactly, and every kind of damage gives a CheckpointError naming the problem."""

import json
import shutil

import numpy as np
import pytest
import torch

from twin import spec
from vla.checkpoint import CheckpointError, load_model, save_checkpoint
from vla.config import get_config
from vla.data import OBS_TO_BATCH
from vla.model import VLAModel
from vla.normalize import compute_stats
from vla.policy import VLAPolicy


@pytest.fixture(scope="module")
def saved(tmp_path_factory, synthetic):
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(synthetic)).eval()
    folder = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "model", model)
    return model, folder


def _copy(folder, tmp_path):
    return shutil.copytree(folder, tmp_path / "copy")


def test_save_load_gives_identical_outputs(saved, batch):
    model, folder = saved
    loaded = load_model(folder)
    noise = torch.randn(4, 10, 6, generator=torch.Generator().manual_seed(7))
    before = model.sample_actions(batch, noise=noise)
    after = loaded.sample_actions(batch, noise=noise)
    assert torch.equal(before, after)  # atol 0
    assert float((before - after).abs().max()) == 0.0
    assert loaded.stats == model.stats


def test_policy_from_checkpoint_infers_a_chunk(saved, synthetic):
    _, folder = saved
    policy = VLAPolicy.from_checkpoint(folder, device="cpu")
    obs = {key: synthetic[3][item_key] for key, item_key in OBS_TO_BATCH.items()}
    obs["privileged/true_plane"] = np.zeros(3)  # dropped before the model sees the observation
    first = policy.infer(obs)["actions"]
    assert first.shape == (10, 6) and first.dtype == np.float32
    assert spec.check_action({"actions": first}).shape == (10, 6)
    second = policy.infer(obs)["actions"]
    assert not np.array_equal(first, second)  # fresh noise per chunk
    policy.reset()
    assert np.array_equal(policy.infer(obs)["actions"], first)  # reset replays the episode
    with pytest.raises(spec.SpecError, match="observation/ultrasound"):
        policy.infer({**obs, spec.ULTRASOUND: np.zeros((64, 64), np.uint8)})
    policy.reset()
    with pytest.raises(spec.SpecError, match="observation/ultrasound"):
        policy.infer({**obs, spec.ULTRASOUND: np.zeros((64, 64), np.uint8)})
    assert np.array_equal(policy.infer(obs)["actions"], first)  # the refused call drew no noise


def test_a_run_folder_resolves_to_its_latest_checkpoint(saved, tmp_path):
    model, folder = saved
    run = tmp_path / "run"
    for step in (2, 10):
        save_checkpoint(run / "checkpoints" / f"{step:08d}", model)
    assert load_model(run).config == model.config


def test_missing_path_and_missing_files(saved, tmp_path):
    _, folder = saved
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="neither a checkpoint folder"):
        load_model(tmp_path / "empty")
    for name in ("model.safetensors", "stats.json", "config.json"):
        copy = shutil.copytree(folder, tmp_path / f"no-{name}")
        (copy / name).unlink()
        with pytest.raises(CheckpointError, match=name.replace(".", r"\.")):
            load_model(copy)


def test_bad_json_and_unknown_preset(saved, tmp_path):
    _, folder = saved
    copy = _copy(folder, tmp_path)
    (copy / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_model(copy)
    meta = json.loads((folder / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps({**meta, "preset": "pi7"}))
    with pytest.raises(CheckpointError, match="unknown VLA preset 'pi7'"):
        load_model(copy)
    (copy / "config.json").write_text(json.dumps({**meta, "config": {**meta["config"], "wings": 2}}))
    with pytest.raises(CheckpointError, match="unknown VLAConfig fields"):
        load_model(copy)
    (copy / "config.json").write_text(json.dumps({**meta, "format": "something-else"}))
    with pytest.raises(CheckpointError, match="is not a forceu-vla config"):
        load_model(copy)


def test_shape_mismatch_and_missing_keys(saved, tmp_path):
    _, folder = saved
    copy = _copy(folder, tmp_path)
    meta = json.loads((folder / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps({**meta, "config": {**meta["config"], "horizon": 12}}))
    with pytest.raises(CheckpointError, match="shape mismatch on key 'action_pos'"):
        load_model(copy)
    (copy / "config.json").write_text(json.dumps({**meta, "preset": "pi0",
                                                   "config": {**meta["config"], "base": "pi0"}}))
    with pytest.raises(CheckpointError, match="missing keys .*state_proj"):
        load_model(copy)


def test_corrupted_weights_and_stats(saved, tmp_path):
    _, folder = saved
    copy = _copy(folder, tmp_path)
    data = (copy / "model.safetensors").read_bytes()
    (copy / "model.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cannot read weights"):
        load_model(copy)
    shutil.copy(folder / "model.safetensors", copy / "model.safetensors")
    stats = json.loads((folder / "stats.json").read_text())
    stats["force"]["mean"] = stats["force"]["mean"][:3]
    (copy / "stats.json").write_text(json.dumps(stats))
    with pytest.raises(CheckpointError, match="force.mean has 3 values, expected 6"):
        load_model(copy)


def test_nan_weights_are_refused_at_load(saved, tmp_path):
    from safetensors.torch import load_file, save_file

    _, folder = saved
    copy = _copy(folder, tmp_path)
    weights = load_file(str(copy / "model.safetensors"))
    key = sorted(k for k, t in weights.items() if t.is_floating_point())[0]
    weights[key] = weights[key].clone()
    weights[key].view(-1)[0] = float("nan")
    save_file(weights, str(copy / "model.safetensors"))
    with pytest.raises(CheckpointError, match=f"hold NaN or inf in 1 tensors \\({key}\\)"):
        load_model(copy)
