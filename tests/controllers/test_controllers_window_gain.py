"""The task-5 survey's ``window_gain`` (controllers.scanners.survey.check_window_gain): parsed from the policy name,
refused out of range, the default the survey's ``MIN_GAIN`` for the oracle scanners and ``LEARNED_WINDOW_GAIN`` (0)
for ``perception=learned``, and it decides which swept window is kept."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.survey import (LEARNED_WINDOW_GAIN, MIN_GAIN, better_window, check_window_gain,
                                         default_window_gain)
from scenarios.policies.registry import make_policy


def test_the_oracle_default_is_the_surveys_min_gain():
    assert MIN_GAIN == 0.05
    assert HybridScanner().window_gain == MIN_GAIN
    assert HybridScanner(window_gain=None).window_gain == MIN_GAIN
    assert make_policy("admittance").window_gain == MIN_GAIN
    assert default_window_gain("oracle") == MIN_GAIN


def test_the_learned_default_takes_the_best_scored_window():
    pytest.importorskip("torch")
    assert LEARNED_WINDOW_GAIN == 0.0 and default_window_gain("learned") == 0.0
    assert make_policy("hybrid?perception=learned").window_gain == 0.0
    assert make_policy("admittance?perception=learned").window_gain == 0.0
    assert make_policy("hybrid?perception=learned&window_gain=0.05").window_gain == MIN_GAIN  # the former default


def test_the_option_parses_from_the_policy_name():
    assert make_policy("hybrid?window_gain=0").window_gain == 0.0
    assert make_policy("admittance?window_gain=0.02").window_gain == 0.02


@pytest.mark.parametrize("bad", [-0.01, 1.5, float("nan"), "much", True])
def test_a_bad_window_gain_is_refused_with_the_range_named(bad):
    with pytest.raises(ValueError, match=r"window_gain must be a number in \[0, 1\]"):
        HybridScanner(window_gain=bad)
    with pytest.raises(ValueError, match="MIN_GAIN = 0.05 for the oracle, 0.0 for perception=learned"):
        check_window_gain(bad)


def test_the_gain_decides_which_swept_window_is_kept():
    """Two windows swept, the second's best bin 0.025 better (validation subject 10's survey scored 0.532 and
    0.555): the default keeps the first, window_gain=0 takes the second."""
    second = np.eye(4)
    swept = [(None, [(0.000, 0.530), (0.003, 0.532)], [None, None]),
             (second, [(-0.006, 0.555), (0.000, 0.400)], [None, None])]
    kept = {}
    for gain in (MIN_GAIN, 0.0):
        scanner = HybridScanner(window_gain=gain)
        scanner.swept = swept
        kept[gain] = scanner._best_window()
    assert kept[MIN_GAIN][2] is None and kept[MIN_GAIN][1] == pytest.approx(0.003)
    assert kept[0.0][2] is second and kept[0.0][1] == pytest.approx(-0.006)
    assert better_window(0.555, 0.532) is False and better_window(0.555, 0.532, 0.0) is True
