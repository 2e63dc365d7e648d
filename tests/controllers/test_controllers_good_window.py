"""The task-5 survey's ``good_window`` (controllers.scanners.survey.check_good_window): parsed from the policy name,
refused out of range, ``GOOD_WINDOW`` for the oracle scanners and ``LEARNED_GOOD_WINDOW`` for ``perception=learned``,
and it decides whether a swept window ends the survey."""

from __future__ import annotations

import pytest

from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.survey import GOOD_WINDOW, LEARNED_GOOD_WINDOW, check_good_window, default_good_window
from scenarios.policies.registry import make_policy


def test_the_defaults():
    assert GOOD_WINDOW == 0.75 and HybridScanner().good_window == GOOD_WINDOW
    assert make_policy("admittance").good_window == GOOD_WINDOW and default_good_window("oracle") == GOOD_WINDOW
    assert default_good_window("learned") == LEARNED_GOOD_WINDOW
    assert make_policy("hybrid?good_window=0.8").good_window == 0.8
    assert LEARNED_GOOD_WINDOW == 0.8
    pytest.importorskip("torch")
    assert make_policy("hybrid?perception=learned").good_window == LEARNED_GOOD_WINDOW
    assert make_policy("admittance?perception=learned&good_window=0.75").good_window == GOOD_WINDOW


@pytest.mark.parametrize("bad", [-0.1, 1.2, float("nan"), "high", True])
def test_a_bad_good_window_is_refused_with_the_range_named(bad):
    with pytest.raises(ValueError, match=r"good_window must be a number in \[0, 1\]"):
        HybridScanner(good_window=bad)
    with pytest.raises(ValueError, match="GOOD_WINDOW = 0.75 for the oracle"):
        check_good_window(bad)


def test_the_level_decides_whether_a_window_ends_the_survey():
    """A best bin of 0.78 (a part-shadowed window the learned share over-counts) ends it at 0.75, not at 0.8."""
    ends = {}
    for level in (0.75, 0.8):
        scanner = HybridScanner(good_window=level)
        scanner.surveyed = (0.78, 0.0, None)
        ends[level] = scanner._survey_ends()
    assert ends == {0.75: True, 0.8: False}
