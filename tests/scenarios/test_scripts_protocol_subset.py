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
