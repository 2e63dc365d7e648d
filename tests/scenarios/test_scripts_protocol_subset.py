"""scripts/protocol_subset.py's ``--set``: a protocol field replaced before the plans are made, as ``forceu compare
--set`` does, so a subset pairs with that sweep's episodes; a malformed or unknown field is refused by name."""

from scenarios.protocol import get_scenario


def test_set_gives_the_plans_of_the_overridden_protocol(load_script, capsys, tmp_path):
    script = load_script("protocol_subset")
    assert script.main(["--protocol", "population", "--set", "tasks=[5]", "--ids", "t5-slim-006,t5-obese-011",
                        "--policies", "hybrid", "--out", str(tmp_path / "s"), "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == ["hybrid--hybrid/t5-slim-006", "hybrid--hybrid/t5-obese-011"]
    own = {p.episode_id: p.start_direction for p in get_scenario("population", tasks=[5]).expand()}
    full = {p.episode_id: p.start_direction for p in get_scenario("population").expand() if p.task == 5}
    assert own.keys() == full.keys() and own != full  # why --set and not --tasks: other start directions
    picked = script.select_plans(get_scenario("population", tasks=[5]).expand(), 1, 0, {"t5-slim-006"})
    assert picked[0].start_direction == own["t5-slim-006"]


def test_a_bad_set_is_refused_with_the_valid_fields(load_script, capsys, tmp_path):
    script = load_script("protocol_subset")
    out = str(tmp_path / "s")
    assert script.main(["--set", "bogus=3", "--policies", "hybrid", "--out", out, "--dry-run"]) == 2
    assert "unknown field" in capsys.readouterr().err
    assert script.main(["--set", "tasks", "--policies", "hybrid", "--out", out, "--dry-run"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


def test_lockstep_runs_a_single_batchable_episode_padded_to_n(load_script, capsys, tmp_path):
    """``--lockstep N`` runs even one named episode of a batchable arm in lockstep N (the idle slot padded), so a
    record of a ``forceu compare`` sweep that says ``"lockstep": N`` can be re-run on its own; the default runs it
    alone; a classical arm is never batched; a bad N is refused by name."""
    import json

    script = load_script("protocol_subset")
    batch = "scenarios.policies.examples:PressAlongProbeZBatch?step_m=0.003"
    common = ["--protocol", "quick", "--set", "max_duration_s=1.0", "--ids", "t2-slim-000", "--policies", batch,
              "hybrid"]

    def records(out):
        return {r["policy"]: r for r in (json.loads(p.read_text()) for p in (tmp_path / out).rglob("*.json"))
                if "policy" in r}

    assert script.main([*common, "--lockstep", "2", "--out", str(tmp_path / "n2")]) == 0
    assert script.main([*common, "--out", str(tmp_path / "n1")]) == 0
    padded, alone = records("n2"), records("n1")
    assert padded[batch]["lockstep"] == 2 and "lockstep" not in padded["hybrid"]
    assert "lockstep" not in alone[batch] and "lockstep" not in alone["hybrid"]
    assert "lockstep=2" in capsys.readouterr().out
    assert script.main([*common, "--lockstep", "0", "--out", str(tmp_path / "bad")]) == 2
    assert "lockstep" in capsys.readouterr().err


def test_a_protocol_file_is_taken_as_forceu_compare_takes_it(load_script, capsys, tmp_path):
    script = load_script("protocol_subset")
    out = str(tmp_path / "s")
    assert script.main(["--protocol", "scripts/task5_failure_validation.json", "--ids", "t5-slim-000",
                        "--policies", "hybrid", "--out", out, "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == ["hybrid--hybrid/t5-slim-000"]
    assert script.main(["--protocol", str(tmp_path / "missing.json"), "--policies", "hybrid", "--out", out,
                        "--dry-run"]) == 2
    assert "missing.json" in capsys.readouterr().err
