"""numba kernels of the B-mode label pass's float work: the skin crossing of each scan line, the depth below the skin
and the wall's incidence on the exact rows with their linear interpolation, and the ray intersections with the
anatomy's ellipsoids and capsules.

These are ``UltrasoundSimulator._label_image``'s numpy float work (``TorsoShape.signed_distance`` on arrays, the
interpolation matrix products, ``twin.ultrasound.raycast.intersect``) written on scalars: the same formulas, **not
the same bits** — numpy's matrix products use OpenBLAS's order and fused multiply-adds, its reductions pairwise
sums, and a kernel sums in order without FMAs (no ``fastmath``) — so on the compiled tick a frame's distances agree
with the reference to about 1e-15 m and a label at a primitive's or a layer's edge can differ where a sample sits
on the boundary to that precision (issue 33's equivalence rule in place of bit identity; docs/twin.md, "Bit-changing
cuts"). ``FORCEU_TICK=python`` runs the numpy reference; ``tests/twin/test_twin_ultrasound_kernels.py`` compares.
"""

from __future__ import annotations

import math

import numpy as np

from twin.jit import njit


@njit(cache=True)
def _skin(x, y, z, shape, lift):
    """``TorsoShape._level``: first-order signed distance and outward unit normal at one point. ``shape`` is
    (half_width, half_depth, centre_height, bulge, bulge_x, bulge_sigma)."""
    u = (x - shape[4]) / shape[5]
    gauss = math.exp(-0.5 * u * u)
    a = shape[0]
    b = shape[1] + shape[3] * gauss + lift
    db = shape[3] * gauss * (-u / shape[5])
    zr = z - shape[2]
    g = math.sqrt(max((y / a) ** 2 + (zr / b) ** 2, 1e-12))
    gx, gy, gz = -(zr * zr) * db / (b ** 3) / g, y / (a * a) / g, zr / (b * b) / g
    norm = math.sqrt(gx * gx + gy * gy + gz * gz)
    return (g - 1.0) / norm, gx / norm, gy / norm, gz / norm


@njit(cache=True)
def label_geometry(face, dirs, R, p, shape, lift, depths, decay, sub_rows, k_row, f_row, O, U, G, P, depth, ang):
    """``_label_image``'s geometry: the lines O + tU in the torso frame (into ``O``, ``U``), up to three Newton
    steps to the undeformed skin (stopping when every step is below 10 µm), the line parameter ``G`` and the float32
    sample points ``P`` (G = s + t·e^(−s/λ), P = float32(O + G U)), and on the rows ``sub_rows`` the depth below the skin and
    |n·U|, interpolated linearly to every row (row i between ``sub_rows[k_row[i]]`` and the next, weight ``f_row[i]``)
    into ``depth`` and ``ang``."""
    h, w = G.shape
    for j in range(w):
        for c in range(3):
            O[j, c] = face[j, 0] * R[c, 0] + face[j, 1] * R[c, 1] + face[j, 2] * R[c, 2] + p[c]
            U[j, c] = dirs[j, 0] * R[c, 0] + dirs[j, 1] * R[c, 1] + dirs[j, 2] * R[c, 2]
    t = np.zeros(w)
    for _ in range(3):
        big = 0.0
        for j in range(w):
            d0, nx, ny, nz = _skin(O[j, 0] + t[j] * U[j, 0], O[j, 1] + t[j] * U[j, 1], O[j, 2] + t[j] * U[j, 2],
                                   shape, lift)
            step = d0 / max(-(nx * U[j, 0] + ny * U[j, 1] + nz * U[j, 2]), 0.2)
            t[j] += step
            big = max(big, abs(step))
        if big < 1e-5:
            break
    for i in range(h):
        for j in range(w):
            g = depths[i] + t[j] * decay[i]
            G[i, j] = g
            for c in range(3):
                P[i, j, c] = np.float32(O[j, c] + g * U[j, c])
    n_sub = sub_rows.shape[0]
    dist, inc = np.empty((n_sub, w)), np.empty((n_sub, w))
    for r in range(n_sub):
        i = sub_rows[r]
        for j in range(w):
            d, nx, ny, nz = _skin(np.float64(P[i, j, 0]), np.float64(P[i, j, 1]), np.float64(P[i, j, 2]), shape, lift)
            dist[r, j] = -d
            inc[r, j] = abs(nx * U[j, 0] + ny * U[j, 1] + nz * U[j, 2])
    for i in range(h):
        k, f = k_row[i], f_row[i]
        for j in range(w):
            depth[i, j] = (1.0 - f) * dist[k, j] + f * dist[k + 1, j]
            ang[i, j] = (1.0 - f) * inc[k, j] + f * inc[k + 1, j]


@njit(cache=True)
def _ellipsoid(M, cx, cy, cz, O, D, j):
    """Entry, exit and their incidence cosines of ray j with the ellipsoid |M (x − c)| = 1 (``raycast._ellipsoids``)."""
    d0 = M[0, 0] * D[j, 0] + M[0, 1] * D[j, 1] + M[0, 2] * D[j, 2]
    d1 = M[1, 0] * D[j, 0] + M[1, 1] * D[j, 1] + M[1, 2] * D[j, 2]
    d2 = M[2, 0] * D[j, 0] + M[2, 1] * D[j, 1] + M[2, 2] * D[j, 2]
    ox, oy, oz = O[j, 0] - cx, O[j, 1] - cy, O[j, 2] - cz
    o0 = M[0, 0] * ox + M[0, 1] * oy + M[0, 2] * oz
    o1 = M[1, 0] * ox + M[1, 1] * oy + M[1, 2] * oz
    o2 = M[2, 0] * ox + M[2, 1] * oy + M[2, 2] * oz
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = o0 * o0 + o1 * o1 + o2 * o2 - 1.0
    disc = b * b - a * c
    hit = disc > 0.0
    sq = math.sqrt(disc) if hit else 0.0
    t0 = (-b - sq) / a if hit else np.inf
    t1 = (-b + sq) / a if hit else -np.inf
    ca = _ellipsoid_cos(M, o0, o1, o2, d0, d1, d2, t0 if hit else 0.0, D, j)
    cb = _ellipsoid_cos(M, o0, o1, o2, d0, d1, d2, t1 if hit else 0.0, D, j)
    return t0, t1, ca, cb


@njit(cache=True)
def _ellipsoid_cos(M, o0, o1, o2, d0, d1, d2, t, D, j):
    """The incidence cosine at o + t d on the unit sphere: the normal M^T q against the ray's direction."""
    q0, q1, q2 = o0 + t * d0, o1 + t * d1, o2 + t * d2
    n0 = M[0, 0] * q0 + M[1, 0] * q1 + M[2, 0] * q2
    n1 = M[0, 1] * q0 + M[1, 1] * q1 + M[2, 1] * q2
    n2 = M[0, 2] * q0 + M[1, 2] * q1 + M[2, 2] * q2
    nd = abs(n0 * D[j, 0] + n1 * D[j, 1] + n2 * D[j, 2])
    return nd / max(math.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-12)


@njit(cache=True)
def _cap(E, r2, O, D, j):
    """The sphere cap's terms of ray j: (O − E)·D and |O − E|² − r²."""
    ed = E[0] * D[j, 0] + E[1] * D[j, 1] + E[2] * D[j, 2]
    eo = E[0] * O[j, 0] + E[1] * O[j, 1] + E[2] * O[j, 2]
    od = O[j, 0] * D[j, 0] + O[j, 1] * D[j, 1] + O[j, 2] * D[j, 2]
    oo = O[j, 0] * O[j, 0] + O[j, 1] * O[j, 1] + O[j, 2] * O[j, 2]
    return od - ed, oo - 2.0 * eo + (E[0] * E[0] + E[1] * E[1] + E[2] * E[2]) - r2


@njit(cache=True)
def _capsule(A, B, r, O, D, j):
    """Entry, exit and their incidence cosines of ray j with the capsule A–B of radius r (``raycast._capsules``:
    the infinite cylinder, or where its hit falls beyond an end, that end's sphere)."""
    b0, b1, b2 = B[0] - A[0], B[1] - A[1], B[2] - A[2]
    baba = b0 * b0 + b1 * b1 + b2 * b2
    bard = b0 * D[j, 0] + b1 * D[j, 1] + b2 * D[j, 2]
    baoa = (b0 * O[j, 0] + b1 * O[j, 1] + b2 * O[j, 2]) - (b0 * A[0] + b1 * A[1] + b2 * A[2])
    r2 = r * r
    rdoa, oaoa_r2 = _cap(A, r2, O, D, j)
    oaoa = oaoa_r2 + r2
    rdob, obob_r2 = _cap(B, r2, O, D, j)
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r2 * baba
    hh = b * b - a * c
    par = a <= 1e-14 * baba
    ok = hh >= 0.0 and not par
    sq = math.sqrt(hh) if ok else 0.0
    a_safe = a if ok else 1.0
    t0 = _capsule_end(-1.0, b, sq, a_safe, baoa, bard, baba, par, ok, rdoa, oaoa_r2, rdob, obob_r2)
    t1 = _capsule_end(1.0, b, sq, a_safe, baoa, bard, baba, par, ok, rdoa, oaoa_r2, rdob, obob_r2)
    hit = math.isfinite(t0) and math.isfinite(t1) and t1 > t0
    ca = _capsule_cos(t0 if hit else 0.0, baoa, bard, baba, oaoa, rdoa)
    cb = _capsule_cos(t1 if hit else 0.0, baoa, bard, baba, oaoa, rdoa)
    if not hit:
        return np.inf, -np.inf, ca, cb
    return t0, t1, ca, cb


@njit(cache=True)
def _capsule_end(sign, b, sq, a_safe, baoa, bard, baba, par, ok, rdoa, oaoa_r2, rdob, obob_r2):
    """The entry (sign −1) or exit (+1) of a capsule: the cylinder's hit between the ends, else an end's cap."""
    t_body = (-b + sign * sq) / a_safe
    y = baoa + t_body * bard
    if par:
        end_b = bard < 0.0 if sign < 0.0 else bard > 0.0
    else:
        end_b = y >= baba
    bc, cc = (rdob, obob_r2) if end_b else (rdoa, oaoa_r2)
    hc = bc * bc - cc
    t_cap = -bc + sign * math.sqrt(hc) if hc > 0.0 else np.nan
    if ok and y > 0.0 and y < baba:
        return t_body
    return t_cap if (ok or par) else np.nan


@njit(cache=True)
def _capsule_cos(t, baoa, bard, baba, oaoa, rdoa):
    """The incidence cosine at O + tD on the capsule: its normal (q − u ba) against the ray's direction."""
    qba = baoa + t * bard
    u = min(max(qba / baba, 0.0), 1.0)
    qq = oaoa + 2.0 * t * rdoa + t * t
    nn = max(qq - 2.0 * u * qba + u * u * baba, 1e-24)
    nd = rdoa + t - u * bard
    return min(abs(nd) / math.sqrt(nn), 1.0)


@njit(cache=True)
def intersect_all(kind, group, M, centre, pa, pb, radius, idx, offsets, O, D, t0, t1, c0, c1):
    """``raycast.intersect`` into ``t0``, ``t1``, ``c0``, ``c1`` (len(idx), W): each candidate primitive (the packed
    anatomy's arrays, moved by its group's breathing offset) against every ray O + tD."""
    w = O.shape[0]
    for k in range(idx.shape[0]):
        q = idx[k]
        s = offsets[group[q]]
        if kind[q] == 0:
            cx, cy, cz = centre[q, 0] + s[0], centre[q, 1] + s[1], centre[q, 2] + s[2]
            for j in range(w):
                t0[k, j], t1[k, j], c0[k, j], c1[k, j] = _ellipsoid(M[q], cx, cy, cz, O, D, j)
        else:
            A, B = pa[q] + s, pb[q] + s
            for j in range(w):
                t0[k, j], t1[k, j], c0[k, j], c1[k, j] = _capsule(A, B, radius[q], O, D, j)


@njit(cache=True)
def face_gaps(local, R, p, shape, lift, gap):
    """``coupling.element_coupling``'s gaps: each scan line's least signed distance to the skin over its three face
    points (``local``: (3W, 3) in the probe frame, rows k·W + j, as ``coupling.face_local``) into ``gap`` (W)."""
    w = gap.shape[0]
    for j in range(w):
        gap[j] = np.inf
    for k in range(3):
        for j in range(w):
            r = k * w + j
            x = local[r, 0] * R[0, 0] + local[r, 1] * R[0, 1] + local[r, 2] * R[0, 2] + p[0]
            y = local[r, 0] * R[1, 0] + local[r, 1] * R[1, 1] + local[r, 2] * R[1, 2] + p[1]
            z = local[r, 0] * R[2, 0] + local[r, 1] * R[2, 1] + local[r, 2] * R[2, 2] + p[2]
            d = _skin(x, y, z, shape, lift)[0]
            if d < gap[j] or d != d:  # numpy's min: a NaN wins
                gap[j] = d


@njit(cache=True)
def candidate_mask(kind, group, Minv, centre, pa, pb, radius, bound, offsets, R, p, arc_radius, depth, half_sector,
                   out):
    """``raycast.candidates``' test into ``out`` (P bools): each primitive whose exact plane test (an ellipsoid's
    support |M^-T n| along the plane normal n, a capsule's end distances) and whose bounding sphere against the
    annular sector around the arc centre (probe frame z = −R) let it reach the imaging plane's sector."""
    n0, n1, n2 = R[0, 1], R[1, 1], R[2, 1]
    for q in range(kind.shape[0]):
        s = offsets[group[q]]
        c0, c1, c2 = centre[q, 0] + s[0] - p[0], centre[q, 1] + s[1] - p[1], centre[q, 2] + s[2] - p[2]
        if kind[q] == 0:
            m0 = Minv[q, 0, 0] * n0 + Minv[q, 1, 0] * n1 + Minv[q, 2, 0] * n2
            m1 = Minv[q, 0, 1] * n0 + Minv[q, 1, 1] * n1 + Minv[q, 2, 1] * n2
            m2 = Minv[q, 0, 2] * n0 + Minv[q, 1, 2] * n1 + Minv[q, 2, 2] * n2
            on_plane = abs(c0 * n0 + c1 * n1 + c2 * n2) <= math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        else:
            da = (pa[q, 0] + s[0] - p[0]) * n0 + (pa[q, 1] + s[1] - p[1]) * n1 + (pa[q, 2] + s[2] - p[2]) * n2
            db = (pb[q, 0] + s[0] - p[0]) * n0 + (pb[q, 1] + s[1] - p[1]) * n1 + (pb[q, 2] + s[2] - p[2]) * n2
            on_plane = min(abs(da), abs(db)) <= radius[q] or np.sign(da) != np.sign(db)
        x = c0 * R[0, 0] + c1 * R[1, 0] + c2 * R[2, 0]
        z = c0 * R[0, 2] + c1 * R[1, 2] + c2 * R[2, 2] + arc_radius
        rc = math.hypot(x, z)
        rho = bound[q]
        radial = rc + rho >= arc_radius and rc - rho <= arc_radius + depth
        ang = abs(math.atan2(x, z))
        angular = ang <= half_sector + math.asin(min(max(rho / max(rc, 1e-9), 0.0), 1.0)) + 1e-6
        out[q] = on_plane and radial and (angular or rc <= rho)
