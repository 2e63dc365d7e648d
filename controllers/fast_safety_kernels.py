"""numba kernels of the safety supervisor's per-tick common path (``FORCEU_TICK=compiled``, see ``twin.fast``).

These kernels replace the Python of ``controllers.safety.SafetySupervisor.compute`` up to its decision:

* :func:`force_pre` — the F/T health monitor (``controllers.ft_monitor.FTMonitor.check``), the tool's inertia
  (``controllers.tool_inertia``: the centre-of-mass velocity, the load over the step each reading reflects) and the
  readings with it added back, the contact-force magnitude;
* :func:`force_post` — the 100 Hz body-push test (``SafetySupervisor._body_pushes``) and the flange channel's check
  (``controllers.flange_watch.FlangeWatch.check``);
* ``decide`` (in ``controllers.fast_safety_decide``) — the held-force governor's bound
  (``HeldForceGovernor.update``, ``SafetySupervisor._held_entry``), the stoppable speed
  (``TissueBound.stoppable_speed_m_s``) and its recovery, and the no-intervention decision
  (``SafetySupervisor._no_intervention``).

Each is the reference's arithmetic on scalars in the reference's order (Python floats and these kernels round the
same IEEE operations alike; ``min``/``max`` as Python's, NaN included: :func:`_pmin`, :func:`_pmax`), so the
decisions and the values kept (the governor's bound, the entry cap, the flange excess) are the reference's bit for
bit — but for the matrix-vector products (the twists J q̇ of the measured joints and of the command, the rotated
readings R F), which since issue 33's bit-changing cuts the kernels sum in order where the reference has numpy's
OpenBLAS products (their own order and FMAs): the same to about 1e-16 relative, so the kernels' values agree with
the reference's to that, not bit for bit (docs/twin.md, "Bit-changing cuts"). Each tick is two kernel calls:
:func:`force_checks_tick` (:func:`force_pre` and :func:`force_post` with their products) and ``decide`` (with the
command's twist). Where a command is not left alone, ``SafetySupervisor._filter`` changes it (a kernel of its own,
``controllers.fast_filter``, since 2026-12-25; the Python reference on ``FORCEU_TICK=python``). The
supervisor keeps the state of these checks in one float64 array (layouts: ``controllers.fast_safety_layout``) while
the compiled path runs; ``controllers.fast_safety.sync_python`` writes it back into the Python objects
(``FTMonitor``, ``FlangeWatch``, ``ToolInertia``, ``HeldForceGovernor``) whenever they are read.
"""

from __future__ import annotations

import math

import numpy as np

from controllers import ft_monitor as _ftm
from controllers.flange_watch import _ABS_TO_SIGMA
from controllers.fast_safety_layout import (C_CONTACT, C_HAS, C_RAW, F_ABS_D2, F_EXCESS, F_HAS_PREV, F_HAS_STEP, F_NS,
                                            F_OFF, F_OFFN, F_PREV, F_S, F_STEP, I_N, I_V, L_FORCE, L_HAS, L_P, L_TICK,
                                            L_V, M_ABS_D2, M_CHANGES, M_FRESH, M_HAS_LAST, M_HAS_STEP, M_LAST, M_NS,
                                            M_S, M_SAME_ALL, M_SAME_AXIS, M_STEP, M_TICK, P_DAMP, P_DT, P_FL_ALLOW,
                                            P_FL_AVG, P_FL_FROM, P_FL_HARD, P_FL_LIVE, P_FL_MIN, P_FL_NOISE, P_FL_OFFS,
                                            P_FL_SIGMAS, P_FL_TOUCH, P_KRATE, P_MASS, P_R, P_RATE_FROM, P_RATE_STOP,
                                            P_SCALE, P_TOUCH)
from controllers.safety_limits import FORCE_RATE_NOISE_SIGMAS
from twin.jit import njit
from twin.spec import SIM_DT


@njit(cache=True)
def _pmin(a, b):
    """Python's ``min(a, b)`` (the first unless the second is smaller; NaN as Python gives it)."""
    return b if b < a else a


@njit(cache=True)
def _pmax(a, b):
    """Python's ``max(a, b)``."""
    return b if b > a else a


@njit(cache=True)
def _ft_check(w, s):
    """``FTMonitor.check`` on the state array: the fault code (0: none; ``controllers.fast_safety_layout.FAULTS``)."""
    s[M_FRESH] = 0.0
    if s[M_CHANGES] >= _ftm.LIVE_AFTER_CHANGES:
        zero = True
        for i in range(6):
            if w[i] != 0.0:
                zero = False
        if zero:
            return 1
    s[M_TICK] += 1.0
    has_last = s[M_HAS_LAST] > 0.5
    fz = w[2]
    fresh = (not has_last) or fz != s[M_LAST + 2]
    s[M_FRESH] = 1.0 if fresh else 0.0
    if fresh:
        n = int(s[M_NS])
        if n > 0:
            step = -fz - s[M_S + 2 * (n - 1) + 1]
            if s[M_HAS_STEP] > 0.5:
                d2 = _pmin(abs(step - s[M_STEP]), 3.0 * s[M_ABS_D2])
                s[M_ABS_D2] += (d2 - s[M_ABS_D2]) / _ftm.NOISE_SAMPLES
            s[M_STEP], s[M_HAS_STEP] = step, 1.0
        if n == 2:
            s[M_S], s[M_S + 1] = s[M_S + 2], s[M_S + 3]
        k = 0 if n == 0 else 1
        s[M_S + 2 * k], s[M_S + 2 * k + 1], s[M_NS] = s[M_TICK], -fz, k + 1.0
    if has_last:
        all_same = True
        for i in range(6):
            if not w[i] == s[M_LAST + i]:
                all_same = False
        if not all_same:
            s[M_CHANGES] += 1.0
        s[M_SAME_ALL] = s[M_SAME_ALL] + 1.0 if all_same else 0.0
        for i in range(3):
            s[M_SAME_AXIS + i] = s[M_SAME_AXIS + i] + 1.0 if w[i] == s[M_LAST + i] else 0.0
    s[M_LAST:M_LAST + 6] = w[:6]
    s[M_HAS_LAST] = 1.0
    if s[M_CHANGES] < _ftm.LIVE_AFTER_CHANGES:
        return 0
    if s[M_SAME_ALL] * SIM_DT > _ftm.STALE_S:
        return 2
    if s[M_SAME_ALL] == 0.0:
        for i in range(3):
            if s[M_SAME_AXIS + i] * SIM_DT > _ftm.PLATEAU_S and abs(w[i]) > _ftm.PLATEAU_MIN_N:
                return 3
    return 0


@njit(cache=True)
def _rate_noise(s):
    """``FTMonitor.force_rate_noise_n_per_s``."""
    ticks = s[M_S + 2] - s[M_S] if s[M_NS] > 1.5 else 5.0
    return s[M_ABS_D2] / (math.sqrt(2.0 / math.pi) * math.sqrt(3.0)) / (_pmax(ticks, 1.0) * SIM_DT)


@njit(cache=True)
def _inertia_update(T, tw, s, p):
    """``ToolInertia.update``: this tick's centre-of-mass velocity from the probe_tip twist ``tw`` (base axes)."""
    vx, vy, vz, wx, wy, wz = tw[0], tw[1], tw[2], tw[3], tw[4], tw[5]
    r0, r1, r2 = p[P_R], p[P_R + 1], p[P_R + 2]
    rx = T[0, 0] * r0 + T[0, 1] * r1 + T[0, 2] * r2
    ry = T[1, 0] * r0 + T[1, 1] * r1 + T[1, 2] * r2
    rz = T[2, 0] * r0 + T[2, 1] * r1 + T[2, 2] * r2
    n = int(s[I_N])
    if n == 3:
        s[I_V:I_V + 6] = s[I_V + 3:I_V + 9]
    k = I_V + 3 * min(n, 2)
    s[k], s[k + 1], s[k + 2] = vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx
    s[I_N] = min(n + 1, 3)


@njit(cache=True)
def _load(T, s, p, age, out, o):
    """``ToolInertia.load_n(age)`` into out[o:o+3] (probe axes) [N]."""
    n = int(s[I_N])
    if n < age + 2:
        out[o], out[o + 1], out[o + 2] = 0.0, 0.0, 0.0
        return
    a, b = I_V + 3 * (n - 1 - age), I_V + 3 * (n - 2 - age)
    k = p[P_MASS] / p[P_DT]
    a0, a1, a2 = (s[a] - s[b]) * k, (s[a + 1] - s[b + 1]) * k, (s[a + 2] - s[b + 2]) * k
    for i in range(3):
        out[o + i] = T[0, i] * a0 + T[1, i] * a1 + T[2, i] * a2


@njit(cache=True)
def force_pre(w, tw, T, flange, has_flange, s, p, out):
    """The F/T monitor, the tool's inertia and the compensated readings. ``w``: the FT 300-S reading (6),
    ``tw``: J q̇ of the measured joints (6), ``flange``: the flange reading (≥ 3; used where ``has_flange``).

    Writes ``out``: [fault code, fresh, |contact|, contact force (3), the flange reading with its step's inertia
    added back (3)]."""
    fault = _ft_check(w, s)
    _inertia_update(T, tw, s, p)
    if s[C_HAS] < 0.5 or w[0] != s[C_RAW] or w[1] != s[C_RAW + 1] or w[2] != s[C_RAW + 2]:
        load = np.empty(3)
        _load(T, s, p, 0, load, 0)
        for i in range(3):
            s[C_RAW + i], s[C_CONTACT + i] = w[i], w[i] + load[i]
        s[C_HAS] = 1.0
    c0, c1, c2 = s[C_CONTACT], s[C_CONTACT + 1], s[C_CONTACT + 2]
    out[0], out[1], out[2] = fault, s[M_FRESH], math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    out[3], out[4], out[5] = c0, c1, c2
    if has_flange:
        _load(T, s, p, 1, out, 6)
        for i in range(3):
            out[6 + i] = flange[i] + out[6 + i]


@njit(cache=True)
def _direction(Rf, T, out):
    """``controllers.barrier.push_direction`` from ``Rf`` = R F (numpy's product): −R F normalised, else the axis."""
    f0, f1, f2 = -Rf[0], -Rf[1], -Rf[2]
    n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if n > 1e-9:
        out[0], out[1], out[2] = f0 / n, f1 / n, f2 / n
    else:
        out[0], out[1], out[2] = T[0, 2], T[1, 2], T[2, 2]


@njit(cache=True)
def _dot(a, o, b, k):
    return a[o] * b[k] + a[o + 1] * b[k + 1] + a[o + 2] * b[k + 2]


@njit(cache=True)
def _own(p, force, advance, speed, speed_change):
    """``TissueBound.own_force_change_n``."""
    f = _pmax(force, 0.0)
    stiff = p[P_KRATE] * (p[P_SCALE] + _pmax(f, 0.0))
    elastic = stiff * (1.0 + p[P_DAMP] * _pmax(speed, 0.0)) * _pmax(advance, 0.0)
    return elastic + p[P_DAMP] * f * _pmax(speed_change, 0.0)


@njit(cache=True)
def _own_since(p, force0, p0, v0, pos, vel, into):
    """The own-motion bound along ``into`` since a sample (its |F|, position ``p0[:3]``, velocity ``v0[:3]``)."""
    speed0, speed = _dot(into, 0, v0, 0), _dot(into, 0, vel, 0)
    d = np.empty(3)
    for i in range(3):
        d[i] = pos[i] - p0[i]
    return _own(p, force0, _dot(into, 0, d, 0), _pmax(speed0, speed), speed - speed0)


@njit(cache=True)
def _body_pushes(s, p, tick, force, pos, vel, into):
    """``SafetySupervisor._body_pushes`` (the sample kept, the test at ``force``)."""
    had = s[L_HAS] > 0.5
    tick0, force0 = s[L_TICK], s[L_FORCE]
    p0, v0 = s[L_P:L_P + 3].copy(), s[L_V:L_V + 3].copy()
    s[L_HAS], s[L_TICK], s[L_FORCE] = 1.0, tick, force
    s[L_P:L_P + 3], s[L_V:L_V + 3] = pos, vel
    if not had or force < p[P_RATE_FROM]:
        return False
    own = _own_since(p, force, p0, v0, pos, vel, into)
    rate = (force - force0 - own) / ((tick - tick0) * p[P_DT])
    noise = FORCE_RATE_NOISE_SIGMAS * _rate_noise(s)
    return rate >= _pmax(p[P_RATE_STOP], noise)


@njit(cache=True)
def _flange_learn(s, p, fx, fy, fz):
    """``FlangeWatch._learn_noise`` and the previous reading; returns the averaged reading."""
    if s[F_HAS_PREV] > 0.5:
        step = fz - s[F_PREV + 2]
        if s[F_HAS_STEP] > 0.5:
            d2 = _pmin(abs(step - s[F_STEP]), 3.0 * s[F_ABS_D2])
            s[F_ABS_D2] += (d2 - s[F_ABS_D2]) / p[P_FL_NOISE]
        s[F_STEP], s[F_HAS_STEP] = step, 1.0
    had = s[F_HAS_PREV] > 0.5
    px, py, pz = s[F_PREV], s[F_PREV + 1], s[F_PREV + 2]
    s[F_PREV], s[F_PREV + 1], s[F_PREV + 2], s[F_HAS_PREV] = fx, fy, fz, 1.0
    if not had or p[P_FL_AVG] == 1.0:
        return fx, fy, fz
    return 0.5 * (fx + px), 0.5 * (fy + py), 0.5 * (fz + pz)


@njit(cache=True)
def _flange_sample(s, p, tick, fx, fy, fz, contact, pos, vel):
    """A new FT 300-S sample: the offset's running mean and the samples kept."""
    tx, ty, tz = contact[0], contact[1], contact[2]
    n = _pmin(s[F_OFFN] + 1.0, p[P_FL_OFFS])
    s[F_OFFN] = n
    ox, oy, oz = s[F_OFF], s[F_OFF + 1], s[F_OFF + 2]
    s[F_OFF], s[F_OFF + 1], s[F_OFF + 2] = ox + (fx - tx - ox) / n, oy + (fy - ty - oy) / n, oz + (fz - tz - oz) / n
    k = int(s[F_NS])
    if k == 2:
        s[F_S:F_S + 8] = s[F_S + 8:F_S + 16]
    o = F_S + 8 * min(k, 1)
    s[o], s[o + 1] = tick, math.sqrt(tx * tx + ty * ty + tz * tz)
    s[o + 2:o + 5], s[o + 5:o + 8] = pos, vel
    s[F_NS] = min(k + 1, 2)


@njit(cache=True)
def _flange_check(s, p, tick, fl, contact, fresh, ft_sigma, pos, vel, into):
    """``FlangeWatch.check`` (``fl``: the compensated flange reading): whether it finds ``flange_force``."""
    fx, fy, fz = fl[0], fl[1], fl[2]
    mx, my, mz = _flange_learn(s, p, fx, fy, fz)
    if fresh:
        _flange_sample(s, p, tick, fx, fy, fz, contact, pos, vel)
    k = int(s[F_NS])
    if s[F_OFFN] < p[P_FL_LIVE] or k == 0 or s[F_S + 8 * (k - 1) + 1] < p[P_FL_TOUCH]:
        return False
    ox, oy, oz = s[F_OFF], s[F_OFF + 1], s[F_OFF + 2]
    if math.sqrt((fx - ox) * (fx - ox) + (fy - oy) * (fy - oy) + (fz - oz) * (fz - oz)) >= p[P_FL_HARD]:
        return True
    estimate = math.sqrt((mx - ox) * (mx - ox) + (my - oy) * (my - oy) + (mz - oz) * (mz - oz))
    if estimate < p[P_FL_FROM]:
        return False
    sigma = s[F_ABS_D2] * _ABS_TO_SIGMA
    noise = math.sqrt(sigma * sigma * (1.0 / p[P_FL_AVG] + 1.0 / s[F_OFFN]) + ft_sigma * ft_sigma)
    margin = _pmax(p[P_FL_SIGMAS] * noise, p[P_FL_MIN])
    excess = 0.0
    for j in range(k):
        o = F_S + 8 * j
        own = _own_since(p, s[o + 1], s[o + 2:o + 5], s[o + 5:o + 8], pos, vel, into)
        e = estimate - (s[o + 1] + own + p[P_FL_ALLOW] * (tick - s[o] + 2.0) * SIM_DT)
        excess = e if j == 0 else _pmax(excess, e)
    s[F_EXCESS] = excess - margin
    return s[F_EXCESS] >= 0.0


@njit(cache=True)
def force_post(T, tw, Rc, fault, fresh, contact, pre, has_flange, tick, s, p):
    """The body-push test and the flange check after :func:`force_pre` (``pre``: its ``out``; ``Rc``: R times the
    compensated contact force, numpy's product, read where |contact| ≥ ``touch_force_n``): the fault code."""
    pos, vel, into = T[:3, 3].copy(), tw[:3].copy(), np.empty(3)
    if contact >= p[P_TOUCH]:
        _direction(Rc, T, into)
    else:
        into[0], into[1], into[2] = T[0, 2], T[1, 2], T[2, 2]
    if fault == 0 and fresh and _body_pushes(s, p, float(tick), contact, pos, vel, into):
        fault = 4
    if fault == 0 and has_flange:
        sigma = s[M_ABS_D2] / (math.sqrt(2.0 / math.pi) * math.sqrt(6.0))
        if _flange_check(s, p, float(tick), pre[6:9], pre[3:6], fresh, sigma, pos, vel, into):
            fault = 5
    return fault


@njit(cache=True)
def force_checks_tick(w, J, qd, T, flange, has_flange, tick, s, p, pre, tw):
    """:func:`force_pre` and :func:`force_post` in one call, with their products: ``tw`` = J q̇ of the measured
    joints and R times the compensated contact force, summed in order (numpy's products use OpenBLAS's order and
    FMAs: the same to about 1e-16, not bit for bit). Returns the fault code; ``pre`` holds :func:`force_pre`'s out."""
    for r in range(6):
        acc = 0.0
        for c in range(J.shape[1]):
            acc += J[r, c] * qd[c]
        tw[r] = acc
    force_pre(w, tw, T, flange, has_flange, s, p, pre)
    contact = pre[2]
    Rc = np.zeros(3)
    if contact >= p[P_TOUCH]:
        for i in range(3):
            Rc[i] = T[i, 0] * pre[3] + T[i, 1] * pre[4] + T[i, 2] * pre[5]
    return force_post(T, tw, Rc, int(pre[0]), pre[1] > 0.5, contact, pre, has_flange, tick, s, p)
