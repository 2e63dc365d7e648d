"""The force loops' ceiling (controllers.held_force.ForceCeiling): with the held-force governor on, the hybrid and
admittance loops regulate min(asked target, probe-axis share of |F| x the loop's level), so the sensed contact-force
magnitude stays under where the governor starts acting; it follows a falling share at once and a rising one slowly,
ignores the FT 300-S's noise, and is installed only while the governor is on."""

import math

import numpy as np
import pytest

from controllers.admittance import AdmittanceController
from controllers.base import Reference
from controllers.held_force import ForceCeiling, HeldForceLimits
from controllers.hybrid import HybridForceController
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor
from twin.spec import SIM_DT

LEVEL_N = HeldForceLimits().loop_level_at(5.0)
REF = Reference(np.eye(4), np.zeros(6), 5.0)


def _wrench(magnitude_n: float, share: float) -> np.ndarray:
    """An FT 300-S reading of ``magnitude_n`` whose probe-axis share is ``share`` (the probe pressing: −z)."""
    axial = magnitude_n * share
    return np.array([math.sqrt(magnitude_n ** 2 - axial ** 2), 0.0, -axial, 0.0, 0.0, 0.0])


def test_the_level_is_the_governors_engage_level_less_the_margin():
    held = HeldForceLimits()
    assert LEVEL_N == held.limit_n - held.ramp_n - held.loop_margin_n == 6.0
    assert held.loop_level_at(8.0) == 10.0 - held.ramp_n - held.loop_margin_n  # follows the limit (set-point + 2 N)
    with pytest.raises(ValueError, match="loop_margin_n"):
        HeldForceLimits(loop_margin_n=6.0)  # no level left to hold


def test_free_space_and_a_square_contact_leave_the_target_alone():
    c = ForceCeiling(LEVEL_N, SIM_DT)
    assert c.reference(REF, np.zeros(6), 5.0, False) is REF and c.ceiling_n == LEVEL_N
    for _ in range(2000):  # 4 s pressed square on: the share is 1, the ceiling the level, over the 5 N asked
        out = c.reference(REF, _wrench(5.0, 1.0), 5.0, True)
    assert out is REF and c.ceiling_n == pytest.approx(LEVEL_N)


def test_an_oblique_contact_caps_the_target_at_its_share_of_the_level_falling_at_the_force_rate_limit():
    c = ForceCeiling(LEVEL_N, SIM_DT)
    ceilings = [c.update(_wrench(8.5, 0.6)) for _ in range(1000)]  # task 3's window: 5.1 N of 8.5 N on the axis
    steps = np.diff([LEVEL_N, *ceilings])
    assert steps.max() <= 0.0 and -steps.min() <= ForceCeiling.down_n_s * SIM_DT + 1e-12
    assert ceilings[-1] == pytest.approx(0.6 * LEVEL_N, abs=1e-6)
    assert c.reference(REF, _wrench(8.5, 0.6), 5.0, True).force_n == pytest.approx(0.6 * LEVEL_N, abs=1e-6)
    # the share rises (the probe slides onto a squarer part of the window): the ceiling follows at up_n_s, under the
    # force loops' integrator test (a move over 1 mN a tick pauses it)
    rising = np.diff([c.update(_wrench(6.0, 0.7)) for _ in range(3000)])
    assert 0.0 <= rising.min() and rising.max() <= ForceCeiling.up_n_s * SIM_DT + 1e-12 < 1e-3
    assert c.ceiling_n == pytest.approx(0.7 * LEVEL_N, abs=ForceCeiling.deadband_n + 1e-9)


def test_it_does_not_chase_the_sensors_noise():
    # the FT 300-S's 0.1 N per axis, held 10 ms, on a steady oblique contact: once settled, no move at all
    rng = np.random.default_rng(0)
    c = ForceCeiling(LEVEL_N, SIM_DT)
    readings = []
    for k in range(5000):
        if k % 5 == 0:
            reading = _wrench(6.0, 0.6) + np.r_[rng.normal(0.0, 0.1, 3), np.zeros(3)]
        readings.append(c.update(reading))
    settled = np.array(readings[1000:])
    assert np.ptp(settled) < 1e-9
    assert abs(settled[0] - 0.6 * LEVEL_N) < ForceCeiling.deadband_n + 0.05


def test_the_share_is_read_from_2_n_and_forgotten_out_of_contact():
    c = ForceCeiling(LEVEL_N, SIM_DT)
    c.update(_wrench(1.5, 0.2))  # a light touch's share is noise: not read
    assert math.isnan(c.share) and c.ceiling_n == LEVEL_N
    c.update(_wrench(6.0, 0.6))
    assert c.share == pytest.approx(0.6)  # the first sample of a contact starts the filter, not 1
    c.update(np.zeros(6))
    assert math.isnan(c.share)


def test_a_reference_without_a_target_is_capped_only_in_contact_below_the_set_point():
    none = Reference(np.eye(4), np.zeros(6), math.nan)
    c = ForceCeiling(LEVEL_N, SIM_DT)
    for _ in range(500):
        c.update(_wrench(8.0, 0.5))
    assert c.reference(none, _wrench(8.0, 0.5), 5.0, False) is none  # not in contact: the mode logic is the law's
    assert c.reference(none, _wrench(8.0, 0.5), 5.0, True).force_n == pytest.approx(0.5 * LEVEL_N, abs=0.01)
    assert c.reference(none, _wrench(8.0, 0.5), 2.0, True) is none  # the controller's own set-point is lower


@pytest.mark.parametrize("make", [HybridForceController, AdmittanceController])
def test_the_supervisor_installs_the_ceiling_only_while_the_governor_is_on(kin, make):
    controller = make(kin)
    SafetySupervisor(controller, kin, SafetyLimits(held=HeldForceLimits()), force_setpoint_n=8.0)
    assert controller.force_ceiling.level_n == HeldForceLimits().loop_level_at(8.0)
    SafetySupervisor(controller, kin, SafetyLimits(held=None))  # the same controller reused with it off
    assert controller.force_ceiling is None
    position = SafetySupervisor(PositionController(kin), kin, SafetyLimits(held=HeldForceLimits()))
    assert math.isnan(position.force_setpoint_n)  # no force loop: no effective set-point
