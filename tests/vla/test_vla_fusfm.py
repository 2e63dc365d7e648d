"""FUSFM starts as the identity on F_vl (zero-initialised output projections) and stops being one once trained."""

import pytest
import torch

from vla.config import get_config
from vla.fusion import FUSFM
from vla.model import VLAModel
from vla.normalize import compute_stats


@pytest.mark.parametrize("scale", [1e-3, 1.0, 50.0])
def test_identity_on_f_vl_at_init_for_any_input(scale):
    torch.manual_seed(0)
    fusfm = FUSFM(dim=32, heads=4, mlp_ratio=2)
    f_vl = torch.randn(3, 7, 32) * scale
    f_u = torch.randn(3, 16, 32) * 5.0 + 2.0
    f_f = torch.randn(3, 1, 32) * 10.0
    with torch.no_grad():
        out = fusfm(f_vl, f_u, f_f)
    assert torch.equal(out, f_vl)  # exact: the residual branches are exactly zero
    assert float((out - f_vl).abs().max()) == 0.0


def test_not_identity_after_one_training_step(synthetic, batch):
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(synthetic))
    f_vl, f_u, f_f = torch.randn(2, 5, 32), torch.randn(2, 16, 32), torch.randn(2, 1, 32)
    with torch.no_grad():
        assert torch.equal(model.fusfm(f_vl, f_u, f_f), f_vl)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    loss, _ = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
    loss.backward()
    assert float(model.fusfm.ffn.fc2.weight.grad.abs().sum()) > 0.0
    optimizer.step()
    with torch.no_grad():
        change = float((model.fusfm(f_vl, f_u, f_f) - f_vl).abs().max())
    assert change > 1e-4
