"""The fused tick (controllers/fast_tick.py: the supervisor's checks, the wrapped controller's compiled law and the
decision in one kernel call; the QP admittance's checks and law in one, then DAQP, then its decision) against the
three calls it replaces and against the Python reference, on the recorded tick sequences of
tests/controllers/test_controllers_fast_safety.py: a tilted press into the governor (position, hybrid and
admittance control) and the same press with a body push at 400 and 3000 N/s (a protective stop and its retract).

Against the three calls (``controllers.fast_tick.FUSED = False``: the same kernels called one by one with Python
between them) everything is **equal** at every tick, no tolerance: commands, statuses, interventions, the
supervisor's kept values and its checks' state, the controller's state (commanded joints, filter, integrator, mode,
regulated set-point) and the force ceiling's. Against the Python reference (``FORCEU_TICK=python``: the Python
supervisor around the Python law) the statuses and interventions are equal and the commands within 1e-9 rad and
1e-7 rad/s, the controllers' compiled laws' tolerances (tests/controllers/test_controllers_fast.py).
"""

import math

import numpy as np
import pytest
from test_controllers_fast_safety import _checks_state, _pushed, recorded  # noqa: F401 (recorded: a fixture)

from controllers import fast_tick
from controllers.admittance import AdmittanceController
from controllers.hybrid import HybridForceController
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor

LAWS = {"position": PositionController, "hybrid": HybridForceController, "admittance": AdmittanceController}


def _supervisor(kin, law: str, mode: str, monkeypatch, state, fused: bool = True):
    """A supervisor around ``law`` on the ``mode`` tick, reset at ``state`` (``fused``: the fused call where it
    applies, read at the reset)."""
    monkeypatch.setenv("FORCEU_TICK", mode)
    monkeypatch.setattr(fast_tick, "FUSED", fused)
    sup = SafetySupervisor(LAWS[law](kin), kin, SafetyLimits())
    sup.reset(state)
    monkeypatch.setattr(fast_tick, "FUSED", True)
    return sup


def _controller_state(c):
    out = [None if c._q_cmd is None else c._q_cmd.tolist()]
    if not isinstance(c, PositionController):
        it, fc = c.integrator, c.force_ceiling
        out += [c.filter.value, c.force_mode, c.force_n, c.force_setpoint_n, it.integral, it._last_target,
                it._steady_s, None if fc is None else (fc.share, fc.ceiling_n, fc._falling)]
    if isinstance(c, AdmittanceController):
        out += [list(c.e), list(c.e_dot), c.w_z, c._ticks]
    return out


def _equal(a, b) -> bool:
    """Equal structure and values, NaN equal to NaN (no tolerance)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def _kept(sup):
    return (sup._held_bound, sup._entry_cap, sup._v_out, sup._held_pressed, sup._q_target, sup._qd_sent,
            sup.interventions, sup.intervention_ticks, sup.stopped, sup.retracted, sup.stop_cause)


def _replay_fused(kin, ticks, law, monkeypatch):
    """The fused supervisor and the three calls through ``ticks``, equal at every tick; returns (the fused one, the
    ticks whose command it left alone)."""
    three = _supervisor(kin, law, "compiled", monkeypatch, ticks[0][0], fused=False)
    fused = _supervisor(kin, law, "compiled", monkeypatch, ticks[0][0])
    assert three._fused is None and fused._fused is not None and three._fast is not None
    alone = 0
    for k, (state, ref) in enumerate(ticks):
        (a, sa), (b, sb) = three.compute(state, ref), fused.compute(state, ref)
        assert sa == sb, k
        alone += not sb.code.startswith(("safety_", "protective_stop"))
        assert _equal(a.q, b.q) and _equal(a.qd, b.qd), k
        assert _equal(_kept(three), _kept(fused)), k
        assert _equal(_controller_state(three.controller), _controller_state(fused.controller)), k
        if k % 25 == 0 or k == len(ticks) - 1 or three.stopped:
            assert _equal(_checks_state(three), _checks_state(fused)), k
    return fused, alone


@pytest.mark.parametrize("law", sorted(LAWS))
def test_a_tilted_press_is_the_three_calls_bit_for_bit(recorded, monkeypatch, law):  # noqa: F811
    kin, ticks = recorded
    sup, alone = _replay_fused(kin, ticks, law, monkeypatch)
    assert not sup.stopped and "held_force" in sup.interventions, sup.interventions
    assert alone > 200 and len(ticks) - alone >= 2, alone  # both branches after the kernel: alone and _filter


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("rate", [400.0, 3000.0])
def test_a_body_push_stops_as_the_three_calls_do(recorded, monkeypatch, law, rate):  # noqa: F811
    kin, ticks = recorded
    sup, _ = _replay_fused(kin, _pushed(ticks[:1200], 1000, rate), law, monkeypatch)
    assert sup.stopped and sup.protective_stops == 1, sup.interventions


@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_fused_tick_follows_the_python_reference(recorded, monkeypatch, law):  # noqa: F811
    kin, ticks = recorded
    ticks = _pushed(ticks[:1200], 1000, 3000.0)
    python = _supervisor(kin, law, "python", monkeypatch, ticks[0][0])
    fused = _supervisor(kin, law, "compiled", monkeypatch, ticks[0][0])
    assert python._fast is None and fused._fused is not None
    for k, (state, ref) in enumerate(ticks):
        (a, sa), (b, sb) = python.compute(state, ref), fused.compute(state, ref)
        assert sa == sb, k
        assert (a.q is None) == (b.q is None) and (a.q is None or np.allclose(a.q, b.q, rtol=0, atol=1e-9)), k
        assert np.allclose(a.qd, b.qd, rtol=0, atol=1e-7), k
        assert (python.interventions, python.intervention_ticks, python.stopped) == \
            (fused.interventions, fused.intervention_ticks, fused.stopped), k
    assert fused.stopped


def test_only_the_stock_laws_on_compiled_checks_get_the_fused_call(recorded, monkeypatch):  # noqa: F811
    kin, ticks = recorded
    state = ticks[0][0]
    for law in LAWS:
        sup = _supervisor(kin, law, "compiled", monkeypatch, state)
        assert isinstance(sup._fused, fast_tick.FusedTick), law
        sup.controller.compute = sup.controller.compute  # a method replaced on the instance
        sup.reset(state)
        assert sup._fused is None, law
        assert _supervisor(kin, law, "python", monkeypatch, state)._fused is None
        assert _supervisor(kin, law, "compiled", monkeypatch, state, fused=False)._fused is None

    monkeypatch.setattr(HybridForceController, "_law", lambda self, state, ref: None)  # replaced on the class
    assert _supervisor(kin, "hybrid", "compiled", monkeypatch, state)._fused is None
    monkeypatch.undo()

    class Mine(PositionController):
        pass

    monkeypatch.setenv("FORCEU_TICK", "compiled")
    for controller in (Mine(kin), AdmittanceController(kin, solver="qpsolvers:daqp")):
        sup = SafetySupervisor(controller, kin, SafetyLimits())
        sup.reset(state)
        assert sup._fast is not None and sup._fused is None, type(controller)
    sup = SafetySupervisor(PositionController(kin), kin, SafetyLimits())
    sup.tool_inertia = None  # the checks themselves run in Python: no fused call either
    sup.reset(state)
    assert sup._fast is None and sup._fused is None


@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_reference_sampled_in_the_kernel_is_the_smoother_s(recorded, monkeypatch, law):  # noqa: F811
    """``compute_sampled`` (the episode loop's call: the smoother's reference sampled inside the fused kernel)
    against the three calls at ``smoother.reference()``, on the recorded press with a body push, the smoother
    following a chunk that slides, turns and asks 4-6 N (through a re-anchoring turn of the rotation coordinates)."""
    from controllers.smoothing import ChunkSmoother
    from twin.spec import chunk_waypoints

    kin, ticks = recorded
    ticks = _pushed(ticks[:1500], 1300, 3000.0)  # 2.6 s of turning at up to 0.5 rad/s before the push
    three = _supervisor(kin, law, "compiled", monkeypatch, ticks[0][0], fused=False)
    fused = _supervisor(kin, law, "compiled", monkeypatch, ticks[0][0])
    smoother = ChunkSmoother()
    smoother.reset(ticks[0][0].T_base_probe, ticks[0][0].t_s)
    anchor = smoother._R_anchor.copy()
    actions = np.zeros((30, 6))
    actions[:, 0], actions[:, 5] = 0.0008, 0.06  # a slide along x and a turn about the probe axis
    for k, (state, _) in enumerate(ticks):
        if k % 150 == 0:
            smoother.set_chunk(chunk_waypoints(smoother.reference().T_base_probe, actions), state.t_s,
                               np.linspace(4.0, 6.0, 30))
        smoother.advance()
        ref = smoother.reference()
        (a, sa), (b, sb) = three.compute(state, ref), fused.compute_sampled(state, smoother)
        assert sa == sb, k
        assert _equal(a.q, b.q) and _equal(a.qd, b.qd), k
        assert _equal(_kept(three), _kept(fused)), k
        assert _equal(_controller_state(three.controller), _controller_state(fused.controller)), k
        if not fused.stopped:
            assert _equal(fused._fused.Tr, ref.T_base_probe) and _equal(fused._fused.twist_ref, ref.twist), k
    assert fused.stopped and not np.array_equal(smoother._R_anchor, anchor)  # the stop, and a re-anchoring
