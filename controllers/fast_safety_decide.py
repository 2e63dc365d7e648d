"""The compiled supervisor's second call a tick (``controllers.fast_safety_kernels`` has the first, its parts and the
rules they all follow): :func:`decide` — the held-force governor's bound (``HeldForceGovernor.update``,
``SafetySupervisor._held_entry``), the stoppable speed (``TissueBound.stoppable_speed_m_s``) and its recovery, and
the no-intervention decision (``SafetySupervisor._no_intervention``), each the reference's arithmetic on scalars in
the reference's order, bit for bit; the products J q̇ of the command and R F of the reading summed in order
(numpy's OpenBLAS products: about 1e-16 apart).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.fast_safety_kernels import _direction, _pmax, _pmin
from controllers.fast_safety_layout import (H_ENG, H_INT, P_ACCEL, P_DAMP, P_DT, P_FLIM, P_HAS_HELD, P_H_APPROACH,
                                            P_H_BACKOFF, P_H_INTEGRAL, P_H_LIMIT, P_H_MAXB, P_H_RAMP, P_H_RELEASE,
                                            P_JOINT_SPEED, P_KB, P_KRATE, P_PROBE_SPEED, P_REACH, P_REACT, P_RECOVERY,
                                            P_SCALE, P_SOFT, P_TOUCH, S_CAP, S_MAG, S_SPEED)
from controllers.safety_limits import SHOULDER_HEIGHT_M, UR7E_REACH_M
from twin.jit import njit


@njit(cache=True)
def _held_update(s, p, force, pressing):
    """``HeldForceGovernor.update``: (whether it acts, its bound [m/s])."""
    excess = force - p[P_H_LIMIT]
    engaged = excess >= -(p[P_H_RELEASE] if s[H_ENG] > 0.5 else p[P_H_RAMP])
    s[H_ENG] = 1.0 if engaged else 0.0
    if not engaged:
        s[H_INT] = 0.0
        return False, 0.0
    if excess > 0.0:
        base, low = _pmax(0.0, s[H_INT]), 0.0
    else:
        base, low = s[H_INT], -p[P_H_MAXB] if pressing else _pmin(0.0, s[H_INT])
    s[H_INT] = _pmin(p[P_H_MAXB], _pmax(low, base + p[P_H_INTEGRAL] * excess * p[P_DT]))
    gain = p[P_H_APPROACH] if excess <= 0.0 else p[P_H_BACKOFF]
    return True, _pmax(-p[P_H_MAXB], -(gain * excess + s[H_INT]))


@njit(cache=True)
def stoppable_speed(p, force):
    """``TissueBound.stoppable_speed_m_s``."""
    f = _pmax(force, 0.0)
    room = p[P_FLIM] - f
    if room <= 0.0:
        return 0.0
    scale, c = p[P_SCALE], p[P_DAMP]
    a = p[P_KRATE] * (scale + _pmax(f, 0.0)) * p[P_REACT]
    b = a + f * c
    v = 2.0 * room / (b + math.sqrt(b * b + 4.0 * a * c * room))
    k = p[P_KRATE] * p[P_REACT]
    for _ in range(6):
        grown = (scale + f) * math.exp(k * v)
        excess = (grown - scale) * (1.0 + c * v) - p[P_FLIM]
        v -= excess / (k * grown * (1.0 + c * v) + (grown - scale) * c)
    return _pmax(v, 0.0)


@njit(cache=True)
def entry_bound_kind(s, p, force, held, has_bound, bound):
    """``SafetySupervisor._entry_bound``: (the speed, which bound sets it: 0 the stoppable speed, 1 the soft-force
    barrier, 2 the held-force governor's bound; the order of ``controllers.fast_filter.KINDS``)."""
    allowed, kind = s[S_CAP], 0
    if force >= 0.5 * p[P_SOFT]:
        barrier = _pmax(-0.01, p[P_KB] * (p[P_SOFT] - force))
        if barrier <= allowed:
            allowed, kind = barrier, 1
    if held and has_bound and bound < allowed:
        allowed, kind = bound, 2
    return allowed, kind


@njit(cache=True)
def _entry_bound(s, p, force, held, has_bound, bound):
    """``SafetySupervisor._entry_bound``'s speed."""
    return entry_bound_kind(s, p, force, held, has_bound, bound)[0]


@njit(cache=True)
def _governor(s, p, force, has_push, push, T, v_out, pressed):
    """``SafetySupervisor._held_entry``: (whether a bound acts, the bound [m/s])."""
    if p[P_HAS_HELD] < 0.5:
        return False, 0.0
    acts, bound = _held_update(s, p, force, pressed)
    if not acts or v_out[0] < 0.5 or force < p[P_TOUCH]:
        return acts, bound
    n = push if has_push else T[:3, 2].copy()
    last = n[0] * v_out[1] + n[1] * v_out[2] + n[2] * v_out[3]
    return True, _pmax(bound, last - p[P_ACCEL] * p[P_DT])


@njit(cache=True)
def _left_alone(s, p, T, v, qd, q, force, has_push, push, v_out, has_bound, bound, box, lo, hi):
    """``SafetySupervisor._no_intervention``."""
    dt = p[P_DT]
    v0, v1, v2 = v[0], v[1], v[2]
    if v_out[0] > 0.5 and force >= p[P_TOUCH]:
        d0, d1, d2 = v0 - v_out[1], v1 - v_out[2], v2 - v_out[3]
        step = p[P_ACCEL] * dt
        if d0 * d0 + d1 * d1 + d2 * d2 > step * step:
            return False
    if T[0, 2] * v0 + T[1, 2] * v1 + T[2, 2] * v2 > _entry_bound(s, p, force, not has_push, has_bound, bound):
        return False
    if has_push and push[0] * v0 + push[1] * v1 + push[2] * v2 > _entry_bound(s, p, force, True, has_bound, bound):
        return False
    n0, n1, n2 = T[0, 3] + v0 * dt, T[1, 3] + v1 * dt, T[2, 3] + v2 * dt
    if box[6] > 0.5 and not (box[0] <= n0 <= box[3] and box[1] <= n1 <= box[4] and box[2] <= n2 <= box[5]):
        return False
    r2 = n2 - SHOULDER_HEIGHT_M
    if math.sqrt(n0 * n0 + n1 * n1 + r2 * r2) > UR7E_REACH_M - p[P_REACH]:
        return False
    if math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) > p[P_PROBE_SPEED]:
        return False
    top = abs(qd[0])
    for i in range(1, 6):
        top = _pmax(top, abs(qd[i]))
    if top / p[P_JOINT_SPEED] > 1.0:
        return False
    for i in range(6):
        x = q[i] + qd[i] * dt
        if not (lo[i] <= x <= hi[i]):
            return False
    return True


@njit(cache=True)
def _matvec(A, x, out):
    """``out = A x`` summed in order (numpy's product uses OpenBLAS's order and FMAs: the same to about 1e-16)."""
    for r in range(A.shape[0]):
        acc = 0.0
        for c in range(A.shape[1]):
            acc += A[r, c] * x[c]
        out[r] = acc


@njit(cache=True)
def decide(s, p, T, J, qd, q, force, has_push, w, v_out, pressed, box, lo, hi, out, v):
    """The command's twist, the governor's bound, the stoppable speed and its recovery, and whether ``_filter`` would
    leave the command alone. Writes ``v``: J q̇ of the command ``qd``; ``w``: the FT reading (R F read where
    ``has_push``), ``v_out``: (set, the linear velocity last commanded (3)). Writes ``out``: [the push direction
    (3), the governor acts, its bound, the entry cap] and returns the decision."""
    _matvec(J, qd, v)
    push = out[:3]
    if has_push:
        Rw = np.empty(3)
        _matvec(T[:3, :3], w[:3], Rw)
        _direction(Rw, T, push)
    has_bound, bound = _governor(s, p, force, has_push, push, T, v_out, pressed)
    if force != s[S_MAG]:  # the reading is held between 100 Hz samples: solve once per sample
        s[S_MAG], s[S_SPEED] = force, stoppable_speed(p, force)
    s[S_CAP] = _pmin(s[S_SPEED], s[S_CAP] + p[P_RECOVERY] * p[P_DT])
    out[3], out[4], out[5] = 1.0 if has_bound else 0.0, bound, s[S_CAP]
    return _left_alone(s, p, T, v, qd, q, force, has_push, push, v_out, has_bound, bound, box, lo, hi)
