"""SAMM: the stage weight alpha(F) at the paper's initial tau = 5 N, gamma = 2 and its learnable parameters."""

import math

import pytest
import torch

from vla.config import get_config
from vla.fusion import SAMM
from vla.model import VLAModel
from vla.normalize import compute_stats


def _force(fz_n: float) -> torch.Tensor:
    return torch.tensor([[0.0, 0.0, fz_n, 0.0, 0.0, 0.0]])


@pytest.mark.parametrize("force_n, expected", [(0.0, 0.1 + 0.9 / (1 + math.exp(2.5))), (5.0, 0.55),
                                               (20.0, 0.1 + 0.9 / (1 + math.exp(-7.5)))])
def test_alpha_at_init_matches_the_paper(force_n, expected):
    samm = SAMM(tau_init_n=5.0, gamma_init_n=2.0, alpha_low=0.1, alpha_high=1.0)
    with torch.no_grad():
        alpha = float(samm(_force(force_n)))
    assert alpha == pytest.approx(expected, abs=1e-5)
    assert alpha == pytest.approx({0.0: 0.168, 5.0: 0.55, 20.0: 1.0}[force_n], abs=1e-3)  # the paper's values


def test_alpha_uses_the_force_norm_not_torques():
    samm = SAMM(5.0, 2.0, 0.1, 1.0)
    lateral = torch.tensor([[3.0, 4.0, 0.0, 9.0, 9.0, 9.0]])  # |f| = 5 N, large torques ignored
    with torch.no_grad():
        assert float(samm(lateral)) == pytest.approx(0.55, abs=1e-5)


def test_tau_and_gamma_read_back_their_initial_values_and_stay_positive():
    samm = SAMM(5.0, 2.0, 0.1, 1.0)
    with torch.no_grad():
        assert float(samm.tau) == pytest.approx(5.0, abs=1e-5)
        assert float(samm.gamma) == pytest.approx(2.0, abs=1e-5)
        samm.gamma_raw.fill_(-20.0)
        samm.tau_raw.fill_(-20.0)
        assert float(samm.gamma) > 0.0 and float(samm.tau) > 0.0


def test_stage_loss_targets_alpha_low_and_high():
    samm = SAMM(5.0, 2.0, 0.1, 1.0)
    alpha = torch.tensor([0.1, 1.0, 0.55])
    loss = samm.stage_loss(alpha, torch.tensor([0, 1, 1]))
    assert float(loss) == pytest.approx((0.45 ** 2) / 3, abs=1e-7)


@pytest.mark.parametrize("stage_weight", [0.1, 0.0])  # 0.0: through the action loss alone (alpha * F_m)
def test_gradients_reach_tau_and_gamma(synthetic, batch, stage_weight):
    model = VLAModel(get_config("forceu-vla-tiny", stage_loss_weight=stage_weight), compute_stats(synthetic))
    loss, _ = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
    loss.backward()
    for name in ("tau_raw", "gamma_raw"):
        grad = getattr(model.samm, name).grad
        assert grad is not None and math.isfinite(float(grad)) and abs(float(grad)) > 1e-8, name
