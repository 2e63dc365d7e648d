"""The safety supervisor's compiled checks (controllers/fast_safety.py) against its Python reference, on recorded
tick sequences: a press into the skin under position control (stoppable speed, soft barrier, held-force governor,
contact slew, on a tilted contact so the push leaves the probe axis), then the same press with a body push added
to both readings (a protective stop and its retract). Both supervisors replay the same states; the decisions, the
statuses and the counted interventions are equal at every tick, and the commands and the values kept (the
governor's bound, the entry cap, the last commanded velocity, the flange excess, every check's state) within
1e-12 absolute or 1e-9 relative (:func:`_close`): the kernels round the reference's scalar operations in its order
(bit for bit), but since issue 33's bit-changing cuts they also sum the matrix-vector products J q̇ and R F in
order, where numpy's OpenBLAS products use their own order and fused multiply-adds (about 1e-16 relative apart).
"""

import copy
import math

import numpy as np
import pytest

from controllers.base import Reference
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor
from controllers.tissue_bound import TissueBound
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.spec import SIM_DT


def _supervisor(kin, mode: str, monkeypatch, limits=None):
    """A supervisor of ``mode`` around the Python position law (the same wrapped law for both)."""
    monkeypatch.setenv("FORCEU_TICK", "python")
    controller = PositionController(kin)
    monkeypatch.setenv("FORCEU_TICK", mode)
    return SafetySupervisor(controller, kin, limits or SafetyLimits())


@pytest.fixture(scope="module")
def recorded():
    """(kin, [(state, ref)] of 1800 ticks): the Python stack holding 2 N on a normal body at a 0.25 rad tilt
    for 0.6 s, pressing in at 40 mm/s for 1 s, then backing out at 10 mm/s (closed loop, the Python supervisor)."""
    from twin.world import ScannerWorld

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FORCEU_TICK", "python")
        world = ScannerWorld()
        subject = bare_subject("normal")
        world.reset(seed=4, subject=subject, breathing="none")
        world.place_probe(skin_pose(subject.shape, 0.0, 0.1, tilt_rad=0.25), 2.0)
        sup = SafetySupervisor(PositionController(world.kin), world.kin, SafetyLimits())
        state = world.robot_state()
        sup.reset(state)
        T0, ticks = state.T_base_probe.copy(), []
        for i in range(1800):
            j = max(i - 300, 0)  # 0.6 s held, 1 s pressing in, then backing out
            speed = 0.0 if i < 300 else 0.04 if j < 500 else -0.01
            depth = 0.04 * min(j, 500) * SIM_DT - 0.01 * max(j - 500, 0) * SIM_DT
            T = T0.copy()
            T[:3, 3] += depth * T0[:3, 2]
            ref = Reference(T, np.r_[speed * T0[:3, 2], np.zeros(3)], math.nan)
            state = world.robot_state()
            ticks.append((copy.deepcopy(state), ref))
            cmd, _ = sup.compute(state, ref)
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
        kin = world.kin
        world.close()
    return kin, ticks


def _pushed(ticks, from_tick: int, rate_n_per_s: float):
    """The ticks with a body push from ``from_tick`` on: the FT 300-S's held reading raised at its samples, the
    flange reading at every tick, along the push (the reading's own direction)."""
    out, extra, last_fz = [], 0.0, None
    for k, (state, ref) in enumerate(ticks):
        s = copy.deepcopy(state)
        if k >= from_tick:
            fresh = s.wrench[2] != last_fz
            if fresh:
                extra = rate_n_per_s * (k - from_tick) * SIM_DT
            f = np.asarray(s.wrench[:3], float)
            unit = f / max(np.linalg.norm(f), 1e-9)
            s.wrench = s.wrench.copy()
            s.wrench[:3] += extra * unit
            s.flange_wrench = s.flange_wrench.copy()
            s.flange_wrench[:3] += rate_n_per_s * (k - from_tick) * SIM_DT * unit
        last_fz = state.wrench[2]
        out.append((s, ref))
    return out


def _checks_state(sup):
    """What the supervisor keeps of its checks, as the reference holds it (read through the synced objects)."""
    m, w, h, i = sup.ft_monitor, sup.flange_watch, sup.held, sup.tool_inertia
    return (m._last, m._same_all, m._same_axis, m._samples, m._tick, m._changes, m._abs_d2, m._last_step, m.fresh,
            w._offset, w._offset_n, w._prev, w._prev_step, w._abs_d2, w.excess_n,
            [(t, f, p.tolist(), v.tolist()) for t, f, p, v in w._samples], i._v, h.integral_m_s, h.engaged,
            sup._ft_raw, sup._ft_contact, sup._stoppable,
            None if sup._last_sample is None else (sup._last_sample[0], sup._last_sample[1],
                                                   sup._last_sample[2].tolist(), sup._last_sample[3].tolist()))


def _close(a, b) -> bool:
    """Equal structure, equal ``None``/bools/ints/strings, floats and arrays within 1e-12 absolute or 1e-9 relative
    (the in-order products against numpy's: about 1e-16 relative)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and np.allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return type(a) is type(b) and a == b


def _replay(kin, ticks, monkeypatch, every: int = 50):
    """Both supervisors through ``ticks``; asserts agreement at every tick; returns the Python one's supervisor."""
    python, fast = _supervisor(kin, "python", monkeypatch), _supervisor(kin, "compiled", monkeypatch)
    for sup in (python, fast):
        sup.reset(ticks[0][0])
    assert python._fast is None and fast._fast is not None
    for k, (state, ref) in enumerate(ticks):
        (a, sa), (b, sb) = python.compute(state, ref), fast.compute(state, ref)
        assert sa == sb, k
        assert (a.q is None) == (b.q is None) and (a.q is None or _close(np.asarray(a.q), np.asarray(b.q))), k
        assert _close(np.asarray(a.qd), np.asarray(b.qd)), k
        assert _close((python._held_bound, python._entry_cap, python._v_out, python._held_pressed),
                      (fast._held_bound, fast._entry_cap, fast._v_out, fast._held_pressed)), k
        assert (python.interventions, python.intervention_ticks, python.stopped) == \
            (fast.interventions, fast.intervention_ticks, fast.stopped), k
        if k % every == 0 or k == len(ticks) - 1:
            assert _close(_checks_state(python), _checks_state(fast)), k
    return python


def test_a_tilted_press_into_the_governor_is_decided_alike(recorded, monkeypatch):
    kin, ticks = recorded
    sup = _replay(kin, ticks, monkeypatch)
    # the sequence exercises what it is for: the common path and the interventions of a press
    assert {"stoppable_speed", "held_force"} <= set(sup.interventions), sup.interventions
    assert sup.intervention_ticks["held_force"] > 50 and not sup.stopped
    assert max(sup.intervention_ticks.values()) < len(ticks) - 300  # and many ticks left alone


@pytest.mark.parametrize("rate", [400.0, 3000.0])
def test_a_body_push_stops_alike(recorded, monkeypatch, rate):
    kin, ticks = recorded
    sup = _replay(kin, _pushed(ticks[:1200], 1000, rate), monkeypatch, every=1)
    assert sup.stopped and sup.protective_stops == 1, sup.interventions
    assert sup.interventions.get("force_rate", 0) + sup.interventions.get("flange_force", 0) == 1


def test_the_stoppable_speed_is_the_reference_s_bit_for_bit():
    from controllers.fast_safety import FastChecks, P_FLIM, stoppable_speed

    sup = SafetySupervisor(PositionController(), limits=SafetyLimits())
    p = FastChecks(sup).params if sup._fast is None else sup._fast.params
    tb = TissueBound()
    assert p[P_FLIM] == tb.force_limit_n
    for f in [-1.0, 0.0, 1e-9, *np.linspace(0.01, 21.0, 700), math.nan]:
        a, b = tb.stoppable_speed_m_s(f), stoppable_speed(p, f)
        assert a == b or (math.isnan(a) and math.isnan(b)), f


def test_a_replaced_check_runs_the_python_reference(monkeypatch, recorded):
    kin, ticks = recorded
    sup = _supervisor(kin, "compiled", monkeypatch)
    sup.reset(ticks[0][0])
    assert sup._fast is not None
    monkeypatch.setattr(SafetySupervisor, "_probe_motion", lambda self, *a, **k: None)
    sup.reset(ticks[0][0])
    assert sup._fast is None
    monkeypatch.undo()
    sup = _supervisor(kin, "compiled", monkeypatch)
    sup.tool_inertia = None
    sup.reset(ticks[0][0])
    assert sup._fast is None
