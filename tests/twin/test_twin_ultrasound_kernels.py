"""The B-mode label pass's kernels against its numpy reference: the painting and shadows (``twin.ultrasound.kernels``)
bit for bit from the same intersections; the float work before them (``twin.ultrasound.ray_kernels``: the skin
crossing, the depth below the skin, the candidate primitives, the ray intersections, the face's gaps) within
1e-12 m (the intersections' distances 1e-9 m; the candidates equal) (in-order sums against
numpy's pairwise and OpenBLAS ones, about 1e-16 apart), so a frame's labels may differ only where a sample lies on
an edge to that precision: at most 0.1 % of a frame's pixels (none differed on the 150 poses here nor on 855
frames of three quick-protocol episodes, docs/twin.md "Bit-changing cuts")."""

import math

import numpy as np
import pytest

from twin.anatomy import make_subject
from twin.breathing import Breathing
from twin.ultrasound import UltrasoundSimulator
from twin.ultrasound.kernels import row_intervals
from twin.views import standard_plane
from twin.views.planes import pose_at_force


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _poses(subject, rng, n: int):
    """Poses around the five standard planes: pressed at 1-12 N, slid by up to 3 cm, tilted by up to 20 deg."""
    for k in range(n):
        T = pose_at_force(subject, standard_plane(subject, 1 + k % 5).T_torso_probe, float(rng.uniform(1.0, 12.0)))
        T = T.copy()
        T[:3, 3] += rng.uniform(-0.03, 0.03, 3) * np.array([1.0, 1.0, 0.2])
        T[:3, :3] = _rotation(rng.standard_normal(3), math.radians(rng.uniform(0.0, 20.0))) @ T[:3, :3]
        yield T, float(rng.uniform(0.0, 12.0)), float(rng.uniform(0.0, 8.0))


def _differ(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.count_nonzero(a != b))


@pytest.mark.parametrize("subject_id", [0, 1, 2, 12, 105])  # slim, normal, obese, held out
def test_the_compiled_label_pass_agrees_with_the_numpy_reference(subject_id):
    subject = make_subject(subject_id)
    ref, fast = (UltrasoundSimulator(subject, breathing=Breathing("deep", phase_rad=0.3)) for _ in range(2))
    ref._compiled, fast._compiled = False, True
    rng, imaged, px = np.random.default_rng(subject_id), 0, 128 * 128
    for T, force, t in _poses(subject, rng, 30):
        a, b = ref.render(T, force, t), fast.render(T, force, t)
        imaged += a.coupled_frac > 0
        assert np.allclose(a.coupling, b.coupling, rtol=0.0, atol=1e-9) and a.coupled_frac == b.coupled_frac
        assert abs(a.indentation_m - b.indentation_m) <= 1e-12
        assert _differ(a.labels, b.labels) <= px // 1000 and _differ(a.anatomy, b.anatomy) <= px // 1000
        assert _differ(a.bmode, b.bmode) <= px // 200  # the interfaces' incidence cosines feed the echoes
    assert imaged >= 20


@pytest.mark.parametrize("subject_id", [0, 2])
def test_the_float_kernels_agree_with_numpy_within_1e_12(subject_id):
    """Geometry (lines, line parameter, sample points, depth, incidence), candidates, intersections and gaps on both
    paths."""
    from twin.ultrasound.coupling import element_coupling
    from twin.ultrasound.raycast import candidates, intersect
    from twin.ultrasound.ray_kernels import intersect_all

    subject = make_subject(subject_id)
    sim = UltrasoundSimulator(subject, breathing=Breathing("deep", phase_rad=0.3))
    rng, hits, pk, pr = np.random.default_rng(7 + subject_id), 0, sim.pack, sim.probe
    for T, force, t in _poses(subject, rng, 15):
        R, p, lift = T[:3, :3], T[:3, 3], sim.breathing.displacement_m("wall", t)
        for x, y in zip(sim._geometry_reference(R, p, lift), sim._geometry_compiled(R, p, lift)):
            assert np.allclose(x.astype(float), y.astype(float), rtol=0.0, atol=1e-12)
        O, U = sim._geometry_compiled(R, p, lift)[:2]
        offsets = sim._offsets(t)
        idx = candidates(pk, offsets, T, pr.radius_m, pr.depth_m, pr.half_sector)
        assert idx.size and np.array_equal(idx, sim._candidates_compiled(R, p, offsets))
        out = [np.empty((idx.size, len(O))) for _ in range(4)]
        intersect_all(pk.kind, pk.group, pk.M, pk.centre, pk.a, pk.b, pk.radius, idx, offsets, O, U, *out)
        for x, y in zip(intersect(pk, idx, offsets, O, U), out):
            assert np.array_equal(np.isfinite(x), np.isfinite(y))
            assert np.allclose(x[np.isfinite(x)], y[np.isfinite(y)], rtol=0.0, atol=1e-9)
        hits += int(np.isfinite(out[0]).sum())
        a = element_coupling(sim.geometry.angles, pr, R, p, subject.shape, lift, subject.wall_modulus_pa, force,
                             subject.tissue)
        b = sim._coupling_compiled(R, p, lift, force)
        assert np.allclose(a.gap_m, b.gap_m, rtol=0.0, atol=1e-12) and np.array_equal(a.c, b.c)
    assert hits > 1000  # the rays met primitives: ellipsoids and capsules


def test_row_intervals_are_searchsorted_s_on_sorted_and_unsorted_stacks():
    rng = np.random.default_rng(0)
    sim = UltrasoundSimulator(make_subject(1))
    h, w = sim.geometry.size
    G = np.sort(rng.uniform(-0.01, 0.2, (h, w)), axis=0)
    G[h // 2, 3] = G[h // 2 - 1, 3]  # a tie
    t0 = rng.uniform(-0.02, 0.21, (9, w))
    t1 = t0 + rng.uniform(-0.02, 0.1, (9, w))
    t0[0, :4], t1[0, :4] = G[10, :4], G[20, :4]  # keys equal to samples: left and right differ there
    t0[1], t1[1] = np.inf, -np.inf  # no hit
    r_in, r_out = np.empty(t0.shape, np.intp), np.empty(t0.shape, np.intp)

    def same(G, t0, t1) -> bool:
        assert row_intervals(G, t0, t1, r_in, r_out)
        e_in, e_out = sim._rows_of(G, t0, t1)
        return np.array_equal(r_in, e_in) and np.array_equal(r_out, e_out)

    assert same(G, t0, t1)
    # columns that fall in their first rows (a line whose skin lies deeper than λ below the face): numpy's search
    # on an unsorted stack, step for step
    for k in range(40):
        U = G.copy()
        cols = rng.integers(0, w, 1 + k % 5)
        U[: 1 + k % 4, cols] += rng.uniform(0.0, 0.05, (1 + k % 4, cols.size))
        assert same(U, t0, t1), k
    t0[2, 2], t1[3, 5] = np.nan, np.nan
    assert same(G, t0, t1)


def test_the_render_bench_reports_the_label_pass_beside_its_reference():
    from twin.views.bench import time_render

    figures = time_render(n=3, warmup=1)
    assert figures["labels_reference_cpu_median_ms"] > 0.0 and figures["labels_cpu_median_ms"] > 0.0
    assert figures["labels_reference_over_compiled"] == pytest.approx(
        figures["labels_reference_cpu_median_ms"] / figures["labels_cpu_median_ms"])
