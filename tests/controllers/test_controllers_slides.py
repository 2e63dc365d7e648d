"""``hilum=slides``: the learned task-5 scanner's breath-long check of its settled plane and 6 mm either side."""

import numpy as np
import pytest

from controllers.perception import hilum as H
from controllers.perception.hilum import HilumEstimate
from controllers.scanners import slides as SL
from controllers.scanners.slides import SlideCheck


def _measure(check: SlideCheck, score: float, settle: int = 2) -> int:
    """Feed one candidate's frames, the probe there from the first; returns the frames it took."""
    n = 0
    pending = len(check.shifts_m)
    while len(check.shifts_m) == pending:
        check.record(score, True, settle)
        n += 1
    return n


def test_each_candidate_is_measured_over_a_breath_after_settling_in_order():
    check = SlideCheck(np.zeros(5), 0.0)
    assert [_measure(check, s) for s in (0.5, 0.4, 0.7)] == [SL.BREATH_STEPS + 2] * 3
    assert check.means == [(0.0, pytest.approx(0.5)), (-0.006, pytest.approx(0.4)), (0.006, pytest.approx(0.7))]
    assert not check.shifts_m


def test_a_candidate_out_of_reach_is_measured_where_the_probe_got_to():
    check = SlideCheck(np.zeros(5), 0.0)
    for _ in range(SL.MOVE_STEPS):
        check.record(0.3, False, 2)
    assert not check.samples  # still moving
    for _ in range(3):
        check.record(0.3, False, 2)
    assert check.samples == [0.3]


@pytest.mark.parametrize("means, kept", [
    ([(0.0, 0.50), (-0.006, 0.54), (0.006, 0.40)], 0.0),  # under SLIDE_GAIN better: the search's plane stays
    ([(0.0, 0.50), (-0.006, 0.56), (0.006, 0.70)], 0.006),  # the better side
    ([(0.0, 0.50), (-0.006, 0.61), (0.006, 0.20)], -0.006),
])
def test_a_shifted_plane_is_kept_only_where_it_beats_the_searchs_by_the_gain(means, kept):
    check = SlideCheck(np.zeros(5), 0.0, shifts_m=[], means=means)
    assert check.choice()[0] == kept


def test_candidates_move_the_searchs_elevation_within_its_bound():
    check = SlideCheck(np.array([0.028, 0.1, 0.0, 0.0, 0.0]), 0.0)
    assert check.candidate(0.03)[0] == pytest.approx(0.028)
    np.testing.assert_allclose(check.candidate(0.03, 0.006), [0.03, 0.1, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(check.candidate(0.03, -0.006), [0.022, 0.1, 0.0, 0.0, 0.0])


def _scanner(mode: str, located: bool = True):
    from controllers.scanners import search as S

    class ByY:  # the share round a point grows towards +y
        def share(self, classes, task_id, T_atlas, T, centre=None):
            return 0.5 + 10.0 * float(centre[1])

    scanner = S.PlaneSearchScanner(perception="learned", hilum=mode, roi="hilum")
    scanner._image_quality, scanner._task_atlas = ByY(), (5, np.eye(4))  # the atlas normal: +y
    scanner.hilum = HilumEstimate(np.zeros(3))
    if located:
        scanner.hilum._points, scanner.hilum.n_points = [np.tile([0.0, 0.0, 0.05], (H.MIN_POINTS, 1))], H.MIN_POINTS
    scanner.phase, scanner.best, scanner.scores = "search", 0.5, [0.4]
    scanner.step = np.zeros(5)  # every step under its minimum: the search settles at this candidate
    return scanner


def test_the_settled_search_checks_the_slides_once_with_a_located_hilum_then_dwells_on_the_best():
    pytest.importorskip("torch")
    scanner = _scanner("slides")
    scanner.p[0] = 0.002
    scanner._next_candidate()
    assert scanner.phase == "slides" and scanner.slides_done
    scanner.slide_check.means = [(0.0, 0.50), (-0.006, 0.44), (0.006, 0.58)]
    scanner._slides_done()
    assert scanner.phase == "dwell" and scanner.best == pytest.approx(0.58)
    assert scanner.p[0] == pytest.approx(0.008) and scanner.slide_shift_m == pytest.approx(0.006)
    T = np.eye(4)
    T[1, 3] = 0.006  # the plane through the moved point: the plane term 0, the share round the moved point
    assert scanner._learned_terms(None, T) == (pytest.approx(0.56), pytest.approx(0.0))
    scanner.phase, scanner.step = "search", np.zeros(5)
    scanner._next_candidate()
    assert scanner.phase == "dwell"  # once an episode


@pytest.mark.parametrize("mode, located", [("plane", True), ("slides", False)])
def test_no_check_without_the_mode_or_a_located_hilum(mode, located):
    pytest.importorskip("torch")
    scanner = _scanner(mode, located)
    scanner._next_candidate()
    assert scanner.phase == "dwell" and scanner.slide_check is None


def test_the_pin_score_weighs_the_distance_over_its_own_scale():
    from controllers.scanners.search import PIN_SCALE_M, PLANE_SCALE_M, learned_score

    assert learned_score(0.8, 0.002, "pin") == pytest.approx(0.8 - 0.002 / PIN_SCALE_M)
    assert learned_score(0.8, 0.002, "plane") == pytest.approx(0.8 - 0.002 / PLANE_SCALE_M)
    assert learned_score(0.8, float("nan"), "pin") == 0.8
