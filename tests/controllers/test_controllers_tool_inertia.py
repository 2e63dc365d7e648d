"""The force checks read the contact force, not the tool's own inertia: an onset lurch that loads the wrist sensors
with m·a does not stop the arm, while a true 25 N, a reading that a brake understates and a body push still stop
at the same tick as before (no added latency)."""

import math

import numpy as np
import pytest
from controllers_testlib import cough_under_position_control, restart_overrides_at_the_measured_joints, robot_state

import controllers.safety as safety
from controllers.base import OK, JointCommand, Reference
from controllers.safety import SafetyLimits, SafetySupervisor
from controllers.tool_inertia import ToolInertia, tool_load
from twin.kinematics import HOME_Q
from twin.spec import SIM_DT

MASS, COM = tool_load()


class _Still:
    name = "still"

    def reset(self, state):
        pass

    def sync(self, q):
        pass

    def compute(self, state, ref):
        return JointCommand(None, np.zeros(6)), OK


def _moving(kin, force_n: float, speed_m_s: float, flange_n: float | None = None):
    """A state at HOME with the probe moving at ``speed_m_s`` along its axis and the readings at ``force_n``."""
    state = robot_state(kin, HOME_Q, force_n=force_n)
    J = kin.jacobian(HOME_Q)
    state.qd = np.linalg.solve(J, np.concatenate([speed_m_s * state.T_base_probe[:3, 2], np.zeros(3)]))
    if flange_n is not None:
        state.flange_wrench = np.array([0.0, 0.0, -flange_n, 0.0, 0.0, 0.0])
    return state


def _first_stop(kin, ticks, limits=None, inertia=True) -> int | None:
    """The tick of the first protective stop over ``ticks`` (force, speed) pairs, or None."""
    sup = SafetySupervisor(_Still(), kin, limits or SafetyLimits(ft_monitor=False))
    if not inertia:
        sup.tool_inertia = None
    sup.reset(_moving(kin, 0.0, 0.0))
    for k, (force, speed) in enumerate(ticks):
        sup.compute(_moving(kin, force, speed), Reference(HOME_Q, np.zeros(6), math.nan))
        if sup.stopped:
            return k
    return None


def test_the_tool_mass_and_centre_of_mass_are_the_calibrated_payload():
    assert MASS == pytest.approx(0.32)  # holder 0.12 kg + probe 0.20 kg (twin/assets/ur7e/build_urdf.py)
    assert COM[2] == pytest.approx(0.0715625 - 0.16)  # from the probe tip back towards the sensor


def test_the_load_is_mass_times_the_centre_of_mass_acceleration_in_the_probe_axes(kin):
    inertia = ToolInertia()
    T = kin.forward(HOME_Q)
    axis = T[:3, 2]
    inertia.update(T, np.concatenate([0.100 * axis, np.zeros(3)]))
    assert inertia.load_n(0) == (0.0, 0.0, 0.0)  # one tick: no step covered yet
    inertia.update(T, np.concatenate([0.150 * axis, np.zeros(3)]))  # +50 mm/s in a tick: 25 m/s² into the tissue
    assert inertia.load_n(0) == pytest.approx((0.0, 0.0, MASS * 25.0), abs=1e-9)
    assert inertia.load_n(1) == (0.0, 0.0, 0.0)
    inertia.update(T, np.concatenate([0.150 * axis, np.zeros(3)]))
    assert inertia.load_n(1) == pytest.approx((0.0, 0.0, MASS * 25.0), abs=1e-9)  # one tick late
    # a spin about the probe's x axis moves the centre of mass (9 cm behind the tip) though the tip stands still
    spin = ToolInertia()
    spin.update(T, np.zeros(6))
    spin.update(T, np.concatenate([np.zeros(3), 1.0 * T[:3, 0]]))
    load = np.array(spin.load_n(0))
    assert np.linalg.norm(load) == pytest.approx(MASS * abs(COM[2]) / SIM_DT, rel=1e-9)
    assert load[2] == pytest.approx(0.0, abs=1e-9)


def test_an_onset_lurch_reading_26n_on_an_18n_contact_does_not_stop(kin):
    # the servo lurches +50 mm/s in a tick (25 m/s², 8 N of the tool's inertia): the FT 300-S's sample of that step
    # reads 26 N for an 18 N contact; the raw reading stopped the arm, the contact force does not
    a = 0.050 / SIM_DT
    lurch = [(18.0, 0.100)] * 3 + [(18.0 + MASS * a, 0.150)] + [(18.0 + MASS * a, 0.150)] * 4
    assert 18.0 + MASS * a >= 25.0
    assert _first_stop(kin, lurch, inertia=False) == 3
    assert _first_stop(kin, lurch) is None


def test_a_true_25n_stops_at_the_same_tick_whatever_the_tool_does(kin):
    a = 0.050 / SIM_DT
    # held still: the reading is the contact force
    still = [(20.0, 0.0)] * 3 + [(25.0, 0.0)]
    assert _first_stop(kin, still) == _first_stop(kin, still, inertia=False) == 3
    # accelerating into the tissue: the reading is 25.5 N + m a, the contact 25.5 N
    into = [(20.0, 0.100)] * 3 + [(25.5 + MASS * a, 0.150)]
    assert _first_stop(kin, into) == 3
    # braking hard on a 25.5 N contact: the reading shows 17.5 N, under the limit; the contact force stops it
    brake = [(20.0, 0.100)] * 3 + [(25.5 - MASS * a, 0.050)]
    assert _first_stop(kin, brake, inertia=False) is None
    assert _first_stop(kin, brake) == 3


def _flange_brake(kin, inertia: bool, inertial_n: float) -> SafetySupervisor:
    """A 3.5 N contact entered at 160 mm/s with both channels live for 0.4 s; then the probe brakes to a standstill
    over two ticks (160 -> 80 -> 0 mm/s); the flange readings of those steps (each one tick late) carry
    ``inertial_n`` of the tool's inertia each, a pull along the probe axis. Returns the supervisor after the tick
    that reads the second."""
    sup = SafetySupervisor(_Still(), kin, SafetyLimits(held=None))
    if not inertia:
        sup.tool_inertia = None
    sup.reset(_moving(kin, 0.0, 0.0))
    ref = Reference(HOME_Q, np.zeros(6), math.nan)
    rng = np.random.default_rng(3)
    ft, contact = 3.5, 3.5
    for k in range(201):  # ends on a tick between two FT 300-S samples (the next at 205)
        if k % 5 == 0:
            ft = contact + rng.normal(0.0, 0.1)
        sup.compute(_moving(kin, ft, 0.160, flange_n=contact + rng.normal(0.0, 0.3)), ref)
    assert not sup.stopped, sup.interventions
    sup.compute(_moving(kin, ft, 0.080, flange_n=contact), ref)  # the brake's first step: read on the next tick
    sup.compute(_moving(kin, ft, 0.0, flange_n=contact - inertial_n), ref)
    sup.compute(_moving(kin, ft, 0.0, flange_n=contact - inertial_n), ref)
    return sup


def test_a_brake_read_as_a_pull_on_the_flange_channel_is_no_body_push(kin):
    # 80 mm/s less per tick: 40 m/s², 12.8 N of the tool's inertia on a 3.5 N contact: the flange channel reads a
    # 9.3 N pull, whose magnitude the raw check took for a body push (issue 35's 8 mm press: 16 N on 4-6 N)
    pull = MASS * 0.080 / SIM_DT
    assert pull == pytest.approx(12.8)
    raw = _flange_brake(kin, inertia=False, inertial_n=pull)
    assert raw.stopped and raw.interventions.get("flange_force") == 1
    assert not _flange_brake(kin, inertia=True, inertial_n=pull).stopped
    # a reading as far from the contact without the brake behind it (a 9.3 N push on the probe still) stops
    push = _flange_brake(kin, inertia=True, inertial_n=-(pull - 2 * 3.5))
    assert push.stopped and push.interventions.get("flange_force") == 1


@pytest.fixture(scope="module")
def world():
    from twin.world import ScannerWorld

    w = ScannerWorld()
    yield w
    w.close()


def _cough(world, body_type: str, preload_n: float, onset_tick: int, inertia: bool, ticks: int = 200):
    """(the stop's tick, the true peak [N]) of a cough on a probe held still on position control, the held-force
    governor off."""
    _, peak, stop = cough_under_position_control(world, body_type, preload_n, onset_tick, ticks,
                                                 SafetyLimits(held=None), inertia)
    return stop, peak


@pytest.mark.parametrize("body_type", ["slim", "obese"])
def test_a_body_push_stops_at_the_same_tick_as_on_the_raw_readings(world, body_type):
    for phase in (0, 3):  # a phase where the 100 Hz test stops, one where the flange channel does
        raw = _cough(world, body_type, 7.0, 100 + phase, inertia=False)
        new = _cough(world, body_type, 7.0, 100 + phase, inertia=True)
        assert raw[0] is not None and new[0] == raw[0], (phase, raw, new)
        assert new[1] < 25.0


def _press(task: int, subject: int, step_m: float):
    """(protective stop [s] or None, interventions, true contact-force peak [N]) of scripts/safety_press.py's press
    of ``step_m`` a chunk on position control, 1.5 s."""
    from scenarios.policies.examples import PressAlongProbeZ
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    spec = EpisodeSpec(task=task, subject=subject, max_duration_s=1.5)
    m = run_episode(PressAlongProbeZ(step_m=step_m), spec, controller="position", world=process_world()).metrics
    return m["protective_stop_s"], m["interventions"], m["contact_force_peak_n"]


def test_the_press_that_stopped_at_contact_onset_now_holds(monkeypatch):
    # scripts/safety_press.py's 8 mm, task 3, subject 410 (issue 35's sweep): the servo's lurch at contact onset
    # loaded the flange channel with the tool's inertia (16 N read on a 4-6 N contact) and stopped the press; the
    # supervisor no longer makes that lurch, so it is replayed (the override restarted at the measured joints)
    def press():
        return _press(task=3, subject=410, step_m=0.008)

    with monkeypatch.context() as patch:
        restart_overrides_at_the_measured_joints(patch)
        stop, counted, peak = press()
        assert stop is None and "flange_force" not in counted and peak < 15.0
        patch.setattr(safety, "ToolInertia", lambda: None)
        stop, counted, peak = press()
    assert stop is not None and counted.get("flange_force") == 1 and peak < 10.0
    stop, counted, peak = press()  # without the lurch the raw readings would not have stopped it either
    assert stop is None and "flange_force" not in counted and peak < 15.0


def test_the_checks_compare_along_the_contact_force_s_direction_not_the_reading_s(monkeypatch):
    # scripts/safety_press.py's 5 mm, task 5, validation subject 436 (the first run of the compensation): the servo
    # chattering at +-20 m/s² tilted the reading 78° off the contact's direction; along it the own-motion bound
    # explained nothing of a real 3 N rise (4.0 -> 7.0 N true in 10 ms while pressing in at 100 mm/s), a false
    # force_rate stop at 7.0 N true
    # (replayed: the supervisor no longer makes that servo chatter, see the test above)
    def press():
        return _press(task=5, subject=436, step_m=0.005)

    motion = SafetySupervisor._probe_motion
    with monkeypatch.context() as patch:
        restart_overrides_at_the_measured_joints(patch)
        stop, counted, peak = press()
        assert stop is None and "force_rate" not in counted and peak < 15.0
        patch.setattr(SafetySupervisor, "_probe_motion",
                      lambda self, state, T, J, force, contact=None: motion(self, state, T, J, force))
        stop, counted, peak = press()
    assert stop is not None and counted.get("force_rate") == 1 and peak < 10.0
