"""The Markov labeller: its chunk is a function of the current state, force and truth only, and it scans."""

import numpy as np
import pytest

from controllers.scanners import keys as K
from controllers.scanners.labeller import MarkovLabeller
from twin.spec import CONTACT_FORCE_N, FORCE, STATE


def _obs(p_base, rotvec, force_n, T_base_torso, T_plane, view_ok=False):
    state = np.zeros(12, np.float32)
    state[6:9], state[9:12] = p_base, rotvec
    force = np.zeros(6, np.float32)
    force[2] = -force_n
    atlas = T_plane.copy()
    atlas[:3, 3] += (0.006, -0.004, 0.0)  # the population prior lies a few millimetres off the subject's plane
    return {STATE: state, FORCE: force, K.T_BASE_TORSO: T_base_torso, K.STANDARD_PLANE: T_plane,
            K.ATLAS_PLANE: atlas, K.PLANE_QUALITY: {"ok": view_ok}}


@pytest.fixture()
def truth():
    T_base_torso = np.eye(4)
    T_base_torso[:3, 3] = (0.1, -0.5, -0.2)
    T_plane = np.eye(4)
    import pinocchio as pin

    T_plane[:3, :3] = pin.exp3(np.array([2.6, 0.3, -0.2]))  # probe axis pointing roughly down into the body
    T_plane[:3, 3] = (0.05, 0.02, 0.1)
    return T_base_torso, T_plane


def test_same_state_same_action_whatever_came_before(truth):
    rng = np.random.default_rng(0)
    states = [(rng.normal(0, 0.05, 3) + [0.15, -0.48, -0.1], np.array([np.pi, 0, 0]) + rng.normal(0, 0.2, 3),
               float(rng.choice([0.0, 2.0, 6.0]))) for _ in range(12)]
    fresh = [MarkovLabeller().infer(_obs(*s, *truth))["actions"] for s in states]
    used = MarkovLabeller()
    for order in (range(12), reversed(range(12))):  # the same labeller after other states, in both orders
        for i in order:
            np.testing.assert_array_equal(used.infer(_obs(*states[i], *truth))["actions"], fresh[i])


def test_contact_chunk_regulates_the_force_along_the_probe_axis(truth):
    T_base_torso, T_plane = truth
    T_goal = T_base_torso @ T_plane
    import pinocchio as pin

    rv = pin.log3(T_goal[:3, :3])
    lab = MarkovLabeller(force_setpoint_n=5.0)
    at_plane = lambda f: lab.label(_obs(T_goal[:3, 3], rv, f, T_base_torso, T_plane, view_ok=True))  # noqa: E731
    assert at_plane(2.0)[:, 2].sum() > 0  # too little force: press in (+z is into the body)
    assert at_plane(9.0)[:, 2].sum() < 0  # too much: back off
    assert np.allclose(at_plane(5.0), 0.0, atol=1e-6)  # at the plane and set-point: still (float32 state)
    expected = (5.0 - 2.0) / 1500.0  # the planned indentation change over the chunk (H = 10 steps)
    assert at_plane(2.0)[:, 2].sum() == pytest.approx(expected, rel=0.02)
    assert CONTACT_FORCE_N < 2.0
    # on the skin with the view not yet acceptable: slide towards the subject's plane (here 1 cm along probe x)
    aside = T_goal @ np.array([[1, 0, 0, -0.01], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    chunk = lab.label(_obs(aside[:3, 3], rv, 5.0, T_base_torso, T_plane, view_ok=False))
    assert chunk[:, 0].sum() > 0.005 and abs(chunk[:, 1].sum()) < 1e-6
    held = lab.label(_obs(aside[:3, 3], rv, 5.0, T_base_torso, T_plane, view_ok=True))
    assert np.allclose(held, 0.0, atol=1e-6)  # the view is acceptable: hold


def test_free_space_goes_over_the_atlas_plane_before_descending(truth):
    T_base_torso, T_plane = truth
    T_goal = T_base_torso @ _obs(np.zeros(3), np.zeros(3), 0.0, *truth)[K.ATLAS_PLANE]
    lab = MarkovLabeller()
    far = T_goal[:3, 3] + np.array([0.08, 0.0, 0.05])  # 8 cm aside and 5 cm above (base z up)
    import pinocchio as pin

    rv = pin.log3(T_goal[:3, :3])
    chunk = lab.label(_obs(far, rv, 0.0, T_base_torso, T_plane))
    lateral_probe = chunk[:, :2].sum(0)
    assert np.linalg.norm(lateral_probe) > 0.01  # it moves across first
    assert lab.hover_height(np.linalg.inv(T_goal) @ np.block([[T_goal[:3, :3], far[:, None]],
                                                              [np.zeros((1, 3)), np.ones((1, 1))]])) > 0.02


@pytest.mark.parametrize("task,direction,lying", [(1, 0, "nominal"), (4, 5, "higher"), (3, 2, "lower")])
def test_labeller_scans_training_subjects_on_position_control(task, direction, lying):
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    policy = make_policy("expert")
    assert isinstance(policy, MarkovLabeller) and default_controller(policy) == "position"
    r = run_episode(policy, EpisodeSpec(task=task, subject=3, seed=direction, start_direction=direction,
                                        lying_position=lying, max_duration_s=20.0), controller="position")
    assert r.success, r.metrics
    assert r.metrics["force_peak_n"] < 10.0 and r.metrics["protective_stops"] == 0


def test_the_breath_hold_holds_only_on_a_view_that_stays_acceptable_through_the_breath(truth):
    """hold="breath": ok at this instant but not through the breath (``ok_breath`` false) goes on sliding;
    ok_breath holds. The default (hold="view") holds on the instantaneous ok."""
    T_base_torso, T_plane = truth
    T_goal = T_base_torso @ T_plane
    import pinocchio as pin

    aside = T_goal @ np.array([[1, 0, 0, -0.01], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    rv = pin.log3(aside[:3, :3])
    lab = MarkovLabeller(hold="breath")
    obs = _obs(aside[:3, 3], rv, 5.0, T_base_torso, T_plane)
    obs[K.PLANE_QUALITY] = {"ok": True, "ok_breath": False}
    assert np.abs(lab.label(obs)[:, 0]).sum() > 0.005  # still searching
    assert np.allclose(MarkovLabeller().label(obs)[:, [0, 1, 3, 4, 5]], 0.0)  # the default holds on ok
    obs[K.PLANE_QUALITY] = {"ok": True, "ok_breath": True}
    assert np.allclose(lab.label(obs)[:, [0, 1, 3, 4, 5]], 0.0)  # held


def test_the_breath_hold_aims_at_the_plane_moved_by_the_mean_breathing_displacement(truth):
    T_base_torso, T_plane = truth
    shift = np.array([-0.004, 0.0, 0.0])  # half a 7.5 mm kidney excursion, caudal (-x of the torso)
    lab = MarkovLabeller(hold="breath")
    obs = _obs((0, 0, 0), (0, 0, 0), 5.0, T_base_torso, T_plane)
    plain = lab.goal(obs)
    obs[K.BREATH_SHIFT] = shift
    moved = lab.goal(obs)
    np.testing.assert_array_equal(MarkovLabeller().goal(obs), plain)  # the default aims at the plane itself
    np.testing.assert_allclose(moved[:3, 3] - plain[:3, 3], T_base_torso[:3, :3] @ shift, atol=1e-12)
    np.testing.assert_array_equal(moved[:3, :3], plain[:3, :3])


def test_an_unknown_hold_rule_is_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match="view, breath"):
        MarkovLabeller(hold="forever")


def test_the_nearest_target_slides_towards_the_nearest_clear_window(truth):
    """target="nearest" aims at the privileged nearest clear window instead of the standard plane; the default
    ignores that key; an unknown target is refused with the valid ones."""
    T_base_torso, T_plane = truth
    obs = _obs((0.02, 0.01, 0.0), (0, 0, 0), 5.0, T_base_torso, T_plane)
    window = T_plane.copy()
    window[:3, 3] += (0.0, 0.01, -0.004)
    obs[K.NEAREST_WINDOW] = window
    np.testing.assert_array_equal(MarkovLabeller(target="nearest").goal(obs), T_base_torso @ window)
    np.testing.assert_array_equal(MarkovLabeller().goal(obs), T_base_torso @ T_plane)
    assert not np.allclose(MarkovLabeller(target="nearest").label(obs), MarkovLabeller().label(obs))
    with pytest.raises(ValueError, match="standard, nearest"):
        MarkovLabeller(target="best")


def test_the_nearest_target_scans_a_subject_whose_best_window_is_far_from_the_atlas():
    """Subject 24, task 5: the standard plane's window is 40 degrees from the atlas's, a clear one lies beside
    it; the labeller with target="nearest" reaches an acceptable view there (the runner gives it the key)."""
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    policy = make_policy("expert?target=nearest")
    r = run_episode(policy, EpisodeSpec(task=5, subject=24, seed=5, max_duration_s=12.0), controller="position")
    assert r.success, r.metrics


def test_the_default_target_is_the_privileged_acceptable_pose(truth):
    """The default labeller slides to the teacher target (the standard plane where its view passes, else an
    acceptable pose near it); without that key, to the standard plane."""
    T_base_torso, T_plane = truth
    obs = _obs((0.02, 0.01, 0.0), (0, 0, 0), 5.0, T_base_torso, T_plane)
    np.testing.assert_array_equal(MarkovLabeller().goal(obs), T_base_torso @ T_plane)
    target = T_plane.copy()
    target[:3, 3] += (0.0, 0.008, 0.0)
    obs[K.TEACHER_TARGET] = target
    np.testing.assert_array_equal(MarkovLabeller().goal(obs), T_base_torso @ target)
    assert not np.array_equal(MarkovLabeller(target="nearest").goal({**obs, K.NEAREST_WINDOW: T_plane}),
                              T_base_torso @ target)


@pytest.mark.parametrize("subject,body,seed", [(102, "normal", 3), (40, None, 4)])
def test_the_labellers_hold_passes_where_the_standard_plane_does_not(subject, body, seed):
    """Task 5 on subject 102 (normal) and training subject 40: the standard plane's view fails the criterion
    (forceu atlas, docs/results/atlas/); the labeller's target is an acceptable pose beside it, and the episode's
    final hold passes the criterion at every step."""
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    r = run_episode(make_policy("expert"), EpisodeSpec(task=5, subject=subject, body_type=body, seed=seed,
                                                       max_duration_s=20.0), controller="position")
    assert r.success, r.metrics
    hold = np.asarray(r.series["plane_ok"])[-15:]
    assert hold.all() and np.all(np.asarray(r.series["visible_frac"])[-15:] >= 0.6)
