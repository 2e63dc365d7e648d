"""numba kernels of the controllers' 500 Hz laws (``FORCEU_TICK=compiled``, see ``twin.fast``).

Each kernel is its controller's ``compute`` written on arrays and scalars in the order of the Python reference
(``controllers.hybrid``, ``controllers.position``, ``controllers.admittance`` with the QP of ``controllers.qp``
for the default limits), with Pinocchio's FK and Jacobian passed in (memoised per tick). The controllers keep
their Python state (filter, integrator, mode, commanded joints) as the one truth: their compiled ``compute``
packs it into ``state`` arrays, calls the kernel and unpacks it, so ``reset`` and ``sync`` work as before.

State layouts (float64 arrays): the force loop ``[filter value, force mode, integral, last target, steady s]``;
the admittance adds ``[e (3), ė (3), w_z]``.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import OK, ControlStatus, JointCommand, abs_max_ratio
from controllers.qp import QPProblem, solve_velocity_qp
from twin.fast import writable
from twin.fast.kernels import exp3, jexp3, log3, spd_solve6
from twin.jit import njit

_SATURATED = ControlStatus(True, "saturated", "joint speed limit")


@njit(cache=True)
def _rrt(A, B):
    """A Bᵀ of two 3×3 blocks (explicit: numba's ``@`` calls BLAS, whose per-call cost dwarfs a 3×3 product)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    return out


@njit(cache=True)
def _rr(A, B):
    """A B of two 3×3 blocks."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@njit(cache=True)
def _rv(R, v, o, out, k, transpose):
    """out[k:k+3] = R v[o:o+3] (or Rᵀ v[o:o+3])."""
    for i in range(3):
        if transpose:
            out[k + i] = R[0, i] * v[o] + R[1, i] * v[o + 1] + R[2, i] * v[o + 2]
        else:
            out[k + i] = R[i, 0] * v[o] + R[i, 1] * v[o + 1] + R[i, 2] * v[o + 2]


@njit(cache=True)
def _clamp(x, lo, hi):
    return min(hi, max(lo, x))


@njit(cache=True)
def damped_qd(J, tw, damping, v_limit, qd):
    """q̇ = Jᵀ (J Jᵀ + λ I)⁻¹ tw, scaled down uniformly to ``v_limit``; returns whether it was scaled."""
    A = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += J[i, k] * J[j, k]
            A[i, j] = s
        A[i, i] += damping
    x = spd_solve6(A, tw)
    ratio, nan = 0.0, False
    for i in range(6):
        s = 0.0
        for k in range(6):
            s += J[k, i] * x[k]
        qd[i] = s
        r = abs(s) / v_limit[i]
        if r != r:
            nan = True
        elif r > ratio:
            ratio = r
    if nan or ratio > 1.0:
        ratio = math.nan if nan else ratio
        for i in range(6):
            qd[i] /= ratio
        return True
    return False


@njit(cache=True)
def _pose_error(Tr, T, gains, out):
    """out = gains ⊙ (p_ref − p; log3(R_ref Rᵀ))."""
    w = log3(_rrt(Tr, T))
    for i in range(3):
        out[i] = gains[i] * (Tr[i, 3] - T[i, 3])
        out[3 + i] = gains[3 + i] * w[i]


@njit(cache=True)
def _target_rate(st, target, dt):
    last = st[3]
    rate = 0.0 if last != last else (target - last) / dt
    st[4] = 0.0 if abs(rate) * dt > 1e-3 else st[4] + dt
    st[3] = target
    return rate


@njit(cache=True)
def _integrate(st, error, in_contact, sat_same, ki, band, hold_s, v_in, v_out, dt):
    if in_contact and abs(error) < band and not sat_same and st[4] >= hold_s:
        st[2] += error * dt
        if ki > 0:
            st[2] = min(v_in / ki, max(-v_out / ki, st[2]))


@njit(cache=True)
def hybrid_tick(T, J, q, Tr, twist_ref, ref_force, measured_n, p, st, q_cmd, has_cmd, qd):
    """``HybridForceController.compute``. ``p``: (α, kp_pos, kp_rot, contact_on, release, setpoint, kp_f, v_in,
    v_out, k̂, dt, resync, k_i, band, hold_s, v_limit); ``q_cmd`` updated in place; returns whether q̇ was scaled."""
    alpha, kp_pos, kp_rot, contact_on, release, setpoint = p[0], p[1], p[2], p[3], p[4], p[5]
    kp_f, v_in, v_out, k_nom, dt, resync, ki, band, hold_s = p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13], p[14]
    st[0] += alpha * (measured_n - st[0])
    force = st[0]
    has_target = ref_force == ref_force
    gains = np.array([kp_pos, kp_pos, kp_pos, kp_rot, kp_rot, kp_rot])
    e = np.empty(6)
    _pose_error(Tr, T, gains, e)
    R = T[:3, :3]
    tw = twist_ref + e
    local = np.empty(6)
    _rv(R, tw, 0, local, 0, True)
    _rv(R, tw, 3, local, 3, True)
    if has_target or force > contact_on:
        st[1] = 1.0
    elif st[1] > 0.5 and local[2] < -kp_pos * release:
        st[1], st[2], st[3] = 0.0, 0.0, math.nan
    if st[1] > 0.5:
        target = ref_force if has_target else setpoint
        error = target - force
        rate = _target_rate(st, target, dt)
        in_contact = force > 0.5 * contact_on
        if not in_contact and st[2] < 0.0:  # ForceIntegral.drop_retreat
            st[2] = 0.0
        unsat = kp_f * error + ki * st[2] + rate / k_nom
        sat_same = (unsat > v_in and error > 0) or (unsat < -v_out and error < 0)
        _integrate(st, error, in_contact, sat_same, ki, band, hold_s, v_in, v_out, dt)
        local[2] = _clamp(unsat, -v_out, v_in)
    base = np.empty(6)
    _rv(R, local, 0, base, 0, False)
    _rv(R, local, 3, base, 3, False)
    scaled = damped_qd(J, base, 1e-4, p[15:21], qd)
    _advance(q_cmd, has_cmd, q, qd, resync, dt)
    return scaled


@njit(cache=True)
def _advance(q_cmd, has_cmd, q, qd, resync, dt):
    """The servoj target: re-synchronised to q beyond ``resync`` (a NaN gap keeps it), then advanced by q̇ dt."""
    gap, nan = 0.0, False
    for i in range(6):
        g = abs(q_cmd[i] - q[i])
        if g != g:
            nan = True
        elif g > gap:
            gap = g
    if not has_cmd or (not nan and gap > resync):
        q_cmd[:] = q
    for i in range(6):
        q_cmd[i] = q_cmd[i] + qd[i] * dt


@njit(cache=True)
def position_tick(Tc, J, q, Tr, twist_ref, p, q_cmd, qd):
    """``PositionController.compute`` after the resync (``Tc``, ``J`` at the commanded joints). ``p``: (kp, dt,
    v_limit (6)); ``q_cmd`` advanced in place; returns whether q̇ was scaled."""
    gains = np.full(6, p[0])
    e = np.empty(6)
    _pose_error(Tr, Tc, gains, e)
    scaled = damped_qd(J, twist_ref + e, 1e-4, p[2:8], qd)
    for i in range(6):
        q_cmd[i] = q_cmd[i] + qd[i] * p[1]
    return scaled


@njit(cache=True)
def admittance_tick(T, J, q, Tr, twist_ref, ref_force, measured_n, wx, wy, p, st, qp_p, lim, P, qv, lb, ub, G, h):
    """``AdmittanceController.compute`` up to the QP (the admittance, the desired twist, the QP of the default
    limits), written into P, qv, lb, ub, G (1×6), h (1,).

    ``p``: (α, contact_on, release, setpoint, dt, mass, damping, m_pos, k_t, v_in, v_out, k_i, band, hold_s,
    k (3), d (3)); ``st``: the force-loop state then e (3), ė (3), w_z; ``qp_p``: the task weights (6) and ε;
    ``lim``: (position scale, its scaled lower (6), upper (6), v_max (6), F_max, k̂, gain, has position, has speed,
    has force).
    """
    alpha, contact_on, release, setpoint, dt = p[0], p[1], p[2], p[3], p[4]
    mass, damping, m, k_t, v_in, v_out, ki, band, hold_s = p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13]
    st[0] += alpha * (measured_n - st[0])
    force = st[0]
    has_target = ref_force == ref_force
    e, ed = st[5:8], st[8:11]
    if has_target or force > contact_on:
        st[1] = 1.0
    elif st[1] > 0.5 and e[2] < -release:
        st[1], st[2], st[3] = 0.0, 0.0, math.nan
    Rr = Tr[:3, :3]
    v_ref_z = Rr[0, 2] * twist_ref[0] + Rr[1, 2] * twist_ref[1] + Rr[2, 2] * twist_ref[2]
    target = ref_force if has_target else setpoint
    f = (wx, wy, -force)
    for i in range(3):
        ed[i] += dt * (f[i] - p[17 + i] * ed[i] - p[14 + i] * e[i]) / m
    if st[1] > 0.5:
        w = st[11] + dt * (target + f[2] - damping * st[11]) / mass
        st[11] = _clamp(w, -v_out, v_in)
        error = target + f[2]  # target − force_n with force_n = −f_z
        _target_rate(st, target, dt)
        in_contact = -f[2] > 0.5 * contact_on
        if not in_contact and st[2] < 0.0:  # ForceIntegral.drop_retreat
            st[2] = 0.0
        out = st[11] + ki * st[2]
        _integrate(st, error, in_contact, (out >= v_in and error > 0) or (out <= -v_out and error < 0),
                   ki, band, hold_s, v_in, v_out, dt)
        ed[2] = _clamp(st[11] + ki * st[2], -v_out, v_in) - v_ref_z
    else:
        st[11] = ed[2] + v_ref_z
    for i in range(3):
        e[i] += dt * ed[i]
    a = np.array([ed[0] + k_t * e[0], ed[1] + k_t * e[1], ed[2] + k_t * e[2]])
    R = T[:3, :3]
    v = np.empty(3)
    _rv(Rr, a, 0, v, 0, False)
    wv = log3(_rrt(Rr, R))
    td = np.empty(6)
    for i in range(3):
        td[i] = v[i] + k_t * (Tr[i, 3] - T[i, 3]) + twist_ref[i]
        td[3 + i] = k_t * wv[i] + twist_ref[3 + i]
    _velocity_qp(J, td, q, R, force, dt, qp_p, lim, P, qv, lb, ub, G, h)


@njit(cache=True)
def _velocity_qp(J, td, q, R, force, dt, qp_p, lim, P, qv, lb, ub, G, h):
    """``controllers.qp.build_velocity_qp`` for the joint position, joint speed and force limits."""
    WJ = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            WJ[i, j] = qp_p[i] * J[i, j]
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += J[k, i] * WJ[k, j]
            P[i, j] = s
    for j in range(6):
        P[j, j] += qp_p[6]
        s = 0.0
        for i in range(6):
            s += td[i] * WJ[i, j]
        qv[j] = -s
        lo, hi = -1e30, 1e30
        if lim[25] > 0.5:
            lo, hi = lim[1 + j] - lim[0] * q[j], lim[7 + j] - lim[0] * q[j]
        if lim[26] > 0.5:
            lo, hi = max(lo, -lim[13 + j]), min(hi, lim[13 + j])
        lb[j], ub[j] = lo, hi
        G[0, j] = R[0, 2] * J[0, j] + R[1, 2] * J[1, j] + R[2, 2] * J[2, j]
    h[0] = lim[21] * (lim[19] - force) / (lim[20] * dt)


@njit(cache=True)
def smoother_reference(R_anchor, pos, vel, T, twist):
    """``ChunkSmoother.reference``: the pose R_anchor exp3(r) at the position, and the twist (v; R Jexp3(r) ṙ)."""
    r = pos[3:]
    R = _rr(R_anchor, exp3(r))
    T[:3, :3] = R
    T[:3, 3] = pos[:3]
    T[3, :3] = 0.0
    T[3, 3] = 1.0
    twist[:3] = vel[:3]
    body = np.empty(3)
    _rv(jexp3(r), vel, 3, body, 0, False)
    _rv(R, body, 0, twist, 3, False)


# ---------------------------------------------------------------------------------------------- the controllers' side


def hybrid_params(c) -> np.ndarray:
    """The kernel's parameter vector of a ``HybridForceController``."""
    it = c.integrator
    return np.array([c.filter.alpha, c.kp_pos, c.kp_rot, c.contact_on, c.release, c.setpoint, c.kp_f, c.v_in,
                     c.v_out, c.k_nominal, c.dt, c.resync, it.ki, it.band, it.hold_s, *c.v_limit])


def _pack_force_loop(c, st: np.ndarray) -> None:
    it = c.integrator
    st[0], st[1], st[2], st[3], st[4] = c.filter.value, float(c.force_mode), it.integral, it._last_target, it._steady_s


def _unpack_force_loop(c, st: np.ndarray) -> None:
    it = c.integrator
    c.filter.value, mode, it.integral, it._last_target, it._steady_s = st[:5].tolist()
    c.force_mode = mode > 0.5
    c.force_n = c.filter.value


def hybrid_compute(c, state, ref):
    """``HybridForceController.compute`` through :func:`hybrid_tick`."""
    T, J = writable(*c.kin.forward_and_jacobian(state.q))
    st = c._fast_state
    _pack_force_loop(c, st)
    has = c._q_cmd is not None
    q_cmd = np.array(c._q_cmd, dtype=float) if has else np.empty(6)
    qd = np.empty(6)
    scaled = hybrid_tick(T, J, state.q, ref.T_base_probe, ref.twist, float(ref.force_n), state.normal_force_n,
                         c._fast, st, q_cmd, has, qd)
    _unpack_force_loop(c, st)
    c._q_cmd = q_cmd
    return JointCommand(q_cmd.copy(), qd), (_SATURATED if scaled else OK)


def position_params(c) -> np.ndarray:
    """The kernel's parameter vector of a ``PositionController``."""
    return np.array([c.kp, c.dt, *c.v_limit])


def position_compute(c, state, ref):
    """``PositionController.compute`` through :func:`position_tick`."""
    if c._q_cmd is None or abs_max_ratio((c._q_cmd - state.q).tolist()) > c.resync:
        c._q_cmd = state.q.copy()
    T_cmd, J = writable(*c.kin.forward_and_jacobian(c._q_cmd))
    q_cmd, qd = np.array(c._q_cmd, dtype=float), np.empty(6)
    scaled = position_tick(T_cmd, J, state.q, ref.T_base_probe, ref.twist, c._fast, q_cmd, qd)
    c._q_cmd = q_cmd
    return JointCommand(q_cmd.copy(), qd), (_SATURATED if scaled else OK)


def admittance_params(c):
    """(parameters, QP weights, limits) of an ``AdmittanceController`` for :func:`admittance_tick`, or None when
    its QP has a limit, weight or solver the kernel does not build (it then runs in Python)."""
    from controllers.limits import ForceLimit, JointPositionLimit, JointVelocityLimit

    kinds = [type(limit) for limit in c.limits]
    if any(k not in (JointPositionLimit, JointVelocityLimit, ForceLimit) for k in kinds) or \
            any(kinds.count(k) > 1 for k in kinds) or ForceLimit not in kinds or c.solver != "daqp":
        return None
    it = c.integrator
    p = np.array([c.filter.alpha, c.contact_on, c.release, c.setpoint, c.dt, c.mass, c.damping, c.m_pos, c.k_t,
                  c.v_in, c.v_out, it.ki, it.band, it.hold_s, *c.stiffness, *c.damping_pos])
    from controllers.qp import DEFAULT_TASK_WEIGHTS

    lim = np.zeros(27)
    for limit in c.limits:
        if isinstance(limit, JointPositionLimit):
            scale = limit.gain / c.dt
            lim[0], lim[1:7], lim[7:13], lim[25] = scale, scale * limit.lower, scale * limit.upper, 1.0
        elif isinstance(limit, JointVelocityLimit):
            lim[13:19], lim[26] = limit.v_max, 1.0
        else:
            lim[19], lim[20], lim[21] = limit.max_force, limit.stiffness, limit.gain
    return p, np.array([*DEFAULT_TASK_WEIGHTS, 1e-6]), lim


def admittance_compute(c, state, ref):
    """``AdmittanceController.compute`` through :func:`admittance_tick` and DAQP."""
    p, qp_p, lim = c._fast
    T, J = writable(*c.kin.forward_and_jacobian(state.q))
    st = c._fast_state
    _pack_force_loop(c, st)
    (st[5], st[6], st[7]), (st[8], st[9], st[10]), st[11] = c.e, c.e_dot, c.w_z  # element-wise: no list → array
    buf = np.empty(61)  # this tick's QP (kept as last_problem, so fresh each tick): P, q, lb, ub, G, h
    P, qv, lb, ub = buf[:36].reshape(6, 6), buf[36:42], buf[42:48], buf[48:54]
    G, h = buf[54:60].reshape(1, 6), buf[60:61]
    w = state.wrench
    admittance_tick(T, J, state.q, ref.T_base_probe, ref.twist, float(ref.force_n), state.normal_force_n,
                    float(w[0]), float(w[1]), p, st, qp_p, lim, P, qv, lb, ub, G, h)
    _unpack_force_loop(c, st)
    v = st[5:12].tolist()
    c.e, c.e_dot, c.w_z = v[:3], v[3:6], v[6]
    problem = QPProblem(P, qv, G, h, lb, ub)
    c.last_problem = problem
    return c._finish(state, solve_velocity_qp(problem, c.solver))
