"""Every preset builds (tiny size), gives the right shapes, and lacks exactly the modules it ablates."""

import pytest
import torch

from twin.spec import UnknownNameError
from vla.config import PRESET_NAMES, config_names, get_config
from vla.model import VLAModel

# preset -> module prefixes that must exist / must not exist
MODULES = ("us_encoder.", "fusfm.", "samm.", "force_proj.", "moe.", "state_proj.", "adarms.",
           "action_time_mlp_in.")
EXPECTED = {
    "pi0": {"state_proj.", "action_time_mlp_in."},
    "pi0+us": {"state_proj.", "action_time_mlp_in.", "us_encoder."},
    "pi0+us+f": {"state_proj.", "action_time_mlp_in.", "us_encoder.", "fusfm.", "force_proj."},
    "pi0+us+f+s": {"state_proj.", "action_time_mlp_in.", "us_encoder.", "fusfm.", "force_proj.", "samm."},
    "pi0.5": {"adarms."},
    "pi0.5+us": {"adarms.", "us_encoder."},
    "pi0.5+us+f": {"adarms.", "us_encoder.", "fusfm.", "force_proj."},
    "forceu-vla": {"adarms.", "us_encoder.", "fusfm.", "force_proj.", "samm."},
    "forcevla": {"state_proj.", "action_time_mlp_in.", "force_proj.", "moe."},
}


def test_every_preset_is_listed():
    assert set(EXPECTED) == set(PRESET_NAMES)
    assert len(config_names()) == 2 * len(PRESET_NAMES)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_shapes_of_every_tiny_preset(name, batch):
    torch.manual_seed(0)
    model = VLAModel(get_config(name, size="tiny"))
    loss, parts = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
    assert loss.shape == () and torch.isfinite(loss)
    assert 0.2 < float(parts["action"]) < 20.0  # untrained: about var(noise) + var(actions) ~ 2
    actions = model.sample_actions(batch, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (4, 10, 6) and actions.dtype == torch.float32
    assert torch.isfinite(actions).all()
    cache = model.encode_prefix(batch)
    assert len(cache.kv) == model.config.depth
    assert cache.kv[0][0].shape[2] == model.prefix_pos.shape[1]  # keys over every prefix token
    if model.config.uses_last_prefix_tokens:
        assert cache.fused.shape == (4, 10, model.config.expert_width)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_ablation_presets_lack_the_parameters_they_ablate(name):
    params = [n for n, _ in VLAModel(get_config(name, size="tiny")).named_parameters()]
    present = {m for m in MODULES if any(p.startswith(m) for p in params)}
    assert present == EXPECTED[name]
    if "samm." in present:
        assert {"samm.tau_raw", "samm.gamma_raw"} <= set(params)


def test_prefix_modes_change_the_prefix_length():
    lengths = {n: VLAModel(get_config(n, size="tiny")).prefix_pos.shape[1] for n in ("pi0", "pi0+us", "pi0.5")}
    cfg = get_config("pi0", size="tiny")
    assert lengths["pi0"] == cfg.max_prompt_tokens + 2 * cfg.camera_tokens == 12 + 2 * 36
    assert lengths["pi0+us"] == lengths["pi0"] + cfg.us_tokens == lengths["pi0"] + 16
    assert lengths["pi0.5"] == lengths["pi0"] + 13  # [STATE] + 12 state bins in the prompt


def test_names_sizes_and_overrides():
    assert get_config("pi0-tiny") == get_config("pi0", size="tiny")
    assert get_config("forceu-vla").horizon == 10
    assert get_config("forceu-vla", horizon=16).horizon == 16
    with pytest.raises(UnknownNameError, match="Did you mean 'pi0.5'"):
        get_config("pi05")
    with pytest.raises(UnknownNameError, match="size"):
        get_config("pi0", size="huge")
    with pytest.raises(ValueError, match="unknown VLAConfig fields"):
        get_config("pi0", hidden=3)
    with pytest.raises(ValueError, match="samm=True needs"):
        get_config("pi0", samm=True)
    with pytest.raises(Exception):
        get_config("pi0").horizon = 3  # frozen


def test_default_size_is_cpu_sized():
    params = sum(p.numel() for p in VLAModel(get_config("forceu-vla")).parameters())
    assert 0.5e6 < params < 2.5e6  # small enough to train on CPU cores (docs/vla.md times its steps)


@pytest.mark.parametrize("name", ["forceu-vla", "pi0", "forcevla"])
def test_prefix_runs_once_per_chunk_and_the_expert_once_per_euler_step(name, batch):
    model = VLAModel(get_config(name, size="tiny")).eval()
    calls = {"trunk": 0, "vision": 0, "expert": 0}
    model.trunk.register_forward_hook(lambda *_: calls.__setitem__("trunk", calls["trunk"] + 1))
    model.vision.register_forward_hook(lambda *_: calls.__setitem__("vision", calls["vision"] + 1))
    model.expert_blocks[0].register_forward_hook(lambda *_: calls.__setitem__("expert", calls["expert"] + 1))
    model.sample_actions(batch, generator=torch.Generator().manual_seed(0))
    assert calls == {"trunk": 1, "vision": 1, "expert": 10}
