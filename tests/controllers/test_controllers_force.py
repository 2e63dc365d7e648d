"""Force regulation on all three body types, by both force controllers: step response and sliding."""

import pytest

from controllers.bench import force_step_response, sliding_force_rmse


@pytest.mark.parametrize("controller", ["hybrid", "admittance"])
@pytest.mark.parametrize("body_type", ["slim", "normal", "obese"])
def test_force_step_response_within_tolerance(controller, body_type):
    r = force_step_response(controller, body_type, from_n=2.0, to_n=6.0, duration_s=1.5)
    assert abs(r["steady_state_error_n"]) < 0.1
    assert r["steady_state_std_n"] < 0.1
    assert r["overshoot_pct"] < 10.0
    assert r["rise_time_s"] is not None and r["rise_time_s"] < 0.4
    assert r["settling_time_s"] < 1.0


@pytest.mark.parametrize("controller", ["hybrid", "admittance"])
@pytest.mark.parametrize("body_type", ["slim", "normal", "obese"])
def test_force_held_while_sliding_at_1cm_per_s(controller, body_type):
    r = sliding_force_rmse(controller, body_type, speed_m_s=0.01, distance_m=0.03)
    assert r["sliding_s"] > 2.5
    assert r["rmse_n"] < 0.5  # the goal (literature: < 0.57 N, Bao et al. 2023)
    assert abs(r["mean_n"] - 5.0) < 0.25
    assert r["rmse_measured_n"] < 0.5


@pytest.mark.parametrize("controller", ["hybrid", "admittance"])
@pytest.mark.parametrize("subject", [101, 102, 103])
def test_force_held_in_the_success_hold_on_held_out_subjects(controller, subject):
    # task 3's oblique subcostal window: the search slides the probe at 15 mm/s over the sloping skin while the
    # plane is already acceptable, with normal breathing; a force loop without integral action held 1.2-1.8 N off
    # the set-point there (issue: hold RMSE after first reaching 90 % of it); the literature holds < 0.57 N
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    #
    # The loop is measured against the set-point it regulates (the metrics' "effective" figures): the episode's 5 N,
    # or, with the held-force governor on, 5 N capped by the governor's ceiling on the contact-force magnitude
    # (controllers.held_force.ForceCeiling), which on this window (|F| = 1.6 x the probe axis) is 3.5-4.2 N
    from controllers.safety import SafetyLimits

    policy = make_policy(controller)
    r = run_episode(policy, EpisodeSpec(task=3, subject=subject, seed=5, breathing="normal", max_duration_s=10.0),
                    controller=controller)
    m = r.metrics
    assert m["success"]
    assert m["force_hold_rmse_effective_n"] < 0.5
    if SafetyLimits().held is None:  # the governor off: the effective set-point is the episode's
        assert m["force_setpoint_effective_mean_n"] == 5.0
        assert m["force_hold_rmse_effective_n"] == m["force_hold_rmse_n"]
    else:  # on: the loop holds less than asked on the probe axis, still inside the task's 3-8 N band
        assert 3.3 < m["force_setpoint_effective_mean_n"] < 5.0
