"""The two-stack equivalence table (scenarios/report/equivalence.py): synthetic records, then the table's commands
re-run on a small protocol with the Python and the compiled tick."""

import json

import pytest

from scenarios.report.equivalence import TOLERANCES, compare_sweeps, main, markdown, sign_test_p
from twin.errors import ForceuError


def _write(root, arm, episode, success, force, hold, steps):
    path = root / "episodes" / arm / f"{episode}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"key": f"{arm}/{episode}", "arm": arm, "success": success,
                                "metrics": {"force_mean_n": force, "force_hold_rmse_n": hold, "timesteps": steps}}))


def test_equal_within_tolerances_holds(tmp_path):
    for side, df in (("a", 0.0), ("b", 0.01)):
        _write(tmp_path / side, "hybrid", "e1", True, 5.0 + df, 0.2, 60)
        _write(tmp_path / side, "hybrid", "e2", False, 4.0 - df, None, None if side == "a" else None)
    result = compare_sweeps(tmp_path / "a", tmp_path / "b")
    assert result["holds"], result
    assert "| hybrid | 2 | 1 / 1 | 0 (0, 0) | 100.0 % |" in markdown(result)


@pytest.mark.parametrize("change", ["success", "force", "steps"])
def test_each_rule_can_fail(tmp_path, change):
    _write(tmp_path / "a", "admittance", "e1", True, 5.0, 0.2, 100)
    _write(tmp_path / "b", "admittance", "e1", change != "success",
           5.0 + (2 * TOLERANCES["force_mean_n"] if change == "force" else 0.0), 0.2,
           100 * (1 + 2 * TOLERANCES["timesteps_rel"]) if change == "steps" else 100)
    result = compare_sweeps(tmp_path / "a", tmp_path / "b")
    assert not result["holds"]
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1


def _arm(root, steps_a, steps_b):
    for i, (x, y) in enumerate(zip(steps_a, steps_b)):
        _write(root / "a", "hybrid", f"e{i}", True, 5.0, 0.2, x)
        _write(root / "b", "hybrid", f"e{i}", True, 5.0, 0.2, y)
    return compare_sweeps(root / "a", root / "b")["arms"]["hybrid"]


def test_one_branch_flip_in_thirty_episodes_holds_though_it_moves_the_mean(tmp_path):
    steps = [120 + i for i in range(30)]
    row = _arm(tmp_path, steps, steps[:-1] + [steps[-1] + 160])  # the quick protocol's t5-normal-001 in kind
    assert row["holds"] and abs(row["timesteps_rel_diff"]) > 0.02 and row["timesteps_agree_frac"] == 29 / 30


def test_two_flips_in_thirty_or_a_shift_of_every_episode_fail(tmp_path):
    steps = [120 + i for i in range(30)]
    flips = _arm(tmp_path / "flips", steps, steps[:-2] + [s + 160 for s in steps[-2:]])
    assert not flips["holds"] and flips["timesteps_agree_frac"] < TOLERANCES["timesteps_agree_frac"]
    shift = _arm(tmp_path / "shift", steps, [s + 1 for s in steps])  # each within 2 %, all the same way
    assert shift["timesteps_agree_frac"] == 1.0 and shift["timesteps_shift_p"] < 1e-8 and not shift["holds"]


def test_the_sign_test():
    assert sign_test_p([]) == sign_test_p([0, 0]) == 1.0
    assert sign_test_p([1, -1]) == 1.0 and sign_test_p([3]) == 1.0
    assert sign_test_p([1] * 5) == pytest.approx(2 / 32)
    assert sign_test_p([1, 1, 1, 1, 1, -2]) == pytest.approx(2 * 7 / 64)


def test_different_episodes_and_empty_dirs_are_refused(tmp_path, capsys):
    _write(tmp_path / "a", "hybrid", "e1", True, 5.0, 0.2, 60)
    _write(tmp_path / "b", "hybrid", "e2", True, 5.0, 0.2, 60)
    with pytest.raises(ForceuError, match="different episodes"):
        compare_sweeps(tmp_path / "a", tmp_path / "b")
    assert main([str(tmp_path / "a"), str(tmp_path / "empty")]) == 2
    assert "no episode records" in capsys.readouterr().err


def test_the_two_stacks_are_equivalent_on_a_small_protocol(tmp_path, monkeypatch):
    pytest.importorskip("numba")
    from scenarios.protocol import get_scenario
    from scenarios.sweep.engine import Arm, run_sweep

    scenario = get_scenario("quick", tasks=[3], subjects={"slim": [101], "normal": [102]}, trials_per_body_type=1,
                            max_duration_s=15.0)
    arms = [Arm("hybrid", "hybrid"), Arm("admittance", "admittance")]
    for mode in ("python", "compiled"):
        monkeypatch.setenv("FORCEU_TICK", mode)
        run_sweep(tmp_path / mode, scenario, arms, workers=1, progress=False)
    result = compare_sweeps(tmp_path / "python", tmp_path / "compiled")
    assert result["holds"], markdown(result)
    assert sum(r["success_a"] for r in result["arms"].values()) >= 3  # the episodes mostly succeed


def _successes(root, side, arm, flags):
    for i, ok in enumerate(flags):
        _write(root / side, arm, f"e{i:03d}", ok, 5.0, 0.2, 100 if ok else None)


@pytest.mark.parametrize("differs, holds", [(3, True), (4, False)])
def test_a_classical_arm_may_differ_in_three_percent_of_its_episodes_when_asked(tmp_path, differs, holds):
    flags = [True] * 100
    _successes(tmp_path, "a", "hybrid", flags)
    _successes(tmp_path, "b", "hybrid", [not f if i < differs else f for i, f in enumerate(flags)])
    assert not compare_sweeps(tmp_path / "a", tmp_path / "b")["holds"]  # identical by default
    row = compare_sweeps(tmp_path / "a", tmp_path / "b", {"success_agree_frac": 0.97})["arms"]["hybrid"]
    assert row["success_agree_frac"] == pytest.approx(1 - differs / 100) and row["holds"] is holds
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--success-agree", "0.97"]) == (0 if holds else 1)


def test_a_learned_arm_is_judged_by_mcnemar_and_three_points(tmp_path):
    base = [i % 3 != 0 for i in range(100)]  # 66 successes
    _successes(tmp_path, "a", "vla:m", base)
    swapped = list(base)
    swapped[0], swapped[1] = True, False  # one gained, one lost: the same rate, p = 1
    _successes(tmp_path, "b", "vla:m", swapped)
    row = compare_sweeps(tmp_path / "a", tmp_path / "b")["arms"]["vla:m"]
    assert row["judged_as"] == "learned" and row["success_mcnemar_p"] == 1.0 and row["holds"]
    gained = [True if i % 3 == 0 and i < 30 else f for i, f in enumerate(base)]  # 10 gained, none lost
    _successes(tmp_path, "c", "vla:m", gained)
    row = compare_sweeps(tmp_path / "a", tmp_path / "c")["arms"]["vla:m"]
    assert row["success_b_only"] == 10 and row["success_mcnemar_p"] < 0.01 and not row["holds"]


def test_common_compares_a_subset_against_a_whole_sweep(tmp_path, capsys):
    _successes(tmp_path, "a", "hybrid", [True] * 6)
    for i in (0, 3):
        _write(tmp_path / "b", "hybrid", f"e{i:03d}", True, 5.0, 0.2, 100)
    with pytest.raises(ForceuError, match="--common"):
        compare_sweeps(tmp_path / "a", tmp_path / "b")
    result = compare_sweeps(tmp_path / "a", tmp_path / "b", common=True)
    assert result["holds"] and result["arms"]["hybrid"]["episodes"] == 2 and result["episodes_only_a"] == 4
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--common"]) == 0
    assert "A alone holds 4" in capsys.readouterr().out
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--success-agree", "1.5"]) == 2
