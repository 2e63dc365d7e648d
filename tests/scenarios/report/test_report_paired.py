"""Paired comparisons: the exact McNemar test, seeded paired bootstrap intervals, the paper's sections."""

import math
from pathlib import Path

import pytest

from scenarios.report.paired import compare_pair, mcnemar_exact


def _record(arm, episode, success, steps=None, peak=6.0, band=0.9):
    return {"arm": arm, "episode_id": episode, "success": success, "metrics": {"timesteps": steps},
            "force": {"peak_n": peak, "in_band_frac": band}}


def test_mcnemar_exact_matches_the_binomial_tail():
    assert mcnemar_exact(0, 0) is None
    assert mcnemar_exact(1, 5) == pytest.approx(2 * (1 + 6) / 64)
    assert mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)
    assert mcnemar_exact(10, 0) == mcnemar_exact(0, 10)


def test_compare_pair_uses_only_common_episodes_and_is_reproducible():
    recs = []
    for i in range(20):
        recs.append(_record("a", f"e{i}", i % 2 == 0 or i < 6, steps=100 + i, peak=8.0 + 0.1 * i, band=0.8))
        recs.append(_record("b", f"e{i}", i % 2 == 0, steps=150 + i, peak=6.0, band=0.9))
    recs.append(_record("a", "only-a", True, steps=1))
    c1, c2 = compare_pair(recs, "a", "b"), compare_pair(recs, "a", "b")
    assert c1 == c2  # the bootstrap is seeded
    assert c1.episodes == 20 and (c1.a_only, c1.b_only) == (3, 0)
    assert c1.success_pts == pytest.approx(15.0)
    both = [i for i in range(20) if i % 2 == 0]
    expected = sum(100 + i for i in both) / sum(150 + i for i in both) - 1
    assert c1.timesteps_rel.value == pytest.approx(expected) and c1.timesteps_rel.n == len(both)
    assert c1.timesteps_rel.low < c1.timesteps_rel.value < c1.timesteps_rel.high < 0
    assert c1.peak_force_n.value == pytest.approx(2.0 + 0.1 * 9.5)
    assert c1.in_band_pts.value == pytest.approx(-10.0) and math.isclose(c1.in_band_pts.low, -10.0)


def test_the_report_of_a_preset_sweep_has_the_paper_sections(tmp_path, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[3])  # the shipped checkpoints' config.json name the presets
    from scenarios.protocol import get_scenario
    from scenarios.report.document import write_report
    from scenarios.sweep.engine import Arm, run_sweep

    scenario = get_scenario("quick", trials_per_body_type=2)
    arms = [Arm("vla:checkpoints/pi0.5", "position"), Arm("vla:checkpoints/forceu-vla", "position"),
            Arm("hybrid", "hybrid")]
    run_sweep(tmp_path, scenario, arms, episode_fn="scenarios.sweep.synthetic:synthetic_episode", progress=False)
    files = write_report(tmp_path, arms)
    text = files.markdown.read_text()
    for title in ("Paired comparisons (against vla:forceu-vla)", "Ablation (paper Table 2)",
                  "The paper's claims in the twin", "ForceU-VLA vs π0.5: −29.7 % timesteps"):
        assert title in text, title
    data = files.data["comparisons"]
    assert data["presets"]["vla:forceu-vla"] == "forceu-vla" and len(data["paired"]) == 2
    assert {c["arm"] for c in data["claims"]} == {"vla:forceu-vla"}


def test_reference_picks_the_paired_reference_and_a_wrong_one_is_refused_before_any_episode(tmp_path, capsys):
    from scenarios.cli import main

    common = ["--episode-fn", "scenarios.sweep.synthetic:synthetic_episode", "--no-progress", "--workers", "1",
              "--set", "trials_per_body_type=1", "--set", "tasks=[2]", "--policies", "hybrid", "admittance",
              "expert"]
    out = tmp_path / "out"
    assert main(["compare", "--out", str(out), *common, "--reference", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert "--reference 'nonsense' is not an arm" in err and "hybrid" in err and "admittance" in err, err
    assert not (out / "episodes").exists()  # refused before the sweep ran
    assert main(["compare", "--out", str(out), *common, "--reference", "admittance"]) == 0
    text = (out / "report.md").read_text()
    assert "Paired comparisons (against admittance)" in text
    metrics = __import__("json").loads((out / "metrics.json").read_text())
    assert metrics["comparisons"]["paired_reference"] == "admittance"
    assert {c["b"] for c in metrics["comparisons"]["paired"]} == {"admittance"}
    assert main(["compare", "--out", str(out), *common, "--report-only"]) == 0  # the default: the first arm
    assert "Paired comparisons (against hybrid)" in (out / "report.md").read_text()
    assert main(["compare", "--out", str(out), *common, "--report-only", "--reference", "missing"]) == 2
    assert "Paired comparisons (against hybrid)" in (out / "report.md").read_text()  # nothing overwritten


def test_each_arm_of_a_claims_preset_gets_its_row_the_reference_first(tmp_path, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[3])  # the shipped checkpoints' config.json name the presets
    from scenarios.protocol import get_scenario
    from scenarios.report.document import write_report
    from scenarios.sweep.engine import Arm, run_sweep

    scenario = get_scenario("quick", trials_per_body_type=1, tasks=[2])
    arms = [Arm("vla:checkpoints/pi0.5", "position"), Arm("vla:checkpoints/forceu-vla", "position"),
            Arm("vla:checkpoints/forceu-vla+pool-dagger", "position")]
    run_sweep(tmp_path, scenario, arms, episode_fn="scenarios.sweep.synthetic:synthetic_episode", progress=False)
    default = write_report(tmp_path, arms).data["comparisons"]
    timesteps = [c for c in default["claims"] if c["claim"].startswith("ForceU-VLA vs π0.5")]
    # one row per forceu-vla arm, in the arms' order, each against the one pi0.5 arm
    assert [(c["arm"], c["baseline"]) for c in timesteps] == [("vla:forceu-vla", "vla:pi0.5"),
                                                             ("vla:forceu-vla+pool-dagger", "vla:pi0.5")]
    chosen = write_report(tmp_path, arms, reference="vla:checkpoints/forceu-vla+pool-dagger").data["comparisons"]
    assert chosen["paired_reference"] == "vla:forceu-vla+pool-dagger"
    timesteps = [c for c in chosen["claims"] if c["claim"].startswith("ForceU-VLA vs π0.5")]
    assert [c["arm"] for c in timesteps] == ["vla:forceu-vla+pool-dagger", "vla:forceu-vla"]  # the reference first


def test_the_forcevla_claims_appear_with_a_forcevla_arm(tmp_path, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[3])  # the shipped checkpoints' config.json name the presets
    from scenarios.protocol import get_scenario
    from scenarios.report.document import write_report
    from scenarios.sweep.engine import Arm, run_sweep

    scenario = get_scenario("quick", trials_per_body_type=1, tasks=[2])
    arms = [Arm("vla:checkpoints/forceu-vla", "position"), Arm("vla:checkpoints/presets/forcevla", "position")]
    run_sweep(tmp_path, scenario, arms, episode_fn="scenarios.sweep.synthetic:synthetic_episode", progress=False)
    claims = write_report(tmp_path, arms).data["comparisons"]["claims"]
    by_text = {c["claim"]: c for c in claims}
    for text in ("ForceU-VLA vs ForceVLA: +50.2 points success (Fig. 4)",
                 "ForceU-VLA vs ForceVLA: −34.8 % timesteps (Table 1)"):
        assert by_text[text]["arm"] == "vla:forceu-vla" and by_text[text]["baseline"] == "vla:forcevla"
    assert not any("π0" in c["claim"] for c in claims)  # no pi0-family or pi0.5 arm: those claims are left out
