"""The comparison report: files on a tiny protocol, numbers consistent with the records, the CLI."""

import json
import re

import pytest

from scenarios.cli import main as forceu
from scenarios.protocol import get_scenario
from scenarios.report.document import write_report
from scenarios.report.stats import episode_force_stats
from scenarios.sweep.engine import Arm, run_sweep
from scenarios.sweep.store import SweepError, SweepStore

SYNTHETIC = "scenarios.sweep.synthetic:synthetic_episode"
PNGS = ("success_per_task.png", "timesteps_table.png", "force_profile_task2.png", "per_bmi.png")


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    arms = [Arm("hybrid", "hybrid"), Arm("admittance", "admittance"), Arm("hybrid", "position")]
    scenario = get_scenario("quick", tasks=[1, 2], trials_per_body_type=3)  # 18 episodes per arm
    run_sweep(out, scenario, arms, episode_fn=SYNTHETIC, progress=False)
    return out, write_report(out, arms), arms


def test_report_files_exist_and_the_html_is_self_contained(tiny_report):
    out, files, _ = tiny_report
    for name in ("report.md", "report.html", "metrics.json", "scenario.json", *PNGS):
        assert (out / name).stat().st_size > 200, name
    for name in PNGS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = files.html.read_text()
    shown = [name for name in PNGS if name != "timesteps_table.png"]  # Table 1 is shown as a table, once
    assert html.count('src="data:image/png;base64,') == len(shown)
    assert not re.search(r'(src|href)="(?!data:)', html)  # nothing outside the file
    md = files.markdown.read_text()
    assert all(f"]({name})" in md for name in shown)
    steps_section = md.split("## Timesteps to success", 1)[1].split("\n## ", 1)[0]
    assert "![" not in steps_section and steps_section.count("| Method |") == 1
    assert "`timesteps_table.png`" in steps_section
    assert "SYNTHETIC DATA" in md and "SYNTHETIC DATA" in html


def table_row(md, section, label):
    """The cells of the row ``label`` in the first table after the heading that starts with ``section``."""
    text = md.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if line.startswith("|") and cells[0] == label:
            return cells
    raise AssertionError(f"no row {label!r} in section {section!r}")


def test_report_numbers_are_those_of_the_episode_records(tiny_report):
    out, files, arms = tiny_report
    metrics = json.loads(files.metrics.read_text())
    recs = SweepStore(out).load_records()
    assert metrics["recorded_episodes"] == len(recs) == 54 and metrics["complete"]
    md = files.markdown.read_text()
    for arm in arms:
        mine = [r for r in recs if r["arm"] == arm.label]
        for task in (1, 2):
            rt = [r for r in mine if r["plan"]["task"] == task]
            stats = metrics["metrics"]["per_task"][arm.label][str(task)]
            assert (stats["n"], stats["successes"]) == (len(rt), sum(r["success"] for r in rt))
            steps = [r["metrics"]["timesteps"] for r in rt if r["success"]]
            assert stats["timesteps"]["mean"] == pytest.approx(sum(steps) / len(steps))
            # the Table 1 cell of the markdown shows the same mean
            row = table_row(md, "Timesteps to success", arm.label)
            assert row[task].strip("*") == f"{sum(steps) / len(steps):.0f}"
            rate = 100 * sum(r["success"] for r in rt) / len(rt)
            assert table_row(md, "Success rate per task", arm.label)[task].strip("*").startswith(f"{rate:.1f} [")
        overall = metrics["metrics"]["overall"][arm.label]
        assert overall["successes"] == sum(r["success"] for r in mine)
        assert overall["safety"]["protective_stops"] == sum(r["metrics"]["protective_stops"] for r in mine)
        contact = sum(r["force"]["contact_s"] for r in mine)
        assert overall["force"]["mean_n"] == pytest.approx(sum(r["force"]["sum_ns"] for r in mine) / contact)
        for r in mine:  # the per-episode force stats are those of the record's own series and metrics
            assert r["force"] == pytest.approx(episode_force_stats(r["series"], r["metrics"]))


def test_report_says_which_subjects_seeds_and_versions_produced_it(tiny_report):
    out, files, _ = tiny_report
    prov = json.loads(files.metrics.read_text())["provenance"]
    assert prov["subjects"] == {"101": "slim", "102": "normal", "103": "obese"}
    assert len(prov["seeds"]) == 18 and prov["seeds"][0] == 10_000
    assert prov["packages"]["numpy"] and prov["code_versions_of_records"]
    md = files.markdown.read_text()
    assert "101 (slim), 102 (normal), 103 (obese)" in md and "Seeds: 18 per policy, 10000–22002" in md
    assert prov["code_version_of_report"] in md


def test_report_from_hand_made_records(tmp_path):
    """Two arms, known outcomes: the report's rates and timesteps are the hand-computed ones."""
    scenario = get_scenario("quick", tasks=[1], subjects={"slim": [101]}, trials_per_body_type=3)
    store = SweepStore(tmp_path)
    arms = [Arm("hybrid", "hybrid"), Arm("admittance", "admittance")]
    store.write_manifest({"format": "forceu-sweep/1", "scenario": scenario.to_dict(), "episode_fn": "hand",
                          "episode_options": {}, "arms": [a.to_dict() for a in arms], "runs": []})
    outcomes = {"hybrid": [(True, 120), (True, 180), (False, None)], "admittance": [(False, None)] * 3}
    for arm in arms:
        for plan, (ok, steps) in zip(scenario.expand(), outcomes[arm.policy]):
            series = {"t": [0.0, 1 / 15, 2 / 15], "normal_force": [0.0, 5.0, 7.0], "stage": [0, 1, 1]}
            metrics = {"timesteps": steps, "protective_stops": 0, "interventions": {}}
            store.write_record({"key": f"{arm.slug}/{plan.episode_id}", "arm": arm.label, "policy": arm.policy,
                                "controller": arm.controller, "episode_id": plan.episode_id, "plan": plan.to_dict(),
                                "success": ok, "metrics": metrics, "series": series,
                                "force": episode_force_stats(series, metrics), "code_version": "test"})
    files = write_report(tmp_path, force_task=1)
    m = json.loads(files.metrics.read_text())["metrics"]
    assert m["per_task"]["hybrid"]["1"]["success_rate"] == pytest.approx(2 / 3)
    assert m["task_average"]["hybrid"]["timesteps"] == 150.0 and m["task_average"]["admittance"]["timesteps"] is None
    assert m["overall"]["hybrid"]["force"]["mean_n"] == pytest.approx(6.0)
    md = files.markdown.read_text()
    assert "| hybrid | **66.7 [21–94]** | **66.7** | 66.7 [21–94] |" in md  # best of the column in bold
    assert "| admittance | 0.0 [0–56] | 0.0 | 0.0 [0–56] |" in md
    assert "| hybrid | 150 | 150.0 |" in md and "| admittance | — | — |" in md  # one row with values: no bold
    with pytest.raises(SweepError, match="not a task"):
        write_report(tmp_path, force_task=4)


def test_compare_cli_runs_resumes_and_rebuilds_the_report(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["compare", "--out", str(out), "--set", "tasks=[2]", "--set", "trials_per_body_type=1",
            "--policies", "hybrid", "admittance",  # not the shipped checkpoints: this test is about resuming
            "--episode-fn", SYNTHETIC, "--workers", "1", "--no-progress"]
    assert forceu(args) == 0
    assert "hybrid: success" in capsys.readouterr().out
    assert forceu(args) == 2  # records exist: refuse without --resume
    assert "--resume" in capsys.readouterr().err
    assert forceu([*args, "--resume", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ran"] == 0 and summary["recorded_episodes"] == 6 and summary["complete"]
    (out / "report.md").unlink()
    assert forceu(["compare", "--out", str(out), "--report-only"]) == 0 and (out / "report.md").exists()
    capsys.readouterr()
    assert forceu(["compare", "--dry-run", "--protocol", "paper", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["episodes_per_policy"] == 225 and [p["policy"] for p in plan["policies"]][:2] == ["hybrid",
                                                                                                  "admittance"]
    assert forceu(["compare", "--out", str(out), "--protocol", "nope"]) == 2
    assert "Valid: quick, paper, robustness" in capsys.readouterr().err
