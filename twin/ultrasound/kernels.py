"""numba kernels of the B-mode label pass: the sample points, the row intervals of the ray–primitive hits, the
painting of the labels and the acoustic shadows.

``UltrasoundSimulator._label_image`` and ``_shadows`` spent about 40 % of a frame in some sixty numpy calls on
128×128 arrays whose work is elementwise: the line parameter and the sample points, each primitive's entry and
exit distances turned into row intervals (``np.searchsorted`` on the column-stacked line parameter), the painting
in paint order, the wall layers by depth, the incidence cosines at the interfaces, the float32 losses summed down
each line. These kernels do it in four calls, **bit for bit**: the same IEEE operations in the same order (no
``fastmath``, so no fused multiply-adds; float32 where numpy computes in float32, ``np.cumsum``'s running sum
down each column), comparisons and assignments in numpy's order (a later write wins, as in its fancy
assignment). The float work with reductions or transcendental functions (the skin crossing, the intersections,
the matrix products that interpolate the depth, the coupling) stays numpy's. Used on the compiled tick
(``twin.fast.compiled()``, read when a simulator is built); ``FORCEU_TICK=python`` runs the numpy reference, and
``tests/twin/test_twin_ultrasound_kernels.py`` compares the two, images included.
"""

from __future__ import annotations

import numpy as np
from numba import njit

BIG = 10.0  # as UltrasoundSimulator._rows_of: larger than any range of G [m], so the stacked columns sort


@njit(cache=True)
def row_intervals(G, t0, t1, r_in, r_out):
    """``UltrasoundSimulator._rows_of`` into ``r_in``, ``r_out`` (k, w); False (not all written) when the
    column-stacked ``G + j·BIG`` is not sorted or a distance is NaN, where ``np.searchsorted``'s answer depends on its search order and
    the caller runs the numpy code instead.

    On a sorted array ``searchsorted`` (left) is the count of elements below the key and (right) of those not above
    it, whatever the search; here the count is found by bisection in the same stacked array of float64 sums.
    """
    h, w = G.shape
    n = h * w
    flat = np.empty(n)
    for j in range(w):
        base = j * BIG
        for i in range(h):
            flat[j * h + i] = G[i, j] + base
    for m in range(n - 1):
        if not flat[m] <= flat[m + 1]:  # unsorted (or NaN): numpy's own search decides
            return False
    k_n = t0.shape[0]
    for k in range(k_n):
        for j in range(w):
            base = j * BIG
            a, b = t0[k, j], t1[k, j]
            if a != a or b != b:  # NaN: numpy sorts it above everything; left to numpy
                return False
            lo = min(max(a, -1.0), 5.0) + base
            hi = min(max(b, -1.0), 5.0) + base
            left, right = 0, n  # first index with flat >= lo
            while left < right:
                mid = (left + right) >> 1
                if flat[mid] < lo:
                    left = mid + 1
                else:
                    right = mid
            ri = min(max(left - j * h, 0), h)
            if b > a:
                left, right = 0, n  # first index with flat > hi
                while left < right:
                    mid = (left + right) >> 1
                    if flat[mid] <= hi:
                        left = mid + 1
                    else:
                        right = mid
                ro = min(max(left - j * h, 0), h)
            else:
                ro = ri
            r_in[k, j], r_out[k, j] = ri, ro
    return True


@njit(cache=True)
def _paint_spans(r_in, r_out, prim_label, after_wall, wall_pass, labels):
    """Paints each primitive whose ``after_wall`` is ``wall_pass`` over its row intervals, in paint order."""
    for k in range(r_in.shape[0]):
        if after_wall[k] == wall_pass:
            lab = prim_label[k]
            for j in range(r_in.shape[1]):
                for i in range(r_in[k, j], r_out[k, j]):
                    labels[i, j] = lab


@njit(cache=True)
def paint_labels(depth, Pz, r_in, r_out, c0, c1, prim_label, after_wall, wall_m, fat_m, skin_m, none, soft, muscle,
                 fat, skin, ang, labels):
    """The labels of ``_label_image`` from its depth below the skin and row intervals, in its order: soft tissue
    inside the skin; the primitives that paint before the wall (paint order); the incidence cosines at each span's
    entry (all of them, then the exits below the last row); muscle, fat and skin by depth; the primitives that paint
    after the wall; ``none`` outside the body and below the bed. ``prim_label``/``after_wall``: per row of
    ``r_in`` (the candidates in paint order). Writes ``labels`` (h, w) and ``ang`` (h, w) in place."""
    h, w = depth.shape
    k_n = r_in.shape[0]
    for i in range(h):
        for j in range(w):
            labels[i, j] = soft if depth[i, j] > 0.0 else none
    _paint_spans(r_in, r_out, prim_label, after_wall, False, labels)
    for k in range(k_n):
        for j in range(w):
            if r_out[k, j] > r_in[k, j]:
                ang[r_in[k, j], j] = c0[k, j]
    for k in range(k_n):
        for j in range(w):
            if r_out[k, j] > r_in[k, j] and r_out[k, j] < h:
                ang[r_out[k, j], j] = c1[k, j]
    for i in range(h):
        for j in range(w):
            d = depth[i, j]
            if d > 0.0:
                if d < skin_m:
                    labels[i, j] = skin
                elif d < fat_m:
                    labels[i, j] = fat
                elif d < wall_m:
                    labels[i, j] = muscle
    _paint_spans(r_in, r_out, prim_label, after_wall, True, labels)
    for i in range(h):
        for j in range(w):
            if not depth[i, j] > 0.0 or Pz[i, j] < 0.0:
                labels[i, j] = none


@njit(cache=True)
def sample_points(depths, decay, t_skin, O, U, G, P):
    """The undeformed line parameter ``G[i, j] = s_i + t_skin_j·e^(−s_i/λ)`` and the sample points
    ``P = float32(O_j + G·U_j)`` of ``_label_image`` (its operations: one product, one sum, the cast)."""
    h, w = G.shape
    for i in range(h):
        s, d = depths[i], decay[i]
        for j in range(w):
            g = s + t_skin[j] * d
            G[i, j] = g
            for c in range(3):
                P[i, j, c] = np.float32(O[j, c] + g * U[j, c])


@njit(cache=True)
def shadows(li, G, row_m, trans_flat, att_per_m, opaque_per_m, coupled, shadow_db_limit, interface_db, att_db,
            step_db, lit):
    """``UltrasoundSimulator._shadows`` in float32 as numpy computes it: the interface loss of each label change,
    the attenuation over each row step (the first from ``G[0] − row_m``), their running sum down each line
    through opaque tissue (``np.cumsum``'s order), and a sample lit where it is coupled and that sum less its own
    interface and half its own step stays below ``shadow_db_limit``."""
    h, w = li.shape
    zero, half = np.float32(0.0), np.float32(0.5)
    for j in range(w):
        acc = zero
        for i in range(h):
            lab = li[i, j]
            inter = zero if i == 0 else trans_flat[li[i - 1, j] * 256 + lab]
            prev = G[0, j] - row_m if i == 0 else G[i - 1, j]
            at = att_per_m[lab]
            adb = at * np.float32(G[i, j] - prev)
            sdb = adb + inter
            opaque = at >= opaque_per_m
            op = sdb if opaque else inter
            acc = op if i == 0 else acc + op
            shadow = (acc - inter) - (half * adb if opaque else zero)
            interface_db[i, j], att_db[i, j], step_db[i, j] = inter, adb, sdb
            lit[i, j] = coupled[j] and shadow < shadow_db_limit
