"""numba kernels of the B-mode label pass: the row intervals of the ray–primitive hits, the painting of the labels
and the acoustic shadows (the sample points, the skin distances and the intersections before them:
``twin.ultrasound.ray_kernels``).

``UltrasoundSimulator._label_image`` and ``_shadows`` spent about 40 % of a frame in some sixty numpy calls on
128×128 arrays whose work is elementwise: the line parameter and the sample points, each primitive's entry and
exit distances turned into row intervals (``np.searchsorted`` on the column-stacked line parameter), the painting
in paint order, the wall layers by depth, the incidence cosines at the interfaces, the float32 losses summed down
each line. These kernels do it in four calls, **bit for bit**: the same IEEE operations in the same order (no
``fastmath``, so no fused multiply-adds; float32 where numpy computes in float32, ``np.cumsum``'s running sum
down each column), comparisons and assignments in numpy's order (a later write wins, as in its fancy
assignment). The float work with reductions or transcendental functions (the skin crossing, the intersections,
the matrix products that interpolate the depth, the coupling) was numpy's here; since issue 33's bit-changing
cuts it is ``twin.ultrasound.ray_kernels``', to float tolerance. Used on the compiled tick
(``twin.fast.compiled()``, read when a simulator is built); ``FORCEU_TICK=python`` runs the numpy reference, and
``tests/twin/test_twin_ultrasound_kernels.py`` compares the two, images included.
"""

from __future__ import annotations

import numpy as np

from twin.jit import njit

BIG = 10.0  # as UltrasoundSimulator._rows_of: larger than any range of G [m], so the stacked columns sort


@njit(cache=True)
def _less(a, b):
    """numpy's float order (``npy::float_tag::less``): NaN after every number."""
    return a < b or (b != b and a == a)


@njit(cache=True)
def _searchsorted(arr, keys, right, out):
    """``np.searchsorted(arr, keys, side)`` into ``out`` (the keys' shape), its algorithm step for step
    (numpy/_core/src/npysort/binsearch.cpp): the keys in C order, each bisection starting from the last one's
    bounds (only one bound reset when the key grows), numpy's float order, so its answer is numpy's on any array —
    sorted or not, NaN included — not only the count that a sorted array makes search-order free."""
    n = arr.shape[0]
    kf, of = keys.ravel(), out.ravel()
    lo, hi = 0, n
    last = kf[0] if kf.shape[0] else 0.0
    for m in range(kf.shape[0]):
        key = kf[m]
        if ((not _less(key, last)) if right else _less(last, key)):
            hi = n
        else:
            lo = 0
            hi = hi + 1 if hi < n else n
        last = key
        while lo < hi:
            mid = lo + ((hi - lo) >> 1)
            if ((not _less(key, arr[mid])) if right else _less(arr[mid], key)):
                lo = mid + 1
            else:
                hi = mid
        of[m] = lo


@njit(cache=True)
def _clip_key(t, base):
    """``np.clip(t, -1, 5) + base`` (NaN stays NaN)."""
    return t + base if t != t else min(max(t, -1.0), 5.0) + base


@njit(cache=True)
def row_intervals(G, t0, t1, r_in, r_out):
    """``UltrasoundSimulator._rows_of`` into ``r_in``, ``r_out`` (k, w), bit for bit on any input: the
    column-stacked ``G + j·BIG``, the clipped keys and ``np.searchsorted``'s own search (:func:`_searchsorted`; a
    stack that is not sorted — a line whose skin lies more than λ below the face, where G falls in the first rows —
    or a NaN gives numpy's answer too). Returns True (it once handed such stacks back to numpy)."""
    h, w = G.shape
    flat = np.empty(h * w)
    for j in range(w):
        base = j * BIG
        for i in range(h):
            flat[j * h + i] = G[i, j] + base
    k_n = t0.shape[0]
    lo, hi = np.empty((k_n, w)), np.empty((k_n, w))
    for k in range(k_n):
        for j in range(w):
            lo[k, j], hi[k, j] = _clip_key(t0[k, j], j * BIG), _clip_key(t1[k, j], j * BIG)
    _searchsorted(flat, lo, False, r_in)
    _searchsorted(flat, hi, True, r_out)
    for k in range(k_n):
        for j in range(w):
            ri = min(max(r_in[k, j] - j * h, 0), h)
            ro = min(max(r_out[k, j] - j * h, 0), h)
            r_in[k, j], r_out[k, j] = ri, (ro if t1[k, j] > t0[k, j] else ri)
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
