"""Damaged meta files (issue 35, item 6): `forceu dataset check` names the file and the damage, `forceu train`
refuses the folder with `error:` (exit 2); neither raises a traceback."""

import json
import shutil

import pytest

from scenarios.cli import main as forceu
from scenarios.dataset import meta
from scenarios.dataset.check import check_dataset, check_dataset_meta
from scenarios.dataset.errors import DatasetError


def _truncate(path, keep=40):
    path.write_text(path.read_text()[:keep])


def _edit_json(path, change):
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


DAMAGE = {  # name -> (layout, change to the dataset root, the problem named)
    "manifest truncated": ("v3", lambda r: _truncate(r / "meta/forceu_manifest.json"),
                           "meta/forceu_manifest.json: not valid JSON"),
    "manifest a list": ("v3", lambda r: (r / "meta/forceu_manifest.json").write_text("[1, 2]"),
                        "meta/forceu_manifest.json: holds a JSON list, expected an object"),
    "features a list": ("v3", lambda r: _edit_json(r / "meta/info.json",
                                                   lambda d: d.update(features=list(d["features"]))),
                        "meta/info.json: features is a JSON list"),
    "stats entry a number": ("v3", lambda r: _edit_json(r / "meta/stats.json",
                                                        lambda d: d.update({"observation.state": 3})),
                             "'observation.state' statistics are a JSON int"),
    "stats scalar mean": ("v3", lambda r: _edit_json(r / "meta/stats.json",
                                                     lambda d: d["observation.state"].update(mean=1.0)),
                          "'observation.state' mean is a JSON float, expected a list"),
    "4-channel image": ("v3", lambda r: _edit_json(r / "meta/info.json", lambda d: d["features"][
        "observation.images.wrist"].update(shape=[96, 96, 4])), "channels 3 or 1"),
    "episodes.jsonl truncated": ("v2.1", lambda r: _truncate(r / "meta/episodes.jsonl",
                                                             len((r / "meta/episodes.jsonl").read_text()) - 30),
                                 "meta/episodes.jsonl: line "),
    "episodes_stats.jsonl truncated": ("v2.1", lambda r: _truncate(
        r / "meta/episodes_stats.jsonl", len((r / "meta/episodes_stats.jsonl").read_text()) - 30),
        "meta/episodes_stats.jsonl: line "),
}


@pytest.fixture
def damaged(request, v3_dataset, v21_dataset, tmp_path):
    layout, change, message = DAMAGE[request.param]
    root = tmp_path / "damaged"
    shutil.copytree((v3_dataset if layout == "v3" else v21_dataset)[0], root)
    change(root)
    return root, message


@pytest.mark.parametrize("damaged", list(DAMAGE), indirect=True)
def test_dataset_check_names_the_damaged_meta_file(damaged, capsys):
    root, message = damaged
    report = check_dataset(root)
    assert not report.ok and any(message in p for p in report.problems), report.problems
    assert forceu(["dataset", "check", str(root)]) == 1  # a report of problems, as for any damaged dataset
    captured = capsys.readouterr()
    assert message in captured.out and "Traceback" not in captured.err


@pytest.mark.parametrize("damaged", [k for k in DAMAGE if "manifest" not in k], indirect=True)
def test_train_refuses_damaged_meta_files_before_reading_them(damaged, tmp_path, capsys):
    root, message = damaged
    assert any(message in p for p in check_dataset_meta(root).problems)
    code = forceu(["train", "--config", "forceu-vla-tiny", "--data", str(root), "--steps", "1", "--out",
                   str(tmp_path / "run"), "--validate", "0", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "forceu train: error: --data" in err and message in err, err
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_an_intact_dataset_passes_the_meta_check(v3_dataset, v21_dataset):
    assert check_dataset_meta(v3_dataset[0]).ok and check_dataset_meta(v21_dataset[0]).ok


def test_meta_readers_name_the_file_and_line(tmp_path):
    path = tmp_path / "x.jsonl"
    path.write_bytes(b'{"a": 1}\n[2]\n')
    with pytest.raises(DatasetError, match=r"x.jsonl: line 2 holds a JSON list"):
        meta.read_jsonl(path)
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(DatasetError, match="not UTF-8"):
        meta.read_json(path)
    with pytest.raises(DatasetError, match="is a folder"):
        meta.read_json(tmp_path)
