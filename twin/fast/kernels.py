"""numba kernels of the twin's 500 Hz tick: rotation maps, the tissue contact and the F/T sensor's arithmetic.

Each kernel is the Python reference's arithmetic (``twin.contact``, ``twin.body.distance_function``,
``twin.sensors``) on scalars and small arrays, compiled once (``cache=True``: the machine code is kept in the
cache folder of ``twin.jit``, named after the kernels' sources, and reused by later processes). Random draws stay in Python (the episode's numpy generator), so the
compiled path draws the same noise as the reference.
"""

from __future__ import annotations

import math

import numpy as np

from twin.contact import _INV_PHI, ARC_SCAN_POINTS, GOLDEN_STEPS, UNSETTLED_STEP
from twin.jit import njit

# ---------------------------------------------------------------------------------------------- rotations


@njit(cache=True)
def log3(R):
    """The rotation vector of a 3×3 rotation (``pinocchio.log3``), robust near 0 and π."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    c = min(1.0, max(-1.0, 0.5 * (tr - 1.0)))
    theta = math.acos(c)
    out = np.empty(3)
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if theta < 1e-4:
        k = 0.5 * (1.0 + theta * theta / 6.0)
    elif theta < math.pi - 1e-4:
        k = 0.5 * theta / math.sin(theta)
    else:  # near π: the axis from the symmetric part, its sign from the skew part
        for i in range(3):
            out[i] = math.sqrt(max(0.0, (R[i, i] - c) / (1.0 - c)))
        if vx < 0.0:
            out[0] = -out[0]
        if vy < 0.0:
            out[1] = -out[1]
        if vz < 0.0:
            out[2] = -out[2]
        for i in range(3):
            out[i] *= theta
        return out
    out[0], out[1], out[2] = k * vx, k * vy, k * vz
    return out


@njit(cache=True)
def exp3(r):
    """The rotation of a rotation vector (``pinocchio.exp3``), Rodrigues with series near 0."""
    t2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    t = math.sqrt(t2)
    if t < 1e-4:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    x, y, z = r[0], r[1], r[2]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1], R[1, 0] = -a * z + b * x * y, a * z + b * x * y
    R[0, 2], R[2, 0] = a * y + b * x * z, -a * y + b * x * z
    R[1, 2], R[2, 1] = -a * x + b * y * z, a * x + b * y * z
    return R


@njit(cache=True)
def jexp3(r):
    """The right Jacobian of exp3 (``pinocchio.Jexp3``): ω_body = Jexp3(r) ṙ."""
    t2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    t = math.sqrt(t2)
    if t < 0.1:  # the closed forms cancel below this (1 − cos t, t − sin t): their series to t⁶
        a = 0.5 - t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 / 40320.0))
        b = 1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 * (1.0 / 5040.0 - t2 / 362880.0))
    else:
        a, b = (1.0 - math.cos(t)) / t2, (t - math.sin(t)) / (t2 * t)
    x, y, z = r[0], r[1], r[2]
    J = np.empty((3, 3))
    # I − a [r]× + b [r]×²
    J[0, 0] = 1.0 - b * (y * y + z * z)
    J[1, 1] = 1.0 - b * (x * x + z * z)
    J[2, 2] = 1.0 - b * (x * x + y * y)
    J[0, 1], J[1, 0] = a * z + b * x * y, -a * z + b * x * y
    J[0, 2], J[2, 0] = -a * y + b * x * z, a * y + b * x * z
    J[1, 2], J[2, 1] = a * x + b * y * z, -a * x + b * y * z
    return J


@njit(cache=True)
def spd_solve6(A, b):
    """x with A x = b for a symmetric positive definite 6×6 A (Cholesky; ``np.linalg.solve``'s result)."""
    n = 6
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


# ---------------------------------------------------------------------------------------------- contact


@njit(cache=True)
def _level(x, y, z, lift, sh):
    bx, bs, a, hd, bm, ch = sh[0], sh[1], sh[2], sh[3], sh[4], sh[5]
    u = (x - bx) / bs
    gauss = math.exp(-0.5 * u * u)
    b = hd + bm * gauss + lift
    db = bm * gauss * (-u / bs)
    zr = z - ch
    g = math.sqrt(max((y / a) ** 2 + (zr / b) ** 2, 1e-12))
    gx, gy, gz = -(zr * zr) * db / (b ** 3) / g, y / (a * a) / g, zr / (b * b) / g
    norm = math.sqrt(gx * gx + gy * gy + gz * gz)
    return (g - 1.0) / norm, gx / norm, gy / norm, gz / norm


@njit(cache=True)
def skin_distance(x, y, z, lift, sh):
    """(d, nx, ny, nz): ``twin.body.distance_function`` — the level-set estimate refined by one projection."""
    d0, nx, ny, nz = _level(x, y, z, lift, sh)
    d1, mx, my, mz = _level(x - d0 * nx, y - d0 * ny, z - d0 * nz, lift, sh)
    return d0 + d1, mx, my, mz


@njit(cache=True)
def world_contact_tick(T, J, qd, base_off, lift, sh, probe, tissue, dt, st, out):
    """:func:`contact_tick` at the tip pose ``T`` (base_link, from Pinocchio) moving at J q̇: one call per tick
    (each numba call costs microseconds of dispatch). ``base_off``: the base's position minus the torso offset in
    the world (the base is axis-aligned with the world and the torso frame)."""
    p = np.empty(3)
    for i in range(3):
        p[i] = T[i, 3] + base_off[i]
    tw = np.empty(6)
    tip_twist(J, qd, tw)
    contact_tick(T[:3, :3], p, tw[:3], tw[3:], lift, sh, probe, tissue, dt, st, out)


@njit(cache=True)
def contact_tick(R, p, v, w, lift, sh, probe, tissue, dt, st, out):
    """One tick of ``ContactModel.evaluate`` + ``friction`` (torso frame).

    Args:
        R: probe orientation (3×3); p: probe_tip position [m]; v, w: its linear and angular velocity [m/s, rad/s].
        lift: the wall's breathing lift [m]; sh: the skin's (bulge_x, bulge_sigma, half_width, half_depth, bulge,
            centre_height); probe: (half width, half sector, radius); tissue: (A, B, c, μ, v_s); dt: tick [s].
        st: the model's state, updated: (last indentation, has hint, hint n_x, n_y, n_z).
        out: written: (in contact, δ, F_n, F_x, F_y, F_z, point x, y, z, normal x, y, z).
    """
    px, py, pz = p[0], p[1], p[2]
    half_w, hs, r = probe[0], probe[1], probe[2]
    if st[1] > 0.5:
        nx, ny, nz = st[2], st[3], st[4]
    else:
        d, nx, ny, nz = skin_distance(px, py, pz, lift, sh)
    qx = qy = qz = d = step = 0.0
    clamped = converged = False
    for _ in range(3):
        ux, uy, uz = nx, ny, nz
        dx = -(R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz)
        dz = -(R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz)
        a = math.atan2(dx, dz) if (dx != 0.0 or dz != 0.0) else 0.0
        th = min(hs, max(-hs, a))
        clamped = clamped or th != a
        qx, qy, qz, d, nx, ny, nz = _across(R, px, py, pz, r * math.sin(th), r * math.cos(th) - r, half_w, lift, sh)
        step = abs(nx - ux) + abs(ny - uy) + abs(nz - uz)
        if step < 1e-4:
            converged = True
            break
    near = st[1] > 0.5 or d < 0.01  # ContactModel.deepest_point's fallback
    if near and (clamped or (not converged and step > UNSETTLED_STEP)):
        qx, qy, qz, d, nx, ny, nz = _arc_scan(R, px, py, pz, half_w, hs, r, lift, sh, (qx, qy, qz, d, nx, ny, nz))
    if d < 0.01:
        st[1], st[2], st[3], st[4] = 1.0, nx, ny, nz
    else:
        st[1] = 0.0
    delta = -d
    rate = (delta - st[0]) / dt
    st[0] = max(delta, 0.0)
    out[1], out[6], out[7], out[8], out[9], out[10], out[11] = delta, qx, qy, qz, nx, ny, nz
    if delta <= 0.0:
        out[0] = out[2] = out[3] = out[4] = out[5] = 0.0
        return
    f_n = max(0.0, tissue[0] * math.expm1(tissue[1] * delta) * (1.0 + tissue[2] * rate))
    out[0], out[2] = 1.0, f_n
    _friction(f_n, qx - px, qy - py, qz - pz, nx, ny, nz, v, w, tissue, out)


@njit(cache=True)
def _across(R, px, py, pz, lx, lz, half_w, lift, sh):
    """(point, d, normal) of the deepest face point across the elevation at the arc point (lx, 0, lz) of the
    probe frame (``ContactModel._across``)."""
    ex, ey, ez = R[0, 1], R[1, 1], R[2, 1]
    cx = R[0, 0] * lx + R[0, 2] * lz + px
    cy = R[1, 0] * lx + R[1, 2] * lz + py
    cz = R[2, 0] * lx + R[2, 2] * lz + pz
    dm = skin_distance(cx - half_w * ex, cy - half_w * ey, cz - half_w * ez, lift, sh)[0]
    d0 = skin_distance(cx, cy, cz, lift, sh)[0]
    dp = skin_distance(cx + half_w * ex, cy + half_w * ey, cz + half_w * ez, lift, sh)[0]
    curv = dp + dm - 2.0 * d0
    if curv > 1e-12:
        y = min(half_w, max(-half_w, -0.5 * half_w * (dp - dm) / curv))
    else:
        y = half_w if dp < dm else -half_w
    qx, qy, qz = cx + y * ex, cy + y * ey, cz + y * ez
    d, nx, ny, nz = skin_distance(qx, qy, qz, lift, sh)
    return qx, qy, qz, d, nx, ny, nz


@njit(cache=True)
def _at_angle(R, px, py, pz, th, half_w, r, lift, sh):
    return _across(R, px, py, pz, r * math.sin(th), r * math.cos(th) - r, half_w, lift, sh)


@njit(cache=True)
def _arc_scan(R, px, py, pz, half_w, hs, r, lift, sh, best):
    """``ContactModel._arc_scan``: the deepest of ``best`` and a grid-then-golden-section scan of the arc."""
    step = 2.0 * hs / (ARC_SCAN_POINTS - 1)
    grid, th_grid = _at_angle(R, px, py, pz, -hs, half_w, r, lift, sh), -hs
    for k in range(1, ARC_SCAN_POINTS):
        th = -hs + k * step
        c = _at_angle(R, px, py, pz, th, half_w, r, lift, sh)
        if c[3] < grid[3]:
            grid, th_grid = c, th
    a, b = max(-hs, th_grid - step), min(hs, th_grid + step)
    t1, t2 = b - _INV_PHI * (b - a), a + _INV_PHI * (b - a)
    f1 = _at_angle(R, px, py, pz, t1, half_w, r, lift, sh)
    f2 = _at_angle(R, px, py, pz, t2, half_w, r, lift, sh)
    for _ in range(GOLDEN_STEPS):
        if f1[3] < f2[3]:
            b, t2, f2 = t2, t1, f1
            t1 = b - _INV_PHI * (b - a)
            f1 = _at_angle(R, px, py, pz, t1, half_w, r, lift, sh)
        else:
            a, t1, f1 = t1, t2, f2
            t2 = a + _INV_PHI * (b - a)
            f2 = _at_angle(R, px, py, pz, t2, half_w, r, lift, sh)
    if grid[3] < best[3]:
        best = grid
    if f1[3] < best[3]:
        best = f1
    if f2[3] < best[3]:
        best = f2
    return best


@njit(cache=True)
def _friction(f_n, rx, ry, rz, nx, ny, nz, v, w, tissue, out):
    """out[3:6] = the normal force plus the gel-skin friction of the face point at r from the tip, moving at
    v + ω × r (``ContactModel.friction``)."""
    fx, fy, fz = f_n * nx, f_n * ny, f_n * nz
    vx = v[0] + w[1] * rz - w[2] * ry
    vy = v[1] + w[2] * rx - w[0] * rz
    vz = v[2] + w[0] * ry - w[1] * rx
    vn = vx * nx + vy * ny + vz * nz
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    speed = math.sqrt(tx * tx + ty * ty + tz * tz)
    if speed > 1e-9:
        k = tissue[3] * f_n * math.tanh(speed / tissue[4]) / speed
        fx, fy, fz = fx - k * tx, fy - k * ty, fz - k * tz
    out[3], out[4], out[5] = fx, fy, fz


# ---------------------------------------------------------------------------------------------- F/T sensor


@njit(cache=True)
def sensor_rotation(T, R_tip_sensor, R):
    """R_world_sensor = R_world_tip R_tip_sensor into ``R`` (the base is axis-aligned with the world)."""
    for i in range(3):
        for j in range(3):
            R[i, j] = T[i, 0] * R_tip_sensor[0, j] + T[i, 1] * R_tip_sensor[1, j] + T[i, 2] * R_tip_sensor[2, j]


@njit(cache=True)
def ft_sample(true_w, noise, scale, bias, res, rng_, R, mass, com, raw, held):
    """``FTSensor.sample`` after its draws: noise, bias, saturation, quantisation, tool-gravity compensation.

    Args:
        true_w: true wrench in the sensor frame (6,); noise: standard normal draws (6,); scale, bias, res,
            rng_: the noise scales, bias, resolutions and ranges (6,); R: R_world_sensor (3×3); mass [kg] and
            com (3,) [m] of the tool. raw, held: written, the quantised reading and the compensated one.
    """
    for i in range(6):
        x = true_w[i] + noise[i] * scale[i] + bias[i]
        x = min(max(x, -rng_[i]), rng_[i]) / res[i]
        raw[i] = np.rint(x) * res[i]
    g = -9.81 * mass  # the tool's weight in the sensor frame: m Rᵀ (0, 0, −g)
    fx, fy, fz = g * R[2, 0], g * R[2, 1], g * R[2, 2]
    cx, cy, cz = com[0], com[1], com[2]
    held[0], held[1], held[2] = raw[0] - fx, raw[1] - fy, raw[2] - fz
    held[3] = raw[3] - (cy * fz - cz * fy)
    held[4] = raw[4] - (cz * fx - cx * fz)
    held[5] = raw[5] - (cx * fy - cy * fx)


@njit(cache=True)
def tip_twist(J, qd, out):
    """(v; ω) = J q̇ of a 6×6 Jacobian (base axes), written into ``out``."""
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * qd[j]
        out[i] = s


@njit(cache=True)
def flange_sample(raw, scale, true_w, bias, range_, gravity):
    """``FlangeFTSensor.sample`` after its draw, in place on ``raw`` (the standard normal draws), **bit for bit**:
    (noise · scale) + (true + bias), clipped to ± range (NaN passes, as through ``np.maximum``/``np.minimum``), less
    the tool's weight."""
    for i in range(6):
        v = raw[i] * scale[i]
        v += true_w[i] + bias[i]
        r = range_[i]
        if v < -r:
            v = -r
        if v > r:
            v = r
        raw[i] = v - gravity[i]
