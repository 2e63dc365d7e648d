"""The force loops after losing contact: they approach the skin again, on both ticks (admittance and hybrid).

A probe pressed harder than its (capped) target winds the force integral towards retreat; the contact then ends.
Without ``ForceIntegral.drop_retreat`` the frozen integral (up to the 50 mm/s retract speed) outweighed the
admittance's 20 mm/s approach and the probe left along its axis at 27 mm/s for good (validation subject 169,
task 3; docs/control.md, "The admittance's lost contact"); the hybrid's proportional approach at a 3 N target
(2.4 cm/s) lost to it too, backing off at 6 mm/s.
"""

import numpy as np
import pytest
from controllers_testlib import robot_state

from controllers import make_controller
from controllers.base import Reference
from twin.kinematics import HOME_Q, RobotKinematics


def _axis_speed(kin, q, qd) -> float:
    """The commanded probe speed along its axis, into the tissue positive [m/s]."""
    T, J = kin.forward_and_jacobian(q)
    return float(T[:3, 2] @ (J[:3] @ qd))


def _run(kin, name, forces_n, target_n=3.0):
    """Commanded axis speeds of controller ``name`` from HOME with a still reference and a force target,
    fed the probe-axis force ``forces_n`` tick by tick, its joints following the servoj targets exactly."""
    ctrl = make_controller(name, kin)
    q = HOME_Q.copy()
    ctrl.reset(robot_state(kin, q, forces_n[0]))
    ref = Reference(kin.forward(q), np.zeros(6), target_n)
    speeds = []
    for f in forces_n:
        cmd, status = ctrl.compute(robot_state(kin, q, f), ref)
        assert status.ok
        speeds.append(_axis_speed(kin, q, cmd.qd))
        q = np.array(cmd.q, float)
    return np.array(speeds)


@pytest.mark.parametrize("name", ["admittance", "hybrid"])
@pytest.mark.parametrize("tick", ["python", "compiled"])
def test_a_retreat_wound_up_in_contact_is_dropped_when_the_contact_ends(name, tick, monkeypatch):
    monkeypatch.setenv("FORCEU_TICK", tick)
    kin = RobotKinematics()
    pressed, free = np.full(1500, 4.5), np.zeros(500)  # 3 s at 1.5 N over the target, then 1 s off the skin
    speeds = _run(kin, name, np.concatenate([pressed, free]))
    assert speeds[1400:1500].max() < -0.02  # in contact: backing off, the integral near its retreat bound
    # off the skin the filtered force falls under 0.5 N within ~0.1 s; from then on it approaches again, at the
    # admittance's F_target / D (20 mm/s bound), where the frozen retreat carried it away at about 27 mm/s
    assert speeds[-250:].min() > 0.015

