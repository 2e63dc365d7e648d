"""The failure table: hand-made 15 Hz series, each failing in one way, are classified as that way."""

import pytest

from scenarios.report.failures import classify_failure, failure_rows, failures_section, runs, view_summary

HOLD = 15  # 1 s at 15 Hz (twin.tasks)


def _record(plane_ok, in_band, stage, success=False, stop="time_limit", interventions=None, task=4, episode="e"):
    n = len(stage)
    series = {"t": [i / 15 for i in range(n)], "normal_force": [5.0 if b else 9.0 for b in in_band], "stage": stage,
              "plane_ok": plane_ok, "in_band": in_band, "visible_frac": [0.7 if ok else 0.3 for ok in plane_ok],
              "angle_err_rad": [0.05] * n, "offset_err_m": [0.002 if ok else 0.02 for ok in plane_ok]}
    return {"arm": "a", "episode_id": episode, "key": f"a/{episode}", "success": success, "plan": {"task": task},
            "metrics": {"stop_reason": stop, "interventions": interventions or {}}, "series": series}


def _steps(*blocks):
    """Concatenated runs: (value, length), ..."""
    return [v for value, length in blocks for v in [value] * length]


def test_runs_finds_every_run_of_true_steps():
    assert runs([0, 1, 1, 0, 1]) == [(1, 3), (4, 5)]
    assert runs([]) == [] and runs([1, 1]) == [(0, 2)]


@pytest.mark.parametrize("plane_ok, in_band, stage, extra, expected", [
    # the view never within tolerance, the force fine throughout
    (_steps((0, 100)), _steps((1, 100)), _steps((0, 10), (1, 90)), {}, "never_acceptable"),
    # acceptable three times, each shorter than the hold
    (_steps((0, 30), (1, 10), (0, 10), (1, 14), (0, 36)), _steps((1, 100)), _steps((0, 10), (1, 90)), {},
     "acceptable_short"),
    # the view held 30 steps, but the force left the band in the middle of it
    (_steps((0, 40), (1, 30), (0, 30)), _steps((1, 50), (0, 5), (1, 45)), _steps((0, 10), (1, 90)), {},
     "force_out_of_band"),
    # the probe left the skin for good
    (_steps((0, 40), (1, 10), (0, 50)), _steps((1, 100)), _steps((0, 10), (1, 50), (0, 40)), {}, "lost_contact"),
    # never touched the skin
    (_steps((0, 100)), _steps((0, 100)), _steps((0, 100)), {}, "lost_contact"),
    # a view held long enough, broken by the probe lifting off (the force in band while touching)
    (_steps((0, 40), (1, 30), (0, 30)), _steps((1, 100)), _steps((0, 10), (1, 42), (0, 6), (1, 42)), {},
     "lost_contact"),
    # the supervisor stopped it (whatever the view did)
    (_steps((1, 100)), _steps((0, 100)), _steps((1, 100)), {"stop": "protective_stop"}, "protective_stop"),
    # the policy reported an error
    (_steps((0, 100)), _steps((1, 100)), _steps((1, 100)), {"interventions": {"policy_error": 3}}, "policy_error"),
])
def test_a_failed_episode_gets_the_class_of_its_series(plane_ok, in_band, stage, extra, expected):
    assert classify_failure(_record(plane_ok, in_band, stage, **extra)) == expected


def test_successes_errors_and_old_records():
    ok = _record(_steps((1, 20)), _steps((1, 20)), _steps((1, 20)), success=True)
    assert classify_failure(ok) is None
    assert classify_failure({"arm": "a", "key": "a/e", "episode_id": "e", "error": "RuntimeError: boom"}) == \
        "policy_error"
    old = _record(_steps((0, 30)), _steps((1, 30)), _steps((1, 30)))
    del old["series"]["plane_ok"]
    assert classify_failure(old) == "unrecorded"


def test_the_view_summary_and_the_table_per_arm():
    rec = _record(_steps((0, 30), (1, 10), (0, 10), (1, 14), (0, 36)), _steps((1, 100)), _steps((0, 10), (1, 90)),
                  task=5, episode="t5-x")
    summary = view_summary(rec["series"])
    assert summary["acceptable_steps"] == 24 and summary["longest_acceptable_steps"] == 14
    assert summary["first_acceptable_step"] == 30 and summary["visible_frac_max"] == pytest.approx(0.7)
    assert summary["offset_err_min_m"] == pytest.approx(0.002)
    never = _record(_steps((0, 50)), _steps((1, 50)), _steps((1, 50)), episode="t4-y")
    solved = _record(_steps((1, 20)), _steps((1, 20)), _steps((1, 20)), success=True, episode="t4-z")
    error = {"arm": "a", "key": "a/t1-w", "episode_id": "t1-w", "error": "boom", "plan": {"task": 1}}
    [row] = failure_rows([rec, never, solved], [error], ["a"])
    assert row["episodes"] == 4 and row["failures"] == 3
    assert row["counts"]["acceptable_short"] == 1 and row["counts"]["never_acceptable"] == 1
    assert row["counts"]["policy_error"] == 1
    assert row["episodes_by_task"] == {"5": {"acceptable_short": ["t5-x"]}, "4": {"never_acceptable": ["t4-y"]},
                                       "1": {"policy_error": ["t1-w"]}}
    section, rows = failures_section([rec, never, solved], [error], ["a"])
    table = section.blocks[-1]
    assert table.header[-1] == "failures on tasks 1 / 4 / 5"
    assert table.rows == [["a", "3/4", "1", "1", "1", "1 / 1 / 1"]]
