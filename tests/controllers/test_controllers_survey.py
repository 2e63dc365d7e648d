"""The classical scanners' task-5 window survey (controllers/scanners/survey.py and its use in search.py)."""

import math

import numpy as np
import pytest

from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.survey import (GOOD_WINDOW, SURVEY_SWEEP_M, WINDOW_TURNS_RAD, orbit, survey_windows)
from twin.views import atlas_plane
from twin.views.planes import clear_of_bed


def test_an_orbit_keeps_the_imaging_plane_and_the_distance_to_the_pivot():
    T = atlas_plane(5, "normal").T_torso_probe
    pivot = T[:3, 3] + 0.08 * T[:3, 2]
    turned = orbit(T, pivot, math.radians(40.0))
    assert np.allclose(turned[:3, 1], T[:3, 1])  # the plane's normal: the same transverse plane
    assert abs(float(T[:3, 1] @ (turned[:3, 3] - T[:3, 3]))) < 1e-12
    assert np.linalg.norm(turned[:3, 3] - pivot) == pytest.approx(0.08)
    cos = (np.trace(T[:3, :3].T @ turned[:3, :3]) - 1) / 2
    assert math.degrees(math.acos(cos)) == pytest.approx(40.0)


@pytest.mark.parametrize("body", ["slim", "obese"])
def test_task_5_surveys_windows_round_the_kidney_and_other_tasks_none(body):
    T_atlas = atlas_plane(5, body).T_torso_probe
    windows = survey_windows(5, T_atlas)
    assert 1 <= len(windows) <= len(WINDOW_TURNS_RAD)
    for W in windows:
        assert clear_of_bed(W) and abs(float(W[:3, 1] @ T_atlas[:3, 1])) == pytest.approx(1.0)
        cos = (np.trace(T_atlas[:3, :3].T @ W[:3, :3]) - 1) / 2
        assert math.degrees(math.acos(min(1.0, cos))) == pytest.approx(40.0, abs=0.5)
    for task in (1, 2, 3, 4):
        assert survey_windows(task, atlas_plane(task, body).T_torso_probe) == []


def test_the_survey_moves_on_from_a_shadowed_window_and_keeps_the_better_one():
    scanner = HybridScanner()
    window = np.eye(4)
    scanner.surveying, scanner.windows = True, [window]
    scanner.sweep_samples = [(-0.01, 0.3), (0.0, 0.4), (0.01, 0.35)]  # the atlas window: shadowed
    scanner._sweep_done()
    assert scanner.base is window and scanner.transit and scanner.phase != "search"
    assert scanner.sweep_targets == [-SURVEY_SWEEP_M, SURVEY_SWEEP_M] and scanner.surveyed[0] == 0.4
    scanner.transit = False
    scanner.sweep_samples = [(0.006, 0.8), (0.009, 0.85), (-0.02, 0.2)]
    scanner._sweep_done()
    assert scanner.phase == "search" and scanner.base is window and not scanner.surveying
    assert scanner.p[0] == pytest.approx(0.009) and scanner.surveyed[0] == pytest.approx(0.85)


def test_a_good_first_window_ends_the_survey_there():
    scanner = HybridScanner()
    scanner.surveying, scanner.windows = True, [np.eye(4)]
    scanner.sweep_samples = [(0.003, GOOD_WINDOW + 0.02)]
    scanner._sweep_done()
    assert scanner.phase == "search" and scanner.base is None and scanner.windows  # the atlas window kept
