"""The safety supervisor's compiled command filter (controllers/fast_filter.py) against its Python reference
(``CommandFilter._filter_python``) on hand-made commands that reach every branch: the entry half-spaces (the
stoppable speed, the soft barrier), the held-force governor with its axis correction (a push within 72 degrees of
the axis) and without it (a push further across), no contact (the probe axis alone), the workspace box and the
reach sphere, the contact slew, the probe and joint speeds, the joint limits, a servoj command with and without
a kept target and a speedj one. From the same supervisor state both give the same kinds (status, counted
interventions, the pressed flag) exactly, and the command, the servo target, the velocity sent and the commanded
linear velocity within 1e-12 absolute or 1e-9 relative (``_close``): the kernel sums the products in order and
solves its 3x3 systems by elimination where the reference calls numpy's OpenBLAS and LAPACK (about 1e-16 relative
apart, carried through a few solves). A mutated reference (the null-space damping 1e-4) and a mutated kind map
fail the comparison. Then: which supervisors take the kernel, and the fused tick runs it inside its call.
"""

import copy
import math

import numpy as np
import pytest
from controllers_testlib import robot_state

from controllers import fast_filter, safety_filter
from controllers.barrier import corrected_joint_velocity
from controllers.base import OK, JointCommand
from controllers.fast_safety_layout import S_CAP
from controllers.safety import SafetyLimits, SafetySupervisor, Workspace
from twin.kinematics import HOME_Q

_KEPT = ("_q_target", "_qd_sent", "_v_out", "_held_pressed", "interventions", "intervention_ticks", "_active")


class _Stub:
    """A controller the supervisor can sync (the synced targets recorded)."""

    name = "stub"

    def __init__(self):
        self.synced = []

    def reset(self, state):
        pass

    def sync(self, q):
        self.synced.append(np.array(q, dtype=float))

    def compute(self, state, ref):  # pragma: no cover - the tests call the filter directly
        raise AssertionError


def _supervisor(kin, monkeypatch, mutated=False):
    """A compiled supervisor around :class:`_Stub` (``mutated``: its reference changed, so not eligible: the
    kernel's buffer made by hand, :func:`fast_filter.run` called directly all the same)."""
    monkeypatch.setenv("FORCEU_TICK", "compiled")
    sup = SafetySupervisor(_Stub(), kin, SafetyLimits())
    sup.reset(robot_state(kin, HOME_Q))
    assert sup._fast is not None and sup._filter_compiled() != mutated
    if mutated:
        sup._filter_buf = fast_filter.FilterBuf()
    return sup


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= 1e-12 + 1e-9 * np.abs(b)))


def _case(rng, kin, sup):
    """A random filter input and supervisor state: (state, cmd, T, J, qd, v, force, push)."""
    q = HOME_Q + rng.uniform(-0.4, 0.4, 6)
    if rng.random() < 0.15:  # a joint just inside its limit's margin, commanded further out
        j = rng.integers(6)
        q[j] = sup._hi[j] - 1e-4
    force = float(rng.choice([0.0, rng.uniform(0.0, 1.0), rng.uniform(1.0, 16.0)]))
    state = robot_state(kin, q, force_n=force)
    T, J = kin.forward_and_jacobian(q)
    T = T.copy()
    if rng.random() < 0.1:  # a pose beyond the reach sphere (the filter reads T as given)
        T[:3, 3] *= 1.5
    qd = rng.normal(0.0, 10 ** rng.uniform(-2.5, 0.5), 6)
    v = J @ qd
    axis = T[:3, 2]
    push = None
    if force >= sup.limits.touch_force_n:
        side = np.cross(axis, rng.normal(size=3))
        side /= np.linalg.norm(side)
        tilt = rng.choice([rng.uniform(0.0, 1.2), rng.uniform(1.3, 1.55)])  # either side of acos(0.3)
        push = math.cos(tilt) * axis + math.sin(tilt) * side
    sup._entry_cap = sup._fast.state[S_CAP] = float(rng.uniform(0.0, 0.14))
    sup._held_bound = float(rng.uniform(-0.015, 0.03)) if rng.random() < 0.5 else None
    sup._v_out = None if rng.random() < 0.2 else tuple((v[:3] + rng.normal(0.0, 0.004, 3)).tolist())
    sup._q_target = None if rng.random() < 0.5 else q + rng.normal(0.0, 1e-4, 6)
    sup._qd_sent = None if rng.random() < 0.3 else qd + rng.normal(0.0, 1e-3, 6)
    cmd = JointCommand(None if rng.random() < 0.2 else q + qd * sup.dt, qd)
    return state, cmd, T, J, qd, v, force, push


def _run(sup, filter_fn, args):
    """(the command, the status, the kept values, the synced targets) of one filter call from ``sup``'s state."""
    sup.controller.synced = []
    cmd, status = filter_fn(*args)
    kept = {name: copy.deepcopy(getattr(sup, name)) for name in _KEPT}
    return cmd, status, kept, list(sup.controller.synced)


def _compare(sup, args) -> tuple[bool, str]:
    """Both filters from the same state (restored between): (whether they agree, the status code)."""
    state, cmd, T, J, qd, v, force, push = args
    before = {name: copy.deepcopy(getattr(sup, name)) for name in _KEPT}
    ref = _run(sup, sup._filter_python, (state, cmd, OK, T, J, qd, v, force, push))
    for name, value in before.items():
        setattr(sup, name, copy.deepcopy(value))
    got = _run(sup, lambda *a: fast_filter.run(sup, *a), (state, cmd, OK, T, J, qd, v, force, push))
    (c0, s0, k0, y0), (c1, s1, k1, y1) = ref, got
    same = (s0 == s1 and _close(c0.q, c1.q) and _close(c0.qd, c1.qd) and len(y0) == len(y1)
            and all(_close(a, b) for a, b in zip(y0, y1)))
    for name in _KEPT:
        a, b = k0[name], k1[name]
        same = same and (a == b if isinstance(a, (dict, set, frozenset, bool)) else
                         _close(None if a is None else np.asarray(a), None if b is None else np.asarray(b)))
    return same, s0.code


def _sweep(kin, monkeypatch, n=1500, seed=3, mutated=False):
    """``n`` random cases (every other one in a workspace box 2 mm wide about the probe): (their status codes, the
    cases where the two filters differ)."""
    sup = _supervisor(kin, monkeypatch, mutated)
    rng, codes, failures = np.random.default_rng(seed), [], []
    for i in range(n):
        args = _case(rng, kin, sup)
        p = args[2][:3, 3]
        sup.workspace = Workspace(p - 0.001, p + 0.001) if i % 2 else None
        same, code = _compare(sup, args)
        codes.append(code)
        if not same:
            failures.append((i, code))
    return codes, failures


def test_the_kernel_is_the_reference_on_every_branch(kin, monkeypatch):
    codes, failures = _sweep(kin, monkeypatch)
    assert not failures, failures[:10]
    seen = {kind: sum(kind in code.removeprefix("safety_").split("+") for code in codes)
            for kind in fast_filter.KINDS}
    assert all(count >= 20 for count in seen.values()), seen  # every bound acted, on its own and with others
    assert sum(code == "ok" for code in codes) >= 20  # and commands no bound changes


def test_the_held_axis_correction_and_the_push_across_the_axis(kin, monkeypatch):
    """The governor on a push 30 and 80 degrees off the probe axis (its axis correction, then the smallest change),
    in contact with the slew out of the way, and out of contact (the axis alone)."""
    sup = _supervisor(kin, monkeypatch)
    T, J = kin.forward_and_jacobian(HOME_Q)
    axis, side = T[:3, 2], np.cross(T[:3, 2], [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    qd = np.linalg.pinv(J) @ np.r_[0.03 * axis, np.zeros(3)]  # 30 mm/s into the tissue
    state = robot_state(kin, HOME_Q, force_n=7.5)
    for tilt, force in ((math.radians(30), 7.5), (math.radians(80), 7.5), (0.0, 0.5)):
        push = None if force < 1.0 else math.cos(tilt) * axis + math.sin(tilt) * side
        sup._entry_cap = sup._fast.state[S_CAP] = 0.1
        sup._held_bound, sup._v_out, sup._q_target, sup._qd_sent = -0.002, None, None, None
        same, code = _compare(sup, (state, JointCommand(HOME_Q + qd * sup.dt, qd), T, J, qd, J @ qd, force, push))
        assert same and "held_force" in code, (tilt, code)


def test_a_mutated_reference_or_kind_map_fails_the_comparison(kin, monkeypatch):
    def damped_less(J, qd, change, damping=1e-2):
        return corrected_joint_velocity(J, qd, change, 1e-4)

    with monkeypatch.context() as mp:
        mp.setattr(safety_filter, "corrected_joint_velocity", damped_less)
        assert _sweep(kin, mp, n=200, mutated=True)[1]
    with monkeypatch.context() as mp:
        swapped = list(fast_filter.KIND_SETS)
        swapped[fast_filter.K_WS], swapped[fast_filter.K_SLEW] = swapped[fast_filter.K_SLEW], swapped[fast_filter.K_WS]
        mp.setattr(fast_filter, "KIND_SETS", tuple(swapped))
        assert _sweep(kin, mp, n=200)[1]


def test_which_supervisors_take_the_kernel(kin, monkeypatch):
    state = robot_state(kin, HOME_Q)
    monkeypatch.setenv("FORCEU_TICK", "python")
    python = SafetySupervisor(_Stub(), kin, SafetyLimits())
    python.reset(state)
    assert python._fast is None  # the reference runs: _filter never reaches the kernel
    sup = _supervisor(kin, monkeypatch)
    assert safety_filter.kernel_eligible(sup) and safety_filter.kernel_eligible(sup, fused=True)
    monkeypatch.setattr(SafetySupervisor, "_servo_target", lambda self, cmd, qd, qd_eff: None)
    sup.reset(state)
    assert not sup._filter_compiled() and not safety_filter.kernel_eligible(sup, fused=True)
    monkeypatch.undo()
    monkeypatch.setenv("FORCEU_TICK", "compiled")
    sup = _supervisor(kin, monkeypatch)
    monkeypatch.setattr(safety_filter, "half_space_change", lambda *a: np.zeros(3))  # a helper replaced
    sup.reset(state)
    assert not sup._filter_compiled()
    monkeypatch.undo()
    monkeypatch.setenv("FORCEU_TICK", "compiled")
    sup = _supervisor(kin, monkeypatch)
    sup._filter = sup._filter  # on the instance: the fused tick must call it, the kernel inside _filter may run
    assert safety_filter.kernel_eligible(sup) and not safety_filter.kernel_eligible(sup, fused=True)


def test_the_fused_tick_filters_in_its_own_call(kin, monkeypatch):
    from controllers.admittance import AdmittanceController
    from controllers.position import PositionController

    monkeypatch.setenv("FORCEU_TICK", "compiled")
    state = robot_state(kin, HOME_Q)
    for controller in (PositionController(kin), AdmittanceController(kin)):
        sup = SafetySupervisor(controller, kin, SafetyLimits())
        sup.reset(state)
        assert sup._fused is not None and sup._fused.filter.fb[fast_filter.B_DO] == 1.0, type(controller)
        monkeypatch.setattr(safety_filter, "REFERENCE", {**safety_filter.REFERENCE, "_slew": lambda *a: None})
        sup.reset(state)
        assert sup._fused.filter.fb[fast_filter.B_DO] == 0.0  # then _filter runs in Python after the call
        monkeypatch.undo()
        monkeypatch.setenv("FORCEU_TICK", "compiled")
