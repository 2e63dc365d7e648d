"""TrainConfig.lr_scales / forceu train --lr-scale: named parameters at a multiple of the scheduled lr (issue 32,
for a zero-initialised input projection in a fine-tune); default off, the optimiser's groups as before."""

import pytest
import torch

from scenarios.commands.train import lr_scales
from twin.errors import UsageError
from vla.checkpoint import load_model
from vla.config import get_config
from vla.model import VLAModel
from vla.train import TrainConfig, TrainError, _param_groups, train


def test_without_scales_the_two_groups_of_before():
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"))
    groups = _param_groups(model, 1e-4)
    assert [g["weight_decay"] for g in groups] == [1e-4, 0.0] and all("lr_scale" not in g for g in groups)
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert [id(p) for g in groups for p in g["params"]] == [id(p) for p in trainable if p.dim() >= 2] + \
        [id(p) for p in trainable if p.dim() < 2]


def test_a_scaled_prefix_gets_its_own_groups_and_a_typo_is_refused():
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"))
    groups = _param_groups(model, 1e-4, (("action_out_proj", 10.0),))
    scaled = [g for g in groups if g.get("lr_scale") == 10.0]
    names = {id(p): n for n, p in model.named_parameters()}
    assert sorted(names[id(p)] for g in scaled for p in g["params"]) == ["action_out_proj.bias",
                                                                       "action_out_proj.weight"]
    assert sum(len(g["params"]) for g in groups) == sum(1 for p in model.parameters() if p.requires_grad)
    with pytest.raises(TrainError, match="no trainable parameter's name starts with"):
        _param_groups(model, 1e-4, (("action_out_prj", 10.0),))


def test_one_step_moves_the_scaled_parameters_ten_times_as_far_and_the_others_alike(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    settings = dict(steps=1, batch_size=4, warmup_steps=0, save_every=100, device="cpu")
    w0 = {}
    keep = lambda model: w0.update({k: v.clone() for k, v in model.state_dict().items()})  # noqa: E731
    plain = train(cfg, TrainConfig(**settings), synthetic, tmp_path / "a", progress=False, prepare_model=keep)
    scaled = train(cfg, TrainConfig(**settings, lr_scales=(("action_out_proj", 10.0),)), synthetic,
                   tmp_path / "b", progress=False)
    a, b = load_model(plain.checkpoint).state_dict(), load_model(scaled.checkpoint).state_dict()
    key = "action_out_proj.weight"
    da, db = a[key] - w0[key], b[key] - w0[key]
    moved = da.abs() > 1e-7
    assert moved.any()
    torch.testing.assert_close(db[moved] / da[moved], torch.full_like(da[moved], 10.0), rtol=1e-3, atol=0)
    other = [k for k in a if not k.startswith("action_out_proj") and a[k].is_floating_point()]
    assert other and all(torch.equal(a[k], b[k]) for k in other)  # one step: the same gradients, the same lr


def test_resume_keeps_the_scales(tmp_path, synthetic):
    cfg = get_config("forceu-vla-tiny")
    settings = dict(batch_size=4, warmup_steps=1, save_every=1, keep_last=10, device="cpu",
                    lr_scales=(("action_out_proj", 5.0),))
    train(cfg, TrainConfig(steps=2, **settings), synthetic, tmp_path / "a", progress=False)
    resumed = train(None, TrainConfig(steps=3, **{**settings, "lr_scales": ()}), synthetic, tmp_path / "a",
                    resume=True, progress=False)
    straight = train(cfg, TrainConfig(steps=3, **settings), synthetic, tmp_path / "b", progress=False)
    assert resumed.losses == straight.losses[2:]


@pytest.mark.parametrize("bad", [["view_proj"], ["view_proj=0"], ["=3"], ["view_proj=x"], ["view_proj=inf"]])
def test_the_option_refuses_bad_values(bad):
    with pytest.raises(UsageError, match="--lr-scale"):
        lr_scales(bad)


def test_the_option_parses_and_the_config_refuses_duplicates():
    assert lr_scales(["view_proj=10", "action_in=2.5"]) == (("view_proj", 10.0), ("action_in", 2.5))
    assert lr_scales([]) == ()
    with pytest.raises(TrainError, match="named twice"):
        TrainConfig(steps=1, lr_scales=(("a", 2.0), ("a", 3.0)))
