"""The supervisor's tissue bound in isolation: the stoppable speed a stop absorbs, checked against the twin's own
tissue laws (twin/contact.py), and the force change the probe's own motion can explain."""

import numpy as np
import pytest

from controllers.tissue_bound import TissueBound
from twin.contact import TISSUE_BY_BODY

FORCES_N = np.linspace(0.0, 19.9, 200)


def test_the_stoppable_speed_meets_its_margin_exactly_and_falls_with_the_force():
    bound = TissueBound()
    speeds = [bound.stoppable_speed_m_s(f) for f in FORCES_N]
    for f, v in zip(FORCES_N, speeds):
        # the speed cap for the reaction time into the stiffest law, damped, ends at the margin
        assert bound.force_after_n(f, v) == pytest.approx(bound.force_limit_n, rel=1e-9)
        # and above the linear growth, the stiffness at the start times the speed cap times the reaction time
        linear = (f + bound.stiffness_n_per_m(f) * v * bound.reaction_s) * (1.0 + bound.damping_s_per_m * v)
        assert linear <= bound.force_limit_n
    assert all(a > b for a, b in zip(speeds, speeds[1:]))
    assert bound.stoppable_speed_m_s(20.0) == 0.0 and bound.stoppable_speed_m_s(30.0) == 0.0
    # the figures docs/control.md quotes
    assert [round(bound.stoppable_speed_m_s(f) * 1e3) for f in (0.0, 1.0, 5.0, 7.5)] == [139, 117, 62, 43]


@pytest.mark.parametrize("body_type", sorted(TISSUE_BY_BODY))
def test_the_bound_is_stiffer_and_more_damped_than_every_tissue_law(body_type):
    law, bound = TISSUE_BY_BODY[body_type], TissueBound()
    assert law.damping_s_per_m <= bound.damping_s_per_m
    for f in np.linspace(0.0, 30.0, 61):
        assert law.stiffness(law.indentation_for(f)) <= bound.stiffness_n_per_m(f) * (1 + 1e-12)


@pytest.mark.parametrize("body_type", sorted(TISSUE_BY_BODY))
def test_a_probe_at_the_stoppable_speed_stops_under_the_limit_on_every_tissue_law(body_type):
    """The contact law itself (twin/contact.py: F = A (exp(B δ) − 1)(1 + c δ̇)): from each elastic force, entering
    at the stoppable speed for the whole reaction time stays under the bound's force limit, and under 25 N."""
    law, bound = TISSUE_BY_BODY[body_type], TissueBound()
    worst = 0.0
    for f0 in FORCES_N:
        v = bound.stoppable_speed_m_s(f0)
        depth = law.indentation_for(f0) + v * bound.reaction_s
        worst = max(worst, law.elastic_force(depth) * (1.0 + law.damping_s_per_m * v))
    assert worst <= bound.force_limit_n < 25.0


@pytest.mark.parametrize("body_type", sorted(TISSUE_BY_BODY))
def test_the_own_force_change_covers_what_the_probe_itself_does(body_type):
    # a probe accelerating into each tissue law over one 10 ms sample: the law's rise never exceeds the explanation
    law, bound, dt = TISSUE_BY_BODY[body_type], TissueBound(), 0.01
    rng = np.random.default_rng(5)
    for _ in range(200):
        f0, v0, v1 = rng.uniform(1.0, 20.0), rng.uniform(0.0, 0.05), rng.uniform(0.0, 0.08)
        d0 = law.indentation_for(f0)
        d1 = d0 + 0.5 * (v0 + v1) * dt
        before, after = f0 * (1 + law.damping_s_per_m * v0), law.elastic_force(d1) * (1 + law.damping_s_per_m * v1)
        explained = bound.own_force_change_n(after, d1 - d0, max(v0, v1), v1 - v0)
        assert after - before <= explained + 1e-9
    assert bound.own_force_change_n(10.0, -0.001, -0.05, -0.02) == 0.0  # a retreat explains no rise


def test_invalid_bounds_are_refused():
    from controllers.base import InvalidGain

    with pytest.raises(InvalidGain, match="reaction_s"):
        TissueBound(reaction_s=0.0)
    with pytest.raises(InvalidGain, match="force_limit_n"):
        TissueBound(force_limit_n=float("nan"))
