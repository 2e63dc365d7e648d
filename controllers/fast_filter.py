"""The safety supervisor's command filter compiled (``FORCEU_TICK=compiled``; issue 33): steps 3-6 of
``controllers.safety`` — the entry and held-force half-spaces, the workspace's, the contact slew, the probe and
joint speeds, the joint limits, the corrected joint velocity and the servo target — as one ``njit`` function,
:func:`filter_tick`, which ``controllers.fast_tick`` calls inside the fused tick's kernel (after the decision, where
it does not leave the command alone) and ``controllers.safety_filter.CommandFilter._filter`` calls where the tick is
not fused. ``CommandFilter._filter`` with its helpers (``controllers.barrier``, ``controllers.held_force``) stays the
Python reference, which ``FORCEU_TICK=python`` runs, and which a supervisor whose filter methods are replaced runs
(``controllers.safety_filter.kernel_eligible``).

The kernel is the reference's arithmetic on scalars in the reference's order, except where the reference calls
numpy's products and LAPACK: the dot and matrix products here are summed in order (OpenBLAS's order and FMAs: about
1e-16 apart), the half-spaces' least-squares solve is LAPACK's ``gelsd`` through numba (the same routine numpy calls,
rcond 1e-9), its one-row case the quotient it reduces to, and the two 3x3 solves of ``corrected_joint_velocity`` are
Gaussian elimination with partial pivoting (LAPACK's ``gesv`` on 3x3). So the last bits of a changed command differ
from the reference's, and which bounds act (the kinds) can differ only where a product lies within about 1e-16 of a
bound (``tests/controllers/test_controllers_fast_filter.py``).

The kinds come back as a bit mask (:data:`KINDS`, bit i the i-th), turned back into the reference's set and status
code by :func:`settle`; the filter's buffer (:class:`FilterBuf`) carries the override's state in and the command out.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import ControlStatus, JointCommand
from controllers.fast_safety import pack_v_out
from controllers.fast_safety_decide import entry_bound_kind
from controllers.fast_safety_kernels import _pmax
from controllers.fast_safety_layout import P_ACCEL, P_DT, P_JOINT_SPEED, P_PROBE_SPEED, P_REACH, P_TOUCH
from controllers.safety_limits import SHOULDER_HEIGHT_M, UR7E_REACH_M
from twin.fast import writable
from twin.jit import njit

KINDS = ("stoppable_speed", "soft_force", "held_force", "workspace", "contact_slew", "probe_speed", "joint_speed",
         "joint_limit")
K_STOP, K_SOFT, K_HELD, K_WS, K_SLEW, K_PROBE, K_JOINT, K_LIMIT = (1 << i for i in range(len(KINDS)))
KIND_SETS = tuple(frozenset(k for i, k in enumerate(KINDS) if m >> i & 1) for m in range(1 << len(KINDS)))
CODES = tuple("safety_" + "+".join(sorted(kinds)) for kinds in KIND_SETS)  # the reference's status code
MAX_NORMALS = 6  # the probe axis, the push, three faces of the box, the reach sphere
# the buffer (FilterBuf.fb): in — the servo target and the velocity last sent, their flags, the command's target's;
# out — the joint velocity, the servo target, the probe's commanded linear velocity, the kinds, done
B_TGT, B_SENT, B_QD, B_TGT_OUT, B_VO = 0, 6, 12, 18, 24
B_HAS_TGT, B_HAS_SENT, B_HAS_Q, B_KINDS, B_DO, B_DONE = 27, 28, 29, 30, 31, 32
BUF_SIZE = 33


@njit(cache=True)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _entry(s, p, force, held, has_bound, bound):
    """``SafetySupervisor._entry_bound``: (the speed, its kind's bit: K_STOP, K_SOFT or K_HELD)."""
    allowed, kind = entry_bound_kind(s, p, force, held, has_bound, bound)
    return allowed, 1 << kind


@njit(cache=True)
def _solve_active(v, normals, bounds, active, na, change):
    """``change = Nᵀ lstsq(N Nᵀ, b − N v)`` over the active rows (``half_space_change``'s round)."""
    G, r = np.empty((na, na)), np.empty(na)
    for a in range(na):
        i = active[a]
        r[a] = bounds[i] - _dot3(normals[i], v)
        for b in range(na):
            G[a, b] = _dot3(normals[i], normals[active[b]])
    if na == 1:
        x = r / G[0, 0]
    else:
        x = np.linalg.lstsq(G, r, 1e-9)[0]
    for j in range(3):
        acc = 0.0
        for a in range(na):
            acc += normals[active[a], j] * x[a]
        change[j] = acc


@njit(cache=True)
def half_space_change(v, normals, bounds, k, change):
    """``controllers.barrier.half_space_change`` on the first ``k`` rows of ``normals`` and ``bounds``: writes
    ``change``."""
    change[:] = 0.0
    active, is_active, w = np.empty(k, np.int64), np.zeros(k, np.bool_), np.empty(3)
    na = 0
    for _ in range(k):
        for j in range(3):
            w[j] = v[j] + change[j]
        added = 0
        for i in range(k):
            if not is_active[i] and _dot3(normals[i], w) > bounds[i] + 1e-12:
                active[na + added] = i
                added += 1
        if added == 0:
            break
        for a in range(na, na + added):
            is_active[active[a]] = True
        na += added
        _solve_active(v, normals, bounds, active, na, change)


@njit(cache=True)
def bounded_change(v, normals, bounds, k, has_axis, axis_change, change):
    """``controllers.held_force.bounded_change``: writes ``change``."""
    if not has_axis:
        half_space_change(v, normals, bounds, k, change)
        return
    w, extra = np.empty(3), np.empty(3)
    for j in range(3):
        w[j] = v[j] + axis_change[j]
    half_space_change(w, normals, bounds, k, extra)
    for j in range(3):
        change[j] = axis_change[j] + extra[j]


@njit(cache=True)
def held_axis_change(v, normals, k, bound, axis_change):
    """``controllers.held_force.held_axis_change``: whether it applies (writes ``axis_change``)."""
    cos = _dot3(normals[k - 1], normals[0])
    if cos < 0.3:
        return False
    m = -_pmax(0.0, (_dot3(normals[k - 1], v) - bound) / cos)
    for j in range(3):
        axis_change[j] = m * normals[0, j]
    return True


@njit(cache=True)
def outward_directions(p_next, box, reach, normals, bounds, k):
    """``controllers.barrier.outward_directions`` appended to ``normals`` (bound 0): the new row count."""
    if box[6] > 0.5:
        for i in range(3):
            sign = 1.0 if p_next[i] > box[3 + i] else -1.0 if p_next[i] < box[i] else 0.0
            if sign != 0.0:
                normals[k, :] = 0.0 * sign
                normals[k, i], bounds[k] = sign, 0.0
                k += 1
    r0, r1, r2 = p_next[0], p_next[1], p_next[2] - SHOULDER_HEIGHT_M
    n = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if n > reach:
        normals[k, 0], normals[k, 1], normals[k, 2], bounds[k] = r0 / n, r1 / n, r2 / n, 0.0
        k += 1
    return k


@njit(cache=True)
def _slew(p, v, change, normals, bounds, k, force, v_out):
    """``CommandFilter._slew``: updates ``change``; whether the slew acted."""
    if v_out[0] < 0.5 or force < p[P_TOUCH]:
        return False
    jump = np.empty(3)
    for j in range(3):
        jump[j] = v[j] + change[j] - v_out[1 + j]
    step = p[P_ACCEL] * p[P_DT]
    norm = math.sqrt(_dot3(jump, jump))
    if not norm > step:
        return False
    w, extra = np.empty(3), np.empty(3)
    for j in range(3):
        change[j] = change[j] - jump[j] * (1.0 - step / norm)
        w[j] = v[j] + change[j]
    half_space_change(w, normals, bounds, k, extra)
    for j in range(3):
        change[j] = change[j] + extra[j]
    return True


@njit(cache=True)
def _solve3(A, B, X):
    """``X = A⁻¹ B`` for a 3x3 ``A`` (copied) and 3xm ``B``: Gaussian elimination with partial pivoting."""
    M, R = A.copy(), B.copy()
    m = R.shape[1]
    for c in range(3):
        piv = c
        for r in range(c + 1, 3):
            if abs(M[r, c]) > abs(M[piv, c]):
                piv = r
        if piv != c:
            for j in range(3):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
            for j in range(m):
                R[c, j], R[piv, j] = R[piv, j], R[c, j]
        for r in range(c + 1, 3):
            f = M[r, c] / M[c, c]
            for j in range(c, 3):
                M[r, j] -= f * M[c, j]
            for j in range(m):
                R[r, j] -= f * R[c, j]
    for c in range(2, -1, -1):
        for j in range(m):
            acc = R[c, j]
            for r in range(c + 1, 3):
                acc -= M[c, r] * X[r, j]
            X[c, j] = acc / M[c, c]


@njit(cache=True)
def _mul(A, B, transpose_b, out):
    """``out = A B`` (``A Bᵀ`` with ``transpose_b``), summed in order."""
    n = B.shape[0] if transpose_b else B.shape[1]
    for i in range(A.shape[0]):
        for j in range(n):
            acc = 0.0
            for t in range(A.shape[1]):
                acc += A[i, t] * (B[j, t] if transpose_b else B[t, j])
            out[i, j] = acc


@njit(cache=True)
def corrected_joint_velocity(J, qd, change, out, damping=1e-2):
    """``controllers.barrier.corrected_joint_velocity``: writes ``out``."""
    Jv, Jw = J[:3], J[3:]
    G, A = np.empty((3, 3)), np.empty((3, 6))
    _mul(Jv, Jv, True, G)
    _solve3(G, Jv, A)  # (Jv Jvᵀ)⁻¹ Jv
    step = np.empty(6)
    for i in range(6):
        step[i] = A[0, i] * change[0] + A[1, i] * change[1] + A[2, i] * change[2]
    AJ = np.empty((6, 6))
    _mul(A.T, Jv, False, AJ)
    N = -AJ
    for i in range(6):
        N[i, i] += 1.0
    JwN, M = np.empty((3, 6)), np.empty((3, 3))
    _mul(Jw, N, False, JwN)
    _mul(JwN, JwN, True, M)
    for i in range(3):
        M[i, i] += damping
    rhs, y = np.empty((3, 1)), np.empty((3, 1))
    for i in range(3):
        rhs[i, 0] = Jw[i, 0] * step[0] + Jw[i, 1] * step[1] + Jw[i, 2] * step[2] + Jw[i, 3] * step[3] \
            + Jw[i, 4] * step[4] + Jw[i, 5] * step[5]
    _solve3(M, rhs, y)
    z = np.empty(6)
    for i in range(6):
        z[i] = JwN[0, i] * y[0, 0] + JwN[1, i] * y[1, 0] + JwN[2, i] * y[2, 0]
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += N[i, j] * z[j]
        out[i] = qd[i] + step[i] - acc


@njit(cache=True)
def _half_spaces(s, p, T, v, force, has_push, push, has_bound, bound, v_out, box, normals, bounds, change):
    """Steps 3 and 4: the entry, held-force and workspace half-spaces and the slew; writes ``change``,
    ``normals`` and ``bounds`` (their row count is not needed after), returns the kinds' bits."""
    kinds, k = 0, 2 if has_push else 1
    normals[0, 0], normals[0, 1], normals[0, 2] = T[0, 2], T[1, 2], T[2, 2]
    if has_push:
        normals[1, 0], normals[1, 1], normals[1, 2] = push[0], push[1], push[2]
    for i in range(k):  # the governor on the last: the push, or the axis where there is none
        bounds[i], kind = _entry(s, p, force, i == k - 1, has_bound, bound)
        if _dot3(normals[i], v) > bounds[i]:
            kinds |= kind
    axis_change = np.zeros(3)
    has_axis = (kinds & K_HELD) != 0 and held_axis_change(v, normals, k, bounds[k - 1], axis_change)
    change[:] = 0.0
    if kinds:
        bounded_change(v, normals, bounds, k, has_axis, axis_change, change)
    p_next, w = np.empty(3), np.empty(3)
    for j in range(3):
        p_next[j] = T[j, 3] + (v[j] + change[j]) * p[P_DT]
    k0 = k
    k = outward_directions(p_next, box, UR7E_REACH_M - p[P_REACH], normals, bounds, k)
    for j in range(3):
        w[j] = v[j] + change[j]
    for i in range(k0, k):
        if _dot3(normals[i], w) > 0.0:
            kinds |= K_WS
    if kinds & K_WS:
        bounded_change(v, normals, bounds, k, has_axis, axis_change, change)
    if _slew(p, v, change, normals, bounds, k, force, v_out):
        kinds |= K_SLEW
    return kinds


@njit(cache=True)
def _limits(p, J, qd, v, q, change, kinds, lo, hi, qd_eff):
    """Steps 5 and 6 on ``qd_eff`` (the corrected joint velocity, written here): the probe speed, the joint speed,
    the joint limits; returns the kinds' bits."""
    if kinds:
        corrected_joint_velocity(J, qd, change, qd_eff)
    else:
        qd_eff[:] = qd
    w = np.empty(3)
    for j in range(3):
        w[j] = v[j] + change[j]
    speed = math.sqrt(_dot3(w, w))
    scale = 1.0
    if speed > p[P_PROBE_SPEED]:
        scale, kinds = p[P_PROBE_SPEED] / speed, kinds | K_PROBE
    top = 0.0
    for i in range(6):
        qd_eff[i] = qd_eff[i] * scale
        top = _pmax(top, abs(qd_eff[i])) if i else abs(qd_eff[i])
    ratio = top / p[P_JOINT_SPEED]
    if ratio > 1.0:
        for i in range(6):
            qd_eff[i] = qd_eff[i] / ratio
        kinds |= K_JOINT
    for i in range(6):
        x = q[i] + qd_eff[i] * p[P_DT]
        if x < lo[i] or x > hi[i]:
            qd_eff[i] = 0.0
            kinds |= K_LIMIT
    return kinds


@njit(cache=True)
def _servo(p, J, qd, cmd_q, lo, hi, fb):
    """``CommandFilter._servo_target``'s arithmetic and the commanded linear velocity J q̇ (``fb``'s outputs)."""
    dt = p[P_DT]
    for r in range(3):
        acc = 0.0
        for c in range(6):
            acc += J[r, c] * fb[B_QD + c]
        fb[B_VO + r] = acc
    if fb[B_HAS_Q] < 0.5:
        return
    for i in range(6):
        start = fb[B_TGT + i] if fb[B_HAS_TGT] > 0.5 else cmd_q[i] - qd[i] * dt
        last = fb[B_SENT + i] if fb[B_HAS_SENT] > 0.5 else fb[B_QD + i]
        x = start + last * dt
        fb[B_TGT_OUT + i] = min(max(x, lo[i]), hi[i])


@njit(cache=True)
def filter_tick(s, p, T, J, qd, v, q, force, has_push, push, has_bound, bound, v_out, box, lo, hi, cmd_q, fb):
    """``CommandFilter._filter``'s arithmetic on a finite command: the kinds' bits (also in ``fb[B_KINDS]``; 0:
    the command left as it is), and in ``fb`` the joint velocity, the servo target (where the command has one)
    and the probe's commanded linear velocity. ``s``, ``p``: the supervisor's compiled state and parameters
    (``controllers.fast_safety``); ``push``, ``has_bound``, ``bound``, ``v_out``: the decision's (``decide``)."""
    normals, bounds, change = np.empty((MAX_NORMALS, 3)), np.empty(MAX_NORMALS), np.empty(3)
    kinds = _half_spaces(s, p, T, v, force, has_push, push, has_bound, bound, v_out, box, normals, bounds, change)
    qd_eff = fb[B_QD:B_QD + 6]
    kinds = _limits(p, J, qd, v, q, change, kinds, lo, hi, qd_eff)
    if kinds:
        _servo(p, J, qd, cmd_q, lo, hi, fb)
    fb[B_KINDS], fb[B_DONE] = float(kinds), 1.0
    return kinds


# ---------------------------------------------------------------------------------------------- the supervisor's side


class FilterBuf:
    """A supervisor's buffer for :func:`filter_tick` (``fb``) and the dummy arrays where an argument is absent."""

    def __init__(self):
        self.fb = np.zeros(BUF_SIZE)
        self.none3, self.none6 = np.zeros(3), np.zeros(6)


def pack(sup, fb, has_q: bool) -> None:
    """The override's state (the servo target, the velocity last sent) and whether the command has a target
    into ``fb``, its done flag cleared."""
    tgt, sent = sup._q_target, sup._qd_sent
    fb[B_HAS_TGT], fb[B_HAS_SENT], fb[B_HAS_Q], fb[B_DONE] = tgt is not None, sent is not None, has_q, 0.0
    if tgt is not None:
        fb[B_TGT:B_TGT + 6] = tgt
    if sent is not None:
        fb[B_SENT:B_SENT + 6] = sent


def settle(sup, state, cmd: JointCommand, status: ControlStatus, qd, v, fb) -> tuple[JointCommand, ControlStatus]:
    """The Python after :func:`filter_tick` (``CommandFilter._filter``'s bookkeeping): the kinds counted, the
    override's state kept, the wrapped controller synced, the command and status the reference returns."""
    mask = int(fb[B_KINDS])
    kinds = KIND_SETS[mask]
    sup._held_pressed = bool(mask & K_HELD)
    sup._count(kinds)
    if not mask:
        sup._q_target, sup._qd_sent = None, qd
        sup._v_out = tuple(v[:3].tolist())
        return cmd, status
    qd_eff = fb[B_QD:B_QD + 6].copy()
    sup._v_out = tuple(fb[B_VO:B_VO + 3].tolist())
    sup._qd_sent = qd_eff
    target = None
    if cmd.q is not None:
        target = sup._q_target = fb[B_TGT_OUT:B_TGT_OUT + 6].copy()
    sup._sync(state.q if target is None else target)
    return JointCommand(target, qd_eff), ControlStatus(status.ok, status.code if not status.ok else CODES[mask],
                                                       status.detail)


def run(sup, state, cmd, status, T, J, qd, v, force, push):
    """``sup._filter``'s arguments through :func:`filter_tick` (one kernel call) and :func:`settle`."""
    f, buf = sup._fast, sup._filter_buf
    fb = buf.fb
    pack(sup, fb, cmd.q is not None)
    cmd_q = buf.none6 if cmd.q is None else np.asarray(cmd.q, dtype=float)
    Tw, Jw = writable(T, J)
    has_bound = sup._held_bound is not None
    qd = np.asarray(qd, dtype=float)
    filter_tick(f.state, f.params, Tw, Jw, qd, np.asarray(v, dtype=float), state.q, force, push is not None,
                buf.none3 if push is None else np.asarray(push, dtype=float), has_bound,
                sup._held_bound if has_bound else 0.0, pack_v_out(sup), sup._box_arr, sup._lo, sup._hi, cmd_q, fb)
    return settle(sup, state, cmd, status, qd, v, fb)
