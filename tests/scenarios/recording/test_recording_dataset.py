"""A dataset episode's recording matches its parquet rows: one row per frame on step = frame_index and
sim_time = timestamp, with the frame's force, stage and images; bad paths and episode numbers are named."""

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

pytest.importorskip("rerun")

from scenarios.cli import main as forceu  # noqa: E402
from scenarios.dataset.collect import CollectConfig, collect  # noqa: E402
from scenarios.dataset.errors import DatasetError  # noqa: E402
from scenarios.recording import stream  # noqa: E402
from scenarios.recording.dataset_view import record_dataset_episode  # noqa: E402
from scenarios.recording.errors import RecordingError  # noqa: E402
from scenarios.recording.readback import summarize, timeline_values  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "tiny"
    collect(CollectConfig(out=root, episodes=2, fmt="v3", source="synthetic:frames=12-20,fail_rate=0.0",
                          workers=1, progress=False))
    return root


def _rows(root, episode):
    table = pq.read_table(root / "data/chunk-000/file-000.parquet")
    table = table.filter(pc.equal(table.column("episode_index"), episode))
    return {name: table.column(name).to_pylist() for name in ("frame_index", "timestamp", "observation.force",
                                                             "stage")}


def test_the_recording_has_one_row_per_parquet_row_with_its_values(dataset, tmp_path):
    out = tmp_path / "ep1.rrd"
    done = record_dataset_episode(dataset, 1, out)
    rows = _rows(dataset, 1)
    n = len(rows["frame_index"])
    assert done["frames"] == n > 0
    entities = summarize(out)
    for entity in (*stream.STEP_ENTITIES, stream.FT_FORCE, stream.FT_TORQUE, stream.CHUNK):
        assert entities[entity].rows == n, entity
    steps, _ = timeline_values(out, stream.BMODE, "EncodedImage:blob", stream.STEP)
    assert steps.tolist() == rows["frame_index"]
    t, ft = timeline_values(out, stream.FT_FORCE, "Scalars:scalars", stream.SIM_TIME)
    assert np.allclose(t, rows["timestamp"], atol=1e-6)
    force = np.asarray(rows["observation.force"])
    assert np.allclose(np.asarray(ft), force[:, :3], atol=1e-6)
    _, torque = timeline_values(out, stream.FT_TORQUE, "Scalars:scalars", stream.STEP)
    assert np.allclose(np.asarray(torque), force[:, 3:], atol=1e-6)
    _, normal = timeline_values(out, stream.NORMAL_FORCE, "Scalars:scalars", stream.STEP)
    assert np.allclose(np.ravel(normal), -force[:, 2], atol=1e-6)
    _, stage = timeline_values(out, stream.STAGE, "Scalars:scalars", stream.STEP)
    assert np.ravel(stage).tolist() == rows["stage"]
    _, side = timeline_values(out, stream.SIDE, "EncodedImage:blob", stream.STEP)
    table = pq.read_table(dataset / "data/chunk-000/file-000.parquet")
    first = table.filter(pc.equal(table.column("episode_index"), 1)).column("observation.images.side")[0]
    assert bytes(side[0][0]) == first.as_py()["bytes"]  # the PNG of the first frame, as stored


def test_bad_episode_numbers_and_paths_are_named(dataset, tmp_path, capsys):
    with pytest.raises(RecordingError, match="no episode 7; valid episode indices: 0-1"):
        record_dataset_episode(dataset, 7, tmp_path / "x.rrd")
    with pytest.raises(DatasetError, match="is .* a dataset"):
        record_dataset_episode(tmp_path / "nothing", 0, tmp_path / "x.rrd")
    assert forceu(["dataset", "view", str(dataset), "--episode", "-1", "--no-open"]) == 2
    assert "valid episode indices: 0-1" in capsys.readouterr().err
    assert not (tmp_path / "x.rrd").exists()


def test_forceu_dataset_view_writes_the_recording(dataset, tmp_path, capsys):
    out = tmp_path / "view.rrd"
    assert forceu(["dataset", "view", str(dataset), "--episode", "0", "--out", str(out), "--no-open"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert summarize(out)[stream.PROBE].rows == len(_rows(dataset, 0)["frame_index"])
