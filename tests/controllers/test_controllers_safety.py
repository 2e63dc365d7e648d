"""The safety supervisor in a live world: protective stop within one tick of a breach and retract, the soft limit,
continuous servo targets at an override, coughs against the sensor's sample clock and the flange channel (the
filter's limits on synthetic states: test_controllers_safety_filter.py)."""

import math

import numpy as np
import pytest
from controllers_testlib import cough_under_position_control

from controllers.base import Reference
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor
from controllers.tissue_bound import TissueBound
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.spec import SIM_DT


@pytest.fixture(scope="module")
def world():
    from twin.world import ScannerWorld

    w = ScannerWorld()
    yield w
    w.close()


def _press(world, limits: SafetyLimits, speed_m_s: float, ticks: int, preload_n: float = 3.0,
           hold_from: int | None = None):
    """Position control pushing the probe into the skin along its axis, under the supervisor (from ``preload_n`` in
    contact; 0: from 5 mm above the skin), its reference held still from tick ``hold_from`` on."""
    subject = bare_subject("normal")
    world.reset(seed=0, subject=subject, breathing="none")
    world.place_probe(skin_pose(subject.shape, 0.0, 0.1), preload_n)
    sup = SafetySupervisor(PositionController(world.kin), world.kin, limits)
    state = world.robot_state()
    sup.reset(state)
    T = state.T_base_probe.copy()
    twist = np.concatenate([speed_m_s * T[:3, 2], np.zeros(3)])
    log = []
    for i in range(ticks):
        held = hold_from is not None and i >= hold_from
        ref_T = T.copy()
        ref_T[:3, 3] += twist[:3] * (hold_from if held else i) * SIM_DT
        state = world.robot_state()
        was_stopped = sup.stopped
        cmd, status = sup.compute(state, Reference(ref_T, 0.0 * twist if held else twist, math.nan))
        J = world.kin.jacobian(state.q)
        v_axis = float(state.T_base_probe[:3, 2] @ (J[:3] @ cmd.qd))
        log.append(dict(i=i, reading=state.normal_force_n, true=world.contact.normal_force_n, stopped=sup.stopped,
                        was_stopped=was_stopped, v_axis=v_axis, status=status, p=state.T_base_probe[:3, 3].copy(),
                        retracted=sup.retracted, q_cmd=None if cmd.q is None else np.array(cmd.q, float),
                        qd_cmd=np.array(cmd.qd, float), overridden=bool(sup._active) and not sup.stopped,
                        v_in=float(state.T_base_probe[:3, 2] @ (J[:3] @ state.qd))))
        world.command(q=cmd.q, qd=cmd.qd)
        world.step(1)
    return sup, log


def test_protective_stop_within_one_tick_of_a_breach_and_retract(world):
    # soft limit at the hard limit and a stoppable speed far above 3 cm/s, so nothing but the hard limit intervenes
    # while the probe is pushed in; the FT 300-S's limit alone (the flange channel's stops up to a sample earlier)
    sup, log = _press(world, SafetyLimits(soft_force_n=25.0, tissue=TissueBound(force_limit_n=300.0), flange=None,
                                          held=None), 0.03, 1500)
    breach = next(e for e in log if e["reading"] >= 25.0)
    assert breach["stopped"] and not breach["was_stopped"]  # latched at the very tick the reading breaches
    assert all(not e["stopped"] for e in log[:breach["i"]])
    assert breach["v_axis"] < -0.2  # that tick's command already backs out along the probe axis, at full speed
    assert breach["status"].code == "protective_stop"
    assert breach["true"] < 30.0  # the 100 Hz reading lags the tissue by at most a sample
    done = next(e for e in log if e["retracted"])
    assert np.linalg.norm(done["p"] - breach["p"]) >= 0.02 - 1e-3
    assert (done["i"] - breach["i"]) * SIM_DT < 0.15  # 2 cm at 25 cm/s
    assert log[-1]["true"] < 0.5  # off the skin
    assert np.linalg.norm(log[-1]["p"] - done["p"]) < 1e-3  # then it holds
    assert sup.protective_stops == 1 and sup.interventions["protective_stop"] == 1


def test_soft_limit_stops_pressing_further(world):
    # the held-force governor off: the soft barrier behind it (its own test: test_controllers_safety_held.py)
    sup, log = _press(world, SafetyLimits(held=None), 0.01, 1500)
    peak = max(e["true"] for e in log)
    assert 14.0 < peak < 16.0  # the reference keeps pushing; the force stops at the soft limit
    assert not sup.stopped and sup.interventions.get("soft_force", 0) >= 1
    assert all(e["v_axis"] <= 0.002 * (15.0 - e["reading"]) + 1e-6 for e in log if e["reading"] >= 7.5)
    assert all(e["v_axis"] < 0.0 for e in log if e["reading"] > 15.0)  # above the limit the probe backs off
    assert abs(np.mean([e["true"] for e in log[-500:]]) - 15.0) < 0.5


def test_an_override_keeps_the_servo_target_continuous_and_the_probe_does_not_lurch(world):
    """Where the supervisor starts overriding a servoj command (an 80 mm/s position-controlled press from above the
    skin: the stoppable speed at contact, then the barrier and the governor), its joint target continues from the
    target the servo was last sent, by the velocity it was sent with it, so the servo (twin/world.py: q̇_ff +
    0.6 (q_t − q) / Δt) moves the probe at the safe speed; at the hand-back the controller continues from the
    supervisor's target. Restarted from the measured joints, q + q̇ Δt (before), the target was a tick ahead and the
    probe sped up in one tick though the supervisor slowed it: 80 → 109 mm/s (15 m/s²), the true force 5.0 → 7.0 N."""
    _, log = _press(world, SafetyLimits(), 0.08, 150, preload_n=0.0, hold_from=50)
    onsets = [k for k in range(1, len(log)) if log[k]["overridden"] and not log[k - 1]["overridden"]]
    backs = [k for k in range(1, len(log)) if log[k - 1]["overridden"] and not log[k]["overridden"]]
    assert onsets and backs and not any(e["stopped"] for e in log)
    k0 = onsets[0]
    assert log[k0]["true"] > 1.0 and log[k0]["v_axis"] < log[k0 - 1]["v_axis"] - 5e-3  # at contact, slowing
    for k in onsets:  # the target moves on by the last velocity sent (before: 0.3 mrad beyond it)
        moved = log[k]["q_cmd"] - log[k - 1]["q_cmd"] - log[k - 1]["qd_cmd"] * SIM_DT
        assert float(np.max(np.abs(moved))) < 1e-9, k
    for k in backs:  # the controller continues from the supervisor's target, by its own velocity
        moved = log[k]["q_cmd"] - log[k - 1]["q_cmd"] - log[k]["qd_cmd"] * SIM_DT
        assert float(np.max(np.abs(moved))) < 1e-9, k
    for k in onsets:  # the probe moves at the speed the override sent over the step it drives (before: 109 against 69)
        assert abs(log[k + 1]["v_in"] - log[k]["v_axis"]) < 2e-3, k
    assert max(abs(log[k + 1]["v_in"] - log[k]["v_in"]) for k in onsets) / SIM_DT < 8.0  # m/s² (before: 15)


@pytest.mark.parametrize("body_type", ["slim", "normal", "obese"])
def test_a_cough_at_the_set_point_stays_under_the_hard_limit_at_every_phase_of_the_sensor(world, body_type):
    # the onset against the 100 Hz sample clock decides how late the first telling sample comes: one just after
    # the onset shows almost nothing (the reading lags a tick), so the stop comes one sample later, 12-14 ms
    # after the onset, when the tissue's damping has tripled the force (measured: 7 N held gives 27-29 N then)
    for phase in range(5):
        sup, peak, stop_tick = cough_under_position_control(world, body_type, 5.0, 100 + phase)
        pushes = sup.interventions.get("force_rate", 0) + sup.interventions.get("flange_force", 0)
        assert sup.stopped and pushes == 1  # the body's push was recognised (at 100 Hz or on the flange channel)
        assert (stop_tick - 100 - phase) * SIM_DT <= 0.0145, phase
        assert peak < 25.0, f"true force peaked at {peak:.1f} N (onset phase {phase})"


def test_the_flange_channel_stops_a_cough_on_a_probe_held_at_7n_before_the_next_100hz_sample(world):
    # onset 3 ticks after a 100 Hz sample, on the obese law at 8 N and the slim law at 7 N: the sample 2 ticks
    # later shows little, the next comes at 7 ticks, when the true force is past 22 N; the flange channel
    # (500 Hz, 1.2 N of noise) sees the rise a tick or more earlier
    for body_type, held in (("slim", 7.0), ("normal", 7.0)):
        slow, slow_peak, slow_tick = cough_under_position_control(world, body_type, held, 103,
                                                                  limits=SafetyLimits(flange=None))
        fast, fast_peak, fast_tick = cough_under_position_control(world, body_type, held, 103)
        assert slow.interventions.get("force_rate") == 1 and slow_peak >= 25.0, (body_type, slow_peak)
        assert fast.interventions.get("flange_force") == 1, fast.interventions
        assert fast_tick <= slow_tick - 1 and fast_tick - 103 <= 6, (fast_tick, slow_tick)
        assert fast_peak < 25.0, f"{body_type}: true force peaked at {fast_peak:.1f} N with the flange channel"


def test_no_false_stop_holding_7n_on_the_noisy_flange_channel(world):
    # the probe held still at 7 N for 8 s: the flange channel's 1.2 N noise (its per-episode offset included)
    # must not look like a body push, on every body type
    for body_type, seed in (("slim", 1), ("normal", 2), ("obese", 3)):
        subject = bare_subject(body_type)
        world.reset(seed=seed, subject=subject, breathing="none")
        world.place_probe(skin_pose(subject.shape, 0.0, 0.1), 7.0)
        sup = SafetySupervisor(PositionController(world.kin), world.kin, SafetyLimits())
        state = world.robot_state()
        sup.reset(state)
        T = state.T_base_probe.copy()
        for _ in range(4000):
            cmd, _ = sup.compute(world.robot_state(), Reference(T, np.zeros(6), math.nan))
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
        assert not sup.stopped, (body_type, sup.interventions)
        assert 1.0 < sup.flange_watch.noise_sigma_n() < 1.4  # it measured the channel's noise, not the datasheet's
