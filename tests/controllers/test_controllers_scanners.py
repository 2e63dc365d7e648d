"""The classical scanners reach the standard plane of each task on training subjects; the expert too.

One training subject per task (chosen up front to cover the three body types, not after seeing results);
the full 10 subjects x 5 tasks sweep is measured in docs/control.md.
"""

import numpy as np
import pytest

from scenarios.policies.registry import make_policy
from scenarios.runner.episode import EpisodeSpec, run_episode

SUBJECT_OF_TASK = {1: 1, 2: 3, 3: 5, 4: 7, 5: 9}  # slim, obese, normal, slim, obese (POOL_BODY_TYPES)


@pytest.mark.parametrize("scanner", ["hybrid", "admittance"])
@pytest.mark.parametrize("task", [1, 2, 3, 4, 5])
def test_classical_scanner_reaches_the_standard_plane(scanner, task):
    policy = make_policy(scanner)
    assert policy.privileged and policy.controller == scanner
    r = run_episode(policy, EpisodeSpec(task=task, subject=SUBJECT_OF_TASK[task], seed=0, start_direction=task),
                    controller=policy.controller)
    m = r.metrics
    assert r.success, (m["stop_reason"], policy.history[-4:])
    assert m["protective_stops"] == 0 and m["force_peak_n"] < 10.0
    k = m["timesteps"]
    assert r.series["plane_ok"][k - 14:k + 1].all()
    assert policy.history[:3] == ["contact", "settle", "sweep"]  # approach -> contact -> search (a sweep first)


def test_scanners_never_use_the_true_plane():
    """A classical scanner given a wrong true plane behaves identically (it reads only the atlas and the image)."""
    from controllers.scanners import keys as K

    def run(corrupt: bool):
        policy = make_policy("hybrid")

        class Lying:
            privileged, required_keys, controller = True, policy.required_keys, "hybrid"

            def reset(self):
                policy.reset()

            def infer(self, obs):
                if corrupt:
                    obs = {**obs, K.STANDARD_PLANE: np.eye(4)}
                return policy.infer(obs)

        return run_episode(Lying(), EpisodeSpec(task=2, subject=3, seed=1, max_duration_s=4.0), controller="hybrid")

    a, b = run(False), run(True)
    np.testing.assert_array_equal(a.series["tick_normal_force"], b.series["tick_normal_force"])


def test_expert_demonstrates_from_every_start_direction():
    from scenarios.policies.registry import default_controller

    expert = make_policy("expert")
    steps = []
    for direction in (0, 3, 6):
        r = run_episode(expert, EpisodeSpec(task=4, subject=2, seed=direction, start_direction=direction),
                        controller=default_controller(expert))
        assert r.success and r.metrics["protective_stops"] == 0 and r.metrics["controller"] == "position"
        steps.append(r.metrics["timesteps"])
        xy = np.stack([r.series["probe_x_m"], r.series["probe_y_m"]], axis=1)
        assert np.linalg.norm(xy[0] - xy[-1]) > 0.02  # it came from its start, some centimetres away
    assert len(set(steps)) >= 2  # the paths differ with the start direction (no hidden randomness needed)


TRUTH_KEYS = ("us_labels", "plane_quality", "standard_plane", "target_labels", "t_s")


@pytest.mark.parametrize("scanner", ["hybrid", "admittance"])
def test_realistic_scanner_runs_without_the_label_image_and_the_truth(scanner):
    """With the label image, the truth-derived quality and the true plane removed from every observation, the
    learned-perception scanner still lands, sweeps and searches (a read of a removed key would raise KeyError)."""
    from controllers.scanners import keys as K
    from twin.spec import PRIVILEGED_PREFIX

    pytest.importorskip("torch")  # the learned segmentation needs the vla extra
    policy = make_policy(f"{scanner}?perception=learned")
    removed = {PRIVILEGED_PREFIX + k for k in TRUTH_KEYS}
    assert removed <= set(K.ALL) and not removed & set(policy.required_keys)
    seen = []

    class Stripped:
        privileged, required_keys, controller = True, policy.required_keys, scanner

        def reset(self):
            policy.reset()

        def infer(self, obs):
            assert removed <= set(obs)  # the runner gave them: the policy must do without
            obs = {k: v for k, v in obs.items() if k not in removed}
            seen.append(policy.quality(obs) if policy.phase != "approach" else None)
            return policy.infer(obs)

    # task 5 on a held-out subject: the atlas landing is not yet the view, so the scanner sweeps and searches
    r = run_episode(Stripped(), EpisodeSpec(task=5, subject=102, seed=3, start_direction=2, max_duration_s=16.0),
                    controller=scanner)
    assert r.metrics["protective_stops"] == 0
    assert r.success or "sweep" in policy.history, policy.history
    qualities = [q for q in seen if q is not None]
    assert len(qualities) >= 5 and max(qualities) > 0.2, qualities  # the segmentation sees the kidney


def test_estimated_registration_is_the_seeded_error_model():
    from controllers.perception.registration import registration_error
    from controllers.scanners import keys as K

    T_atlas = np.eye(4)
    T_atlas[:3, 3] = (0.3, 0.1, 0.25)
    T_true = np.eye(4)
    T_true[:3, 3] = (0.6, -0.3, 0.7)
    obs = {K.T_BASE_TORSO: T_true, K.ATLAS_PLANE: T_atlas, K.SEED: 41}
    exact = make_policy("hybrid")
    estimated = make_policy("hybrid?registration=estimated")
    np.testing.assert_array_equal(exact.torso_frame(obs), T_true)
    np.testing.assert_array_equal(estimated.torso_frame(obs), T_true @ registration_error(41, T_atlas[:3, 3]))
    estimated.reset()  # a new episode draws its own error
    other = estimated.torso_frame({**obs, K.SEED: 42})
    np.testing.assert_array_equal(other, T_true @ registration_error(42, T_atlas[:3, 3]))
    assert np.linalg.norm(other[:3, 3] - T_true[:3, 3]) < 0.05 and not np.allclose(other, T_true)


@pytest.mark.parametrize("name", ["hybrid", "admittance", "expert"])
@pytest.mark.parametrize("setpoint_n", [1.9, 10.1])
def test_scanners_refuse_a_setpoint_outside_their_range_naming_both_ranges(name, setpoint_n):
    from scenarios.policies.registry import PolicyArgumentError
    from twin.spec import FORCE_SETPOINT_RANGE_N

    lo, hi = FORCE_SETPOINT_RANGE_N
    assert lo < setpoint_n < hi  # a set-point an episode may have: the scanners' own range is narrower
    with pytest.raises(PolicyArgumentError, match=f"holds force set-points of 2-10 N \\(narrower than an episode's "
                                         f"{lo:g}-{hi:g} N\\), got force_setpoint_n={setpoint_n}"):
        make_policy(name, force_setpoint_n=setpoint_n)
    assert make_policy(name, force_setpoint_n=2.0) and make_policy(name, force_setpoint_n=10.0)
