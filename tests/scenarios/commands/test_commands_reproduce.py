"""forceu reproduce: the stages, their commands and estimates, and resuming past finished stages."""

import json

import pytest

from scenarios import cli


def test_dry_run_lists_every_stage_with_its_command(tmp_path, capsys):
    assert cli.main(["reproduce", "--out", str(tmp_path / "r"), "--quick", "--dry-run"]) == 0
    out = capsys.readouterr().out
    for stage in ("[collect]", "[encoders]", "[train]", "[dagger]", "[compare]"):
        assert stage in out, stage
    assert "forceu collect --out" in out and "--episodes 90" in out and "--protocol quick" in out
    assert out.count("forceu train --config") == 4  # the encoders and three presets
    assert not (tmp_path / "r").exists()  # a dry run makes nothing


def test_finished_stages_are_skipped_and_the_rest_resumed(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    (out / "data" / "demos" / "meta").mkdir(parents=True)
    (out / "data" / "demos" / "meta" / "info.json").write_text("{}")
    (out / "runs" / "encoders" / "frames-abc").mkdir(parents=True)
    ran = []
    monkeypatch.setattr(cli, "main", lambda argv: ran.append(argv) or 0)  # record the verbs instead of running
    from scenarios.commands import reproduce

    args = type("A", (), {"out": str(out), "quick": True, "workers": 2, "dry_run": False, "only": ["collect",
                                                                                                     "encoders",
                                                                                                     "train"]})()
    assert reproduce.main(args) == 0
    assert [a[0] for a in ran] == ["train"] * 3 and all("--config" in a for a in ran)
    state = json.loads((out / "reproduce.json").read_text())
    assert set(state["stages"]) == {"train"} and state["quick"] is True


def test_bad_workers_is_a_user_error(tmp_path, capsys):
    assert cli.main(["reproduce", "--out", str(tmp_path), "--workers", "0"]) == 2
    assert "forceu reproduce: error: --workers must be at least 1" in capsys.readouterr().err


@pytest.mark.parametrize("quick", [True, False])
def test_every_stage_command_is_accepted_by_its_verb(tmp_path, quick):
    """Each stage's argv parses with its verb's own parser and passes the verb's argument checks (the encoders
    stage once asked ``forceu train --prepare-only`` without the ``--out`` that train required)."""
    import importlib

    from scenarios.commands import reproduce

    out = tmp_path / "r"
    (out / "data" / "demos").mkdir(parents=True)
    stages = reproduce._stages(out, reproduce.QUICK if quick else reproduce.FULL, 2)
    for stage in stages:
        for argv in stage.argvs():
            parser, module = cli.build_parser(argv[0])
            args = parser.parse_args(argv)  # an argparse error exits (SystemExit): the test fails
            if argv[0] == "train":
                importlib.import_module("scenarios.commands.train")._check_args(args)
            assert module is not None and args.verb == argv[0]
