"""The oracle scanners' compass search does not settle on a view that fails the task: it widens its steps again.

A search converges when every step has halved below ``MIN_STEP``; if its best view then scores under the task's
visible share (0.6), it starts over from that pose with ``RETRY_STEP_SCALE`` times the initial steps, at most
``MAX_RETRIES`` times (validation subject 168 as obese, task 3: converged 11° off the plane at 0.56 and dwelt there;
docs/control.md, "A search that converges short of the task").
"""

import numpy as np
import pytest

from controllers.scanners import search as S
from scenarios.policies.registry import make_policy


def _converge(scanner, score: float) -> None:
    """Score every candidate at ``score`` until the search leaves the search phase or retries."""
    scanner.goto("search")
    for _ in range(200):
        if scanner.phase != "search":
            return
        scanner.scores = [score]
        scanner._next_candidate()


@pytest.mark.parametrize("score, retried", [(0.55, True), (0.7, False)])
def test_a_search_converged_below_the_task_level_widens_its_steps(score, retried):
    scanner = make_policy("hybrid")
    scanner.reset()
    _converge(scanner, score)
    if retried:  # the retries used up, then the dwell
        assert scanner.retries == S.MAX_RETRIES
        assert scanner.evaluations > 3 * 10  # each retry runs a whole compass search again
    else:
        assert scanner.retries == 0
    assert scanner.phase == "dwell"


def test_learned_scanners_keep_their_search():
    scanner = make_policy("hybrid?perception=learned")
    scanner.reset()
    _converge(scanner, 0.3)
    assert scanner.retries == 0 and scanner.phase == "dwell"
