"""The supervisor and the controller it wraps in one kernel call a tick (``FORCEU_TICK=compiled``; issue 33).

On the compiled tick the supervisor's common path was three kernel calls with Python between them: its force
checks (``controllers.fast_safety.force_checks``), the wrapped controller's law (``controllers.fast``: its state
packed into an array, the kernel, unpacked) and its decision (``controllers.fast_safety.decision``). Here the three
kernels run inside one: :func:`position_supervised` and :func:`hybrid_supervised` call the very same ``njit``
functions in the same order on the same arrays — the force checks, the probe-tilt bound, the law, the finiteness of
the command and the decision —, so the command, every value kept and every decision are those of the three calls
bit for bit (``tests/controllers/test_controllers_fast_tick.py``); what is saved is two dispatches, their argument
conversions, the writable copies of the FK memo the position law's commanded-joint FK evicted (it is now computed
outside the memo, which the world's contact tick then reads), and the Python between the calls. The episode loop's
call, ``SafetySupervisor.compute_sampled(state, smoother)``, also samples the smoother's reference inside the kernel
(``controllers.fast.smoother_reference``, the function ``ChunkSmoother.reference`` calls: the same pose and twist).

Where the decision does not leave the command alone, the same call goes on into the compiled command filter
(``controllers.fast_filter.filter_tick``: steps 3-6, to about 1e-16 of ``CommandFilter._filter_python``, not bit
for bit), and Python only keeps its bookkeeping (``fast_filter.settle``: the kinds counted, the wrapped controller
synced); a supervisor whose filter methods are replaced (``safety_filter.kernel_eligible``) gets ``sup._filter``
after the call instead.

What stays Python, as before: the force ceiling of a force loop (``controllers.held_force.ForceCeiling``: updated
before the kernel, its three values put back where the kernel finds a stop, so a stop tick leaves it as the
reference does), a protective stop and its retract (the kernel returns the fault and the contact force and
``SafetySupervisor.compute`` goes on from there) and a non-finite command's hold. The QP admittance (DAQP between
its law and the decision) takes two calls: its checks and law in one (:func:`admittance_supervised`), then DAQP,
then the decision and the filter in one (:func:`decided`). Which supervisors get the fused call: :func:`fused_for`;
``FUSED = False`` gives the three calls back (the filter then one call of its own). Measured: docs/twin.md, "One
kernel call a tick for the supervisor and its controller" and "The command filter compiled".
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import OK, ControlStatus, JointCommand, Reference, abs_max_ratio, hold_command
from controllers.fast import (_SATURATED, _pack_force_loop, _unpack_force_loop, admittance_tick, hybrid_tick,
                              position_tick, smoother_reference)
from controllers.fast_filter import B_DO, B_DONE, FilterBuf, filter_tick, pack, settle
from controllers.fast_safety import keep_decision, pack_v_out
from controllers.fast_safety_decide import decide
from controllers.fast_safety_kernels import force_checks_tick
from controllers.fast_safety_layout import FAULTS
from controllers.held_force import capped_reference, keep_setpoint
from controllers.qp import QPProblem, solve_velocity_qp
from controllers.safety_filter import kernel_eligible
from twin.fast import writable
from twin.jit import njit

TILT_CODE, HARD_CODE = len(FAULTS), len(FAULTS) + 1  # the kernel's stop codes beyond the force checks' faults
STOP_FAULTS = (*FAULTS, "probe_tilt", None)  # code -> the fault SafetySupervisor.compute latches (None: |F| alone)
_NONE: frozenset = frozenset()
FUSED = True  # False: the three calls of before (controllers.fast_safety, controllers.fast), for tests and A/Bs


@njit(cache=True)
def _stop(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt):
    """The force checks (``force_checks_tick``) and the probe-tilt bound: 0, or the stop code (a fault of
    ``FAULTS``, ``TILT_CODE``, ``HARD_CODE``: |F| at the hard limit with no fault). ``tilt``: (has a tilt bound,
    its cosine, the hard limit, the touch force)."""
    code = force_checks_tick(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw)
    contact = pre[2]
    if code == 0 and tilt[0] > 0.5 and tilt[3] <= contact < tilt[2] and -pre[5] < tilt[1] * contact:
        code = TILT_CODE
    if code == 0 and contact >= tilt[2]:
        code = HARD_CODE
    return code


@njit(cache=True)
def _finite(x):
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def _decided(s, p, T, J, qd, q, q_cmd, force, has_push, w, v_out, pressed, box, lo, hi, out, v, res, fb):
    """After the law: the command's finiteness (res[2] = 1: not finite, no decision), else the decision (res[3]),
    and where it does not leave the command alone and ``fb[B_DO]`` is set, the filter (``filter_tick``: the
    command's target ``q_cmd``, the rest in ``fb``)."""
    if not (_finite(qd) and _finite(q_cmd)):
        res[2] = 1.0
        return
    alone = decide(s, p, T, J, qd, q, force, has_push, w, v_out, pressed, box, lo, hi, out, v)
    res[3] = 1.0 if alone else 0.0
    if not alone and fb[B_DO] > 0.5:
        filter_tick(s, p, T, J, qd, v, q, force, has_push, out[:3], out[3] > 0.5, out[4], v_out, box, lo, hi, q_cmd,
                    fb)


@njit(cache=True)
def decided(s, p, T, J, qd, q, q_cmd, force, has_push, w, v_out, pressed, box, lo, hi, out, v, res, fb):
    """:func:`_decided` as its own call: the QP admittance's second call a tick (after DAQP)."""
    _decided(s, p, T, J, qd, q, q_cmd, force, has_push, w, v_out, pressed, box, lo, hi, out, v, res, fb)


@njit(cache=True)
def position_supervised(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt,
                        sample, Ra, pos, vel, Tc, Jc, q, Tr, twist_ref, cp, q_cmd, qd,
                        force, has_push, v_out, pressed, box, lo, hi, out, v, res, fb):
    """One supervised tick of ``PositionController``: the stop checks, ``position_tick`` (``Tc``, ``Jc`` at the
    commanded joints ``q_cmd``, advanced in place), the command's finiteness, the decision and the filter
    (:func:`_decided`). ``res``: (stop code,
    q̇ scaled, not finite, left alone). With ``sample`` the reference (``Tr``, ``twist_ref``) is first sampled from the
    smoother's anchor ``Ra``, coordinates ``pos`` and their rates ``vel`` (``smoother_reference``)."""
    if sample:
        smoother_reference(Ra, pos, vel, Tr, twist_ref)
    res[0] = _stop(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt)
    if res[0] != 0.0:
        return
    res[1] = 1.0 if position_tick(Tc, Jc, q, Tr, twist_ref, cp, q_cmd, qd) else 0.0
    _decided(s, p, T, J, qd, q, q_cmd, force, has_push, w, v_out, pressed, box, lo, hi, out, v, res, fb)


@njit(cache=True)
def hybrid_supervised(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt,
                      sample, Ra, pos, vel, q, Tr, twist_ref, ref_force, measured_n, cp, cst, q_cmd, has_cmd, qd,
                      force, has_push, v_out, pressed, box, lo, hi, out, v, res, fb):
    """One supervised tick of ``HybridForceController``: the reference sampled (with ``sample``), the stop checks,
    ``hybrid_tick``, the command's finiteness, the decision and the filter; ``res`` as :func:`position_supervised`'s."""
    if sample:
        smoother_reference(Ra, pos, vel, Tr, twist_ref)
    res[0] = _stop(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt)
    if res[0] != 0.0:
        return
    res[1] = 1.0 if hybrid_tick(T, J, q, Tr, twist_ref, ref_force, measured_n, cp, cst, q_cmd, has_cmd, qd) else 0.0
    _decided(s, p, T, J, qd, q, q_cmd, force, has_push, w, v_out, pressed, box, lo, hi, out, v, res, fb)


@njit(cache=True)
def admittance_supervised(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt, sample, Ra, pos, vel,
                          q, Tr, twist_ref, ref_force, measured_n, wx, wy, ap, st, qp_p, lim, P, qv, lb, ub, G, h, res):
    """The first of the QP admittance's two calls a tick: the reference sampled (with ``sample``), the stop checks
    and ``admittance_tick`` (the admittance, the desired twist and the QP of the default limits); ``res[0]`` the
    stop code. DAQP, then the decision and the filter (:func:`decided`) follow."""
    if sample:
        smoother_reference(Ra, pos, vel, Tr, twist_ref)
    res[0] = _stop(w, J, qd_meas, T, flange, has_flange, tick, s, p, pre, tw, tilt)
    if res[0] != 0.0:
        return
    admittance_tick(T, J, q, Tr, twist_ref, ref_force, measured_n, wx, wy, ap, st, qp_p, lim, P, qv, lb, ub, G, h)


# ---------------------------------------------------------------------------------------------- the supervisor's side


def fused_for(sup):
    """The fused tick for ``sup`` (one of :class:`FusedTick`'s), or None: only where the supervisor's checks are
    compiled (``sup._fast``), its controller is exactly ``PositionController`` or ``HybridForceController`` on its
    compiled law (no subclass, no method replaced on the instance); the QP admittance's is two calls (its
    checks and law, DAQP, its decision)."""
    from controllers.admittance import AdmittanceController
    from controllers.hybrid import HybridForceController
    from controllers.position import PositionController

    c = sup.controller
    fused = {PositionController: position_fused, HybridForceController: hybrid_fused,
             AdmittanceController: admittance_fused}.get(type(c))
    methods = ("compute", "sync", "_law", "_finish")
    if (not FUSED or fused is None or sup._fast is None or getattr(c, "_fast", None) is None
            or set(methods) & set(vars(c)) or not all(_as_defined(type(c), name) for name in methods)):
        return None
    return FusedTick(sup, fused)


def _as_defined(cls, name: str) -> bool:
    """Whether ``cls.name`` is absent or the function its own module defines under that name (not a test's or a
    script's replacement set on the class)."""
    fn = getattr(cls, name, None)
    return fn is None or (getattr(fn, "__module__", None) == cls.__module__
                          and getattr(fn, "__qualname__", None) == f"{cls.__name__}.{name}")


class FusedTick:
    """A supervisor's buffers for the fused call and the function that makes it (``position_fused``,
    ``hybrid_fused`` or ``admittance_fused``): ``tick(sup, state, ref, smoother, T, J, magnitude)`` returns the tick's
    (command, status), or (None, fault, contact) where the checks found a stop (``SafetySupervisor.compute`` latches
    it)."""

    def __init__(self, sup, fn):
        lim = sup.limits
        cos_tilt = sup._cos_tilt
        self.tilt = np.array([0.0 if cos_tilt is None else 1.0, 0.0 if cos_tilt is None else cos_tilt,
                              lim.hard_force_n, lim.touch_force_n])
        self.res = np.zeros(4)
        self.out, self.v = np.empty(6), np.empty(6)
        self.Tr, self.twist_ref = np.empty((4, 4)), np.empty(6)  # a reference sampled in the kernel
        self._R0, self._v0 = np.zeros((3, 3)), np.zeros(6)  # the sampling's arguments where there is none
        self.filter = FilterBuf()  # the filter's buffer: compiled in the same call where it applies
        self.filter.fb[B_DO] = 1.0 if kernel_eligible(sup, fused=True) else 0.0
        self.tick = fn

    def source(self, ref, smoother):
        """(the reference, whether the kernel samples it, the smoother's anchor, coordinates and rates): ``ref``
        as given, or with ``smoother`` (``SafetySupervisor.compute_sampled``) one whose pose and twist the kernel
        writes (``controllers.fast.smoother_reference``, as ``ChunkSmoother.reference`` computes them) and its force
        target."""
        if smoother is None:
            return ref, False, self._R0, self._v0, self._v0
        return (Reference(self.Tr, self.twist_ref, smoother._force_n), True, smoother._R_anchor, smoother._pos,
                smoother._vel)

    def _common(self, sup, state, magnitude):
        """This tick's shared arguments: (the FT reading, the flange reading (the FT one where there is none), whether
        there is one, whether the push direction applies); writes the last commanded velocity into ``v_out``."""
        flange = getattr(state, "flange_wrench", None)
        w = state.wrench
        pack_v_out(sup)
        self.res[:] = 0.0
        self.filter.fb[B_DONE] = 0.0
        return (w, flange if flange is not None else w, flange is not None, magnitude >= sup.limits.touch_force_n)


def _settle(sup, state, fused, cmd, status, T, J, magnitude, has_push):
    """The Python after the kernel (no stop): a non-finite command's hold, the decision's bookkeeping
    (``controllers.fast_safety.decision``'s), the command left alone, the kernel's filter settled or ``_filter``."""
    res, out, v = fused.res, fused.out, fused.v
    if res[2] > 0.5:  # SafetySupervisor.compute's non-finite branch
        sup._count({"non_finite_command"})
        sup._sync(state.q)
        sup._v_out, sup._qd_sent = (0.0, 0.0, 0.0), np.zeros(6)
        return hold_command(state), ControlStatus(False, "non_finite_command")
    keep_decision(sup, out)
    qd = cmd.qd
    if res[3] > 0.5:
        sup._count(_NONE)
        sup._q_target, sup._qd_sent = None, qd
        sup._v_out = tuple(v[:3].tolist())
        return cmd, status
    if fused.filter.fb[B_DONE] > 0.5:  # filtered in the kernel call
        return settle(sup, state, cmd, status, qd, v, fused.filter.fb)
    return sup._filter(state, cmd, status, T, J, qd, v.copy(), magnitude, out[:3].copy() if has_push else None)


def position_fused(sup, state, ref, smoother, T, J, magnitude):
    """``SafetySupervisor.compute``'s common path around ``PositionController`` in one kernel call (at ``ref``, or
    at ``smoother``'s reference sampled in it)."""
    c, f, fused = sup.controller, sup._fast, sup._fused
    ref, sample, Ra, pos, vel = fused.source(ref, smoother)
    kept = c._q_cmd
    if kept is None or abs_max_ratio((kept - state.q).tolist()) > c.resync:  # PositionController's resync
        c._q_cmd = state.q.copy()
    Tc, Jc = c.kin.forward_and_jacobian(c._q_cmd, memo=False)  # fresh writable arrays; the memo keeps state.q's
    Tw, Jw = writable(T, J)
    w, flange, has_flange, has_push = fused._common(sup, state, magnitude)
    q_cmd, qd = np.array(c._q_cmd, dtype=float), np.empty(6)
    res, fb = fused.res, fused.filter.fb
    pack(sup, fb, True)
    position_supervised(w, Jw, state.qd, Tw, flange, has_flange, sup._tick, f.state, f.params, f.pre, f.tw,
                        fused.tilt, sample, Ra, pos, vel, Tc, Jc, state.q, ref.T_base_probe, ref.twist, c._fast,
                        q_cmd, qd,
                        magnitude, has_push, f.v_out, sup._held_pressed, sup._box_arr, sup._lo, sup._hi,
                        fused.out, fused.v, res, fb)
    if res[0] != 0.0:  # the reference never reached the law on a stop tick: its resync undone
        c._q_cmd = kept
        return None, STOP_FAULTS[int(res[0])], float(f.pre[2])
    c._q_cmd = q_cmd
    cmd = JointCommand(q_cmd.copy(), qd)
    return _settle(sup, state, fused, cmd, _SATURATED if res[1] > 0.5 else OK, T, J, magnitude, has_push)


def _capped(c, state, ref):
    """A force loop's reference under its force ceiling, as its ``capped_compute`` takes it
    (``controllers.held_force.capped_reference``), and the ceiling's three values before (None without a ceiling),
    which :func:`_restore` puts back where the kernel finds a stop (the reference never reaches the law there)."""
    ceiling = c.force_ceiling
    kept = None if ceiling is None else (ceiling.share, ceiling.ceiling_n, ceiling._falling)
    return capped_reference(c, state, ref), kept


def _restore(c, kept) -> None:
    if kept is not None:
        c.force_ceiling.share, c.force_ceiling.ceiling_n, c.force_ceiling._falling = kept


def hybrid_fused(sup, state, ref, smoother, T, J, magnitude):
    """``SafetySupervisor.compute``'s common path around ``HybridForceController`` (its ``capped_compute``: the
    force ceiling, the law, the set-point it regulated) in one kernel call (the reference as ``position_fused``'s)."""
    c, f, fused = sup.controller, sup._fast, sup._fused
    ref, sample, Ra, pos, vel = fused.source(ref, smoother)
    ref, kept = _capped(c, state, ref)
    Tw, Jw = writable(T, J)
    w, flange, has_flange, has_push = fused._common(sup, state, magnitude)
    st = c._fast_state
    _pack_force_loop(c, st)
    has = c._q_cmd is not None
    q_cmd = np.array(c._q_cmd, dtype=float) if has else np.empty(6)
    qd, res, fb = np.empty(6), fused.res, fused.filter.fb
    pack(sup, fb, True)
    hybrid_supervised(w, Jw, state.qd, Tw, flange, has_flange, sup._tick, f.state, f.params, f.pre, f.tw,
                      fused.tilt, sample, Ra, pos, vel, state.q, ref.T_base_probe, ref.twist, float(ref.force_n),
                      state.normal_force_n, c._fast, st, q_cmd, has, qd, magnitude, has_push, f.v_out,
                      sup._held_pressed, sup._box_arr, sup._lo, sup._hi, fused.out, fused.v, res, fb)
    if res[0] != 0.0:
        _restore(c, kept)
        return None, STOP_FAULTS[int(res[0])], float(f.pre[2])
    _unpack_force_loop(c, st)
    c._q_cmd = q_cmd
    keep_setpoint(c, ref)
    cmd = JointCommand(q_cmd.copy(), qd)
    return _settle(sup, state, fused, cmd, _SATURATED if res[1] > 0.5 else OK, T, J, magnitude, has_push)


def admittance_fused(sup, state, ref, smoother, T, J, magnitude):
    """``SafetySupervisor.compute``'s common path around ``AdmittanceController`` (its ``capped_compute``): the
    checks and the law's QP in one kernel call (the reference as ``position_fused``'s), DAQP, then the decision
    (``SafetySupervisor._checked``)."""
    c, f, fused = sup.controller, sup._fast, sup._fused
    ref, sample, Ra, pos, vel = fused.source(ref, smoother)
    ref, kept = _capped(c, state, ref)
    ap, qp_p, lim = c._fast
    Tw, Jw = writable(T, J)
    w, flange, has_flange, _ = fused._common(sup, state, magnitude)
    st = c._fast_state
    _pack_force_loop(c, st)
    (st[5], st[6], st[7]), (st[8], st[9], st[10]), st[11] = c.e, c.e_dot, c.w_z
    buf = np.empty(61)  # this tick's QP (kept as last_problem, so fresh each tick): P, q, lb, ub, G, h
    P, qv, lb, ub = buf[:36].reshape(6, 6), buf[36:42], buf[42:48], buf[48:54]
    G, h, res = buf[54:60].reshape(1, 6), buf[60:61], fused.res
    admittance_supervised(w, Jw, state.qd, Tw, flange, has_flange, sup._tick, f.state, f.params, f.pre, f.tw,
                          fused.tilt, sample, Ra, pos, vel, state.q, ref.T_base_probe, ref.twist,
                          float(ref.force_n), state.normal_force_n, float(w[0]), float(w[1]), ap, st, qp_p, lim, P,
                          qv, lb, ub, G, h, res)
    if res[0] != 0.0:
        _restore(c, kept)
        return None, STOP_FAULTS[int(res[0])], float(f.pre[2])
    _unpack_force_loop(c, st)
    v = st[5:12].tolist()
    c.e, c.e_dot, c.w_z = v[:3], v[3:6], v[6]
    problem = QPProblem(P, qv, G, h, lb, ub)
    c.last_problem = problem
    cmd, status = c._finish(state, solve_velocity_qp(problem, c.solver))
    keep_setpoint(c, ref)
    return _checked(sup, state, cmd, status, T, J, magnitude)


def _checked(sup, state, cmd, status, T, J, magnitude):
    """``SafetySupervisor._checked`` in one kernel call (:func:`decided`: the finiteness, the decision and the
    filter), then :func:`_settle`."""
    f, fused = sup._fast, sup._fused
    qd = np.asarray(cmd.qd, dtype=float)
    fb, has_q = fused.filter.fb, cmd.q is not None
    pack(sup, fb, has_q)
    Tw, Jw = writable(T, J)
    has_push = magnitude >= sup.limits.touch_force_n
    fused.res[:] = 0.0
    decided(f.state, f.params, Tw, Jw, qd, state.q, np.asarray(cmd.q, dtype=float) if has_q else qd, magnitude,
            has_push, np.asarray(state.wrench, dtype=float), pack_v_out(sup), sup._held_pressed, sup._box_arr,
            sup._lo, sup._hi, fused.out, fused.v, fused.res, fb)
    return _settle(sup, state, fused, cmd, status, T, J, magnitude, has_push)
