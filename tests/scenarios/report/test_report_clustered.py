"""Resampling subjects: the cluster bootstrap is the plain one with one episode per subject and wider with clustered
outcomes; the sign-flip test is McNemar's on singletons; the report switches method by the protocol's layout."""

import numpy as np
import pytest

from scenarios.report.clustered import (BOOTSTRAP_SEED, bootstrap_ratio, percentile_interval, sign_flip_p,
                                        success_interval)
from scenarios.report.paired import _bootstrap, compare_pair, mcnemar_exact
from scenarios.report.stats import group_stats, wilson_interval


def test_the_cluster_bootstrap_equals_the_plain_one_with_one_episode_per_subject():
    x = np.random.default_rng(3).normal(5.0, 2.0, 40)
    y = np.random.default_rng(4).normal(4.0, 1.0, 40)
    plain = _bootstrap(lambda a, b: float(np.mean(a - b)), (x, y), np.random.default_rng(BOOTSTRAP_SEED))
    draws = bootstrap_ratio(x - y, np.ones_like(x), list(range(40)), np.random.default_rng(BOOTSTRAP_SEED))
    low, high = percentile_interval(draws)
    assert (low, high) == pytest.approx((plain.low, plain.high), rel=1e-9)
    same = bootstrap_ratio(x - y, np.ones_like(x), None, np.random.default_rng(BOOTSTRAP_SEED))
    assert np.allclose(same, draws)


def _clustered(k: int, per: int, rng: np.random.Generator) -> tuple[np.ndarray, list[int]]:
    """k subjects of ``per`` episodes each, every subject all successes or all failures (half of each)."""
    outcomes = np.repeat(np.arange(k) % 2 == 0, per).astype(float)
    order = rng.permutation(outcomes.size)
    return outcomes[order], list(np.repeat(np.arange(k), per)[order])


def test_the_cluster_bootstrap_widens_when_a_subjects_episodes_agree():
    outcomes, subjects = _clustered(10, 5, np.random.default_rng(0))
    ones = np.ones_like(outcomes)
    clustered = percentile_interval(bootstrap_ratio(outcomes, ones, subjects, np.random.default_rng(1)))
    plain = percentile_interval(bootstrap_ratio(outcomes, ones, None, np.random.default_rng(1)))
    assert clustered[1] - clustered[0] > 1.8 * (plain[1] - plain[0])  # ~sqrt(5) wider: 10 subjects, not 50 episodes
    # independent outcomes within subjects: about as wide as the plain one
    independent = (np.random.default_rng(2).random(outcomes.size) < 0.5).astype(float)
    a = percentile_interval(bootstrap_ratio(independent, ones, subjects, np.random.default_rng(1)))
    b = percentile_interval(bootstrap_ratio(independent, ones, None, np.random.default_rng(1)))
    assert (a[1] - a[0]) == pytest.approx(b[1] - b[0], rel=0.3)


def test_success_interval_names_its_method_and_is_never_narrower_than_wilson():
    wilson = wilson_interval(3, 6)
    assert success_interval([1, 1, 0, 1, 0, 0], [1, 2, 3, 4, 5, 6], wilson) == (wilson, "wilson")
    assert success_interval([1, 1, 0, 1, 0, 0], [7] * 6, wilson) == (wilson, "wilson (one subject)")
    all_solved = wilson_interval(20, 20)
    (low, high), method = success_interval([1] * 20, [i // 5 for i in range(20)], all_solved)
    assert method == "cluster bootstrap (4 subjects)" and (low, high) == all_solved  # no width from the bootstrap
    outcomes, subjects = _clustered(10, 5, np.random.default_rng(0))
    (low, high), method = success_interval(outcomes, subjects, wilson_interval(25, 50))
    assert method == "cluster bootstrap (10 subjects)" and low < wilson_interval(25, 50)[0]


def test_the_sign_flip_test_is_mcnemars_on_singletons_and_counts_subjects_when_clustered():
    for a_only, b_only in [(1, 5), (0, 10), (7, 2), (3, 3)]:
        assert sign_flip_p([1] * a_only + [-1] * b_only) == pytest.approx(mcnemar_exact(a_only, b_only))
    assert sign_flip_p([0, 0]) is None
    assert sign_flip_p([5, 5, 5]) == pytest.approx(2 / 8)  # three subjects: p can never go below 2^(1-3)


def _record(arm, episode, subject, success, steps=100, peak=6.0):
    return {"arm": arm, "episode_id": episode, "key": f"{arm}/{episode}", "success": success,
            "plan": {"subject": subject}, "metrics": {"timesteps": steps if success else None},
            "force": {"peak_n": peak, "in_band_frac": 0.9}}


def test_paired_comparisons_resample_subjects_where_episodes_cluster_on_them():
    one_each = [r for i in range(12) for r in (_record("a", f"e{i}", i, i < 9), _record("b", f"e{i}", i, i < 3))]
    c = compare_pair(one_each, "a", "b")
    assert c.method == "episodes" and c.p_value == c.mcnemar_p == pytest.approx(mcnemar_exact(6, 0))
    # the same outcomes on three subjects of four episodes: the episodes no longer count as independent
    three = [dict(r, plan={"subject": int(r["episode_id"][1:]) // 4}) for r in one_each]
    c3 = compare_pair(three, "a", "b")
    assert c3.method == "subjects (3)" and c3.mcnemar_p == c.mcnemar_p
    assert c3.p_value >= 0.25 > c.p_value
    assert c3.success_pts == c.success_pts == pytest.approx(50.0)
    assert c3.success_ci.high - c3.success_ci.low > c.success_ci.high - c.success_ci.low


def test_group_stats_record_the_interval_method():
    from scenarios.report.stats import episode_force_stats

    def with_force(r):
        return dict(r, force=episode_force_stats({"normal_force": [5.0], "stage": [1]}, {}))

    recs = [with_force(_record("a", f"e{i}", i // 5, i % 3 != 0)) for i in range(30)]
    assert group_stats(recs)["success_ci95_method"] == "cluster bootstrap (6 subjects)"
    singles = [with_force(_record("a", f"e{i}", i, i % 3 != 0)) for i in range(30)]
    stats = group_stats(singles)
    assert stats["success_ci95_method"] == "wilson" and stats["success_ci95"] == list(wilson_interval(20, 30))
