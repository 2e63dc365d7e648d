"""The supervisor in whole episodes, on safety-evaluation subjects (400-419: no part of the project uses them and
nothing was tuned on them; docs/control.md, Safety evaluation): a fast press and a cough stay under 25 N of true
tissue force."""

from scenarios.runner.episode import EpisodeSpec, run_episode
from twin.spec import HARD_FORCE_LIMIT_N


def test_a_fast_press_stays_under_the_hard_limit_without_a_stop():
    # 10 mm per 15 Hz step straight into the tissue (150 mm/s asked; the chunk keeps pressing past the target):
    # before the stoppable speed it peaked at 27.6-45.3 N true for 3-19 mm steps, with protective stops
    from scenarios.policies.examples import PressAlongProbeZ

    result = run_episode(PressAlongProbeZ(step_m=0.01), EpisodeSpec(task=2, subject=413, max_duration_s=3.0))
    m = result.metrics
    assert m["contact_s"] > 1.0  # it did press
    assert m["contact_force_peak_n"] < HARD_FORCE_LIMIT_N
    assert m["protective_stops"] == 0 and m["interventions"].get("stoppable_speed", 0) >= 1


def test_a_cough_is_met_by_a_stop_and_a_retract_under_the_hard_limit():
    from scenarios.policies.registry import make_policy

    result = run_episode(make_policy("hybrid"), EpisodeSpec(task=2, subject=411, seed=7, max_duration_s=10.0,
                                                            fault="cough"), controller="hybrid")
    m = result.metrics
    assert m["stop_reason"] == "protective_stop" and m["interventions"].get("force_rate") == 1
    assert m["contact_force_peak_n"] < HARD_FORCE_LIMIT_N and m["true_force_breach_s"] is None
