"""pause=best (controllers.scanners.pause): task 5's learned search holds a new best view scoring at least the rule's
share for the success hold before it steps on (issue 31); off, the search as before."""

import numpy as np
import pinocchio as pin
import pytest

from controllers.scanners import keys as K
from controllers.scanners.admittance import AdmittanceScanner
from controllers.scanners.pause import PAUSE_LEVEL, PAUSE_STEPS, check_pause
from controllers.scanners.sweeps import goal_pose
from scenarios.policies.registry import make_policy
from twin.spec import FORCE, STATE
from twin.tasks import TASKS


def test_pause_parses_and_refuses_bad_values_by_name():
    assert check_pause(None, "learned") == check_pause(None, "oracle") == "off"
    assert check_pause("best", "learned") == "best"
    assert make_policy("admittance?perception=learned&pause=best").pause == "best"
    assert make_policy("admittance?perception=learned").pause == "off"
    with pytest.raises(ValueError, match="pause must be one of off, best"):
        check_pause("hold", "learned")
    with pytest.raises(ValueError, match="best with perception=learned only"):
        AdmittanceScanner(pause="best")
    with pytest.raises(Exception, match="pause must be one of off, best"):
        make_policy("admittance?perception=learned&pause=always")


def test_the_pause_is_the_success_hold_at_the_rule_s_share():
    assert PAUSE_STEPS == TASKS[5].hold_steps == 15
    assert PAUSE_LEVEL == TASKS[5].tolerance.visible_frac == 0.6


def _obs(T_base_probe: np.ndarray, force_n: float = 5.0) -> dict:
    state = np.zeros(12)
    state[6:9], state[9:12] = T_base_probe[:3, 3], pin.log3(T_base_probe[:3, :3])
    return {STATE: state, FORCE: np.array([0.0, 0.0, -force_n, 0.0, 0.0, 0.0]), K.T_BASE_TORSO: np.eye(4),
            K.ATLAS_PLANE: np.eye(4), K.TASK_ID: 5, K.SEED: 0}


def _searched(pause: str, peak: float, steps: int = 160) -> tuple[list, AdmittanceScanner]:
    """A learned admittance scanner's task-5 search on a hand-made view: the probe placed exactly at each chunk's goal
    (an ideal controller, exact registration), the score ``peak`` at the starting pose less 0.05 per millimetre of
    elevation from it (every other step fails to improve), so the search converges on the starting pose. The goal
    at each step, in order."""
    scanner = AdmittanceScanner(perception="learned", registration="exact", pause=pause)
    scanner.reset()
    scanner.swept = [(None, [], [])]  # the survey ran (task 5): the pause's gate
    scanner.limits = np.array([0.03, 0.05, 0.05, 0.04, 0.05])
    scanner.goto("search")
    scanner.quality = lambda obs: peak - 50.0 * abs(float(obs[STATE][7]))  # y: the elevation slide from 0
    goals = []
    for _ in range(steps):
        T_goal = goal_pose(np.eye(4), scanner.candidate)
        goals.append(tuple(np.round(scanner.candidate, 9)))
        if scanner.phase != "search":
            break
        scanner._search_chunk(_obs(T_goal))
    return goals, scanner


def _longest_stay(goals: list) -> int:
    longest = run = 1
    for a, b in zip(goals, goals[1:]):
        run = run + 1 if a == b else 1
        longest = max(longest, run)
    return longest


def test_pause_best_holds_a_good_best_view_for_the_success_hold():
    goals_off, off = _searched("off", peak=0.9)
    goals_on, on = _searched("best", peak=0.9)
    # off: the starting pose is scored over its settle and measure frames only, then the search steps on
    assert _longest_stay(goals_off[:40]) == off.settle_search + off.measure_steps
    # best: the same frames, then the success hold at the pose before the next candidate
    assert _longest_stay(goals_on[:40]) == on.settle_search + on.measure_steps + PAUSE_STEPS
    assert goals_on[0] == goals_on[on.settle_search + on.measure_steps + PAUSE_STEPS - 1] != goals_on[20]
    # the search's choices are the same, only later: the goals visited in the same order
    assert [g for i, g in enumerate(goals_off) if i == 0 or g != goals_off[i - 1]][:6] == \
        [g for i, g in enumerate(goals_on) if i == 0 or g != goals_on[i - 1]][:6]


def test_no_pause_under_the_rule_s_share_or_off_task_5():
    goals, _ = _searched("best", peak=0.5)  # a best view the scanner itself rates below an acceptable share
    assert _longest_stay(goals[:40]) == 5
    scanner = AdmittanceScanner(perception="learned", registration="exact", pause="best")
    scanner.reset()  # no survey swept (tasks 1-4): no pause
    scanner.best, scanner.scores = -1.0, [0.9, 0.9, 0.9]
    scanner._next_candidate()
    assert scanner.paused is None and not np.array_equal(scanner.candidate, scanner.p)
