"""scripts/profile_episode.py refuses a record it cannot profile (no plan, policy or controller), naming the file,
before it builds anything."""

import pytest


@pytest.fixture(scope="module")
def prof(load_script):
    return load_script("profile_episode")


@pytest.mark.parametrize("content", [None, "{not json", '{"plan": {}}', '{"plan": {}, "policy": "hybrid"}', "[1, 2]"],
                         ids=["missing", "not-json", "no-policy", "no-controller", "not-a-record"])
def test_a_record_without_a_plan_and_a_policy_is_refused_by_name(prof, tmp_path, capsys, content):
    path = tmp_path / "ep.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(SystemExit):
        prof.parse([str(path)])
    err = capsys.readouterr().err
    assert str(path) in err and "plan and a policy" in err


def test_modes_are_checked(prof, tmp_path, capsys):
    path = tmp_path / "ep.json"
    path.write_text('{"plan": {}, "policy": "hybrid", "controller": "hybrid"}')
    assert prof.parse([str(path)]).mode == "parts"
    with pytest.raises(SystemExit):
        prof.parse([str(path), "--mode", "fast"])
    assert "invalid choice" in capsys.readouterr().err
