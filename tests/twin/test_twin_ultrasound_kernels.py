"""The B-mode label pass's kernels (``twin.ultrasound.kernels``) against its numpy reference: bit for bit."""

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


@pytest.mark.parametrize("subject_id", [0, 1, 2, 12, 105])  # slim, normal, obese, held out
def test_the_compiled_label_pass_equals_the_numpy_reference_bit_for_bit(subject_id):
    subject = make_subject(subject_id)
    ref, fast = (UltrasoundSimulator(subject, breathing=Breathing("deep", phase_rad=0.3)) for _ in range(2))
    ref._compiled, fast._compiled = False, True
    rng, imaged = np.random.default_rng(subject_id), 0
    for T, force, t in _poses(subject, rng, 30):
        a, b = ref.render(T, force, t), fast.render(T, force, t)
        imaged += a.coupled_frac > 0
        assert np.array_equal(a.labels, b.labels) and np.array_equal(a.anatomy, b.anatomy)
        assert a.bmode.tobytes() == b.bmode.tobytes()  # the interfaces' incidence cosines feed the echoes
    assert imaged >= 20


def test_row_intervals_count_as_searchsorted_and_refuse_an_unsorted_stack():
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
    assert row_intervals(G, t0, t1, r_in, r_out)
    e_in, e_out = sim._rows_of(G, t0, t1)
    assert np.array_equal(r_in, e_in) and np.array_equal(r_out, e_out)
    G[5, 7], G[6, 7] = G[6, 7], G[5, 7] - 1e-3  # a column that falls: numpy's search order would decide
    assert not row_intervals(G, t0, t1, r_in, r_out)
    t0[2, 2] = np.nan
    assert not row_intervals(np.sort(G, axis=0), t0, t1, r_in, r_out)


def test_the_render_bench_reports_the_label_pass_beside_its_reference():
    from twin.views.bench import time_render

    figures = time_render(n=3, warmup=1)
    assert figures["labels_reference_cpu_median_ms"] > 0.0 and figures["labels_cpu_median_ms"] > 0.0
    assert figures["labels_reference_over_compiled"] == pytest.approx(
        figures["labels_reference_cpu_median_ms"] / figures["labels_cpu_median_ms"])
