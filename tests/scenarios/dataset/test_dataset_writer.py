"""The writer: every feature's dtype and shape as info.json says, frames and stats equal the recorded ones."""

from __future__ import annotations

import io
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from scenarios.dataset import check_dataset
from scenarios.dataset.episode_file import encode_episode
from scenarios.dataset.errors import FrameError, PlanError
from scenarios.dataset.features import frame_features
from scenarios.dataset.sources import resolve_source
from scenarios.protocol.collection import PlanEntry, make_plan, parse_index_list
from twin import spec
from twin.tasks import TASKS


def _data_table(root):
    return pa.concat_tables([pq.read_table(p) for p in sorted((root / "data").rglob("*.parquet"))])


def _episodes(root):
    table = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    return table.select([c for c in table.column_names if not c.startswith("stats/")]).to_pylist()


def test_every_feature_has_the_dtype_and_shape_info_json_says(v3_dataset):
    root, summary = v3_dataset
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 15
    assert info["total_episodes"] == summary.kept == 5 and info["total_frames"] == summary.frames
    table = _data_table(root)
    assert table.num_rows == info["total_frames"]
    for name, ft in info["features"].items():
        column = table.column(name)
        if ft["dtype"] == "image":
            h, w, c = ft["shape"]
            for value in column.to_pylist():
                img = np.asarray(Image.open(io.BytesIO(value["bytes"])))
                assert img.dtype == np.uint8 and img.shape == (h, w, c) == (h, w, 3), name
        elif ft["shape"] == [1]:
            assert column.type == {"float32": pa.float32(), "int64": pa.int64()}[ft["dtype"]], name
        else:
            assert column.type == pa.list_(pa.float32(), ft["shape"][0]), name
            assert len(ft["names"]) == ft["shape"][0]
    assert info["features"]["observation.images.ultrasound"]["shape"] == [128, 128, 3]  # grey as RGB
    assert info["features"]["observation.state"]["names"][6:9] == ["probe_x", "probe_y", "probe_z"]


def test_frames_equal_what_the_source_recorded(v3_dataset, synthetic_name):
    root, _ = v3_dataset
    source = resolve_source(synthetic_name)
    table = _data_table(root)
    tasks = pq.read_table(root / "meta/tasks.parquet").column("task").to_pylist()
    for ep in _episodes(root):
        entry = PlanEntry(ep["subject"], ep["task_id"], ep["repetition"], ep["start_direction"], ep["lying_position"])
        frames = source(entry, ep["seed"]).frames
        rows = table.slice(ep["dataset_from_index"], ep["length"]).to_pylist()
        assert len(rows) == len(frames) == ep["length"]
        for k, (row, frame) in enumerate(zip(rows, frames)):
            assert row["frame_index"] == k and row["episode_index"] == ep["episode_index"]
            assert row["timestamp"] == pytest.approx(k / 15, abs=1e-6)
            np.testing.assert_array_equal(np.float32(row["observation.state"]), frame[spec.STATE])
            np.testing.assert_array_equal(np.float32(row["observation.force"]), frame[spec.FORCE])
            np.testing.assert_array_equal(np.float32(row["action"]), frame[spec.ACTION])
            assert row["stage"] == frame[spec.STAGE]
            assert tasks[row["task_index"]] == frame[spec.PROMPT] == ep["tasks"][0]
            us = np.asarray(Image.open(io.BytesIO(row["observation.images.ultrasound"]["bytes"])))
            for channel in range(3):  # lossless, three identical channels
                np.testing.assert_array_equal(us[..., channel], frame[spec.ULTRASOUND])
        assert ep["success"] is True and ep["body_type"] in spec.BODY_TYPES


def test_stats_json_equals_numpy_over_all_frames(v3_dataset):
    root, summary = v3_dataset
    stats = json.loads((root / "meta/stats.json").read_text())
    table = _data_table(root)
    state = np.stack(table.column("observation.state").to_pylist())
    np.testing.assert_allclose(stats["observation.state"]["mean"], state.mean(0), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(stats["observation.state"]["std"], state.std(0), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(stats["observation.state"]["q50"], np.quantile(state, 0.5, axis=0), atol=1e-6)
    assert stats["action"]["count"] == [summary.frames]
    side = np.stack([np.asarray(Image.open(io.BytesIO(v["bytes"])))
                     for v in table.column("observation.images.side").to_pylist()]) / 255.0
    mean = np.asarray(stats["observation.images.side"]["mean"])
    assert mean.shape == (3, 1, 1)
    np.testing.assert_allclose(mean.reshape(3), side.mean(axis=(0, 1, 2)), rtol=1e-9)
    us = np.asarray(stats["observation.images.ultrasound"]["std"])
    assert us.shape == (3, 1, 1) and us[0] == us[1] == us[2] > 0  # the grey image's three identical channels
    side_stats = stats["observation.images.side"]
    assert 0.0 <= side_stats["min"][0][0][0] <= side_stats["max"][0][0][0] <= 1


def test_only_successes_are_kept_and_discards_are_counted(v3_dataset, synthetic_name):
    root, summary = v3_dataset
    source = resolve_source(synthetic_name)
    expected_discards, kept_keys = 0, []
    for entry in make_plan(episodes=6):
        for attempt in range(3):
            if source(entry, entry.seed(0, attempt)).success:
                kept_keys.append(entry.key)
                break
            expected_discards += 1
    assert expected_discards == 4  # the fixture's seeds: one retried entry, one given up after 3 attempts
    assert summary.discarded == expected_discards
    assert summary.missing == [e.key for e in make_plan(episodes=6) if e.key not in kept_keys] == ["s00-t2-r00"]
    assert [f"s{e['subject']:02d}-t{e['task_id']}-r{e['repetition']:02d}" for e in _episodes(root)] == kept_keys
    manifest = json.loads((root / "meta/forceu_manifest.json").read_text())
    assert manifest["collection"]["discarded"] == expected_discards
    assert not (root / ".staging").exists()


def test_v21_layout_holds_the_same_episodes(v3_dataset, v21_dataset):
    root3, _ = v3_dataset
    root2, summary = v21_dataset
    info = json.loads((root2 / "meta/info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["total_chunks"] == 1 and info["total_videos"] == 0
    files = sorted((root2 / "data/chunk-000").glob("episode_*.parquet"))
    assert [f.name for f in files] == [f"episode_{i:06d}.parquet" for i in range(summary.kept)]
    episodes = [json.loads(line) for line in (root2 / "meta/episodes.jsonl").read_text().splitlines()]
    assert [e["seed"] for e in episodes] == [e["seed"] for e in _episodes(root3)]
    hf = json.loads(pq.read_schema(files[0]).metadata[b"huggingface"])  # v2.1 readers infer features from it
    assert hf["info"]["features"]["observation.images.wrist"] == {"_type": "Image"}
    v21_rows = pa.concat_tables([pq.read_table(f) for f in files]).drop_columns(["observation.images.wrist"])
    assert v21_rows.equals(_data_table(root3).drop_columns(["observation.images.wrist"]))
    assert check_dataset(root2, decode="all").ok


def test_tasks_parquet_reads_back_with_pandas_as_lerobot_does(v3_dataset):
    pd = pytest.importorskip("pandas")
    tasks = pd.read_parquet(v3_dataset[0] / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == list(range(len(tasks)))
    assert tasks.iloc[0].name == TASKS[1].instruction


def _frames(n=3):
    rng = np.random.default_rng(0)
    return [{spec.WRIST_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
             spec.SIDE_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
             spec.ULTRASOUND: rng.integers(0, 255, (128, 128), dtype=np.uint8),
             spec.STATE: np.zeros(12, np.float32), spec.FORCE: np.zeros(6, np.float32),
             spec.ACTION: np.zeros(6), spec.STAGE: 0, spec.PROMPT: "p", "timestamp": k / 15} for k in range(n)]


@pytest.mark.parametrize("damage, message", [
    (lambda f: f[1].pop(spec.FORCE), "lacks keys ['observation/force']"),
    (lambda f: f[2].__setitem__(spec.STATE, np.zeros(11)), "needs [12]"),
    (lambda f: f[0].__setitem__(spec.ULTRASOUND, np.zeros((128, 128), np.float32)), "must be uint8"),
    (lambda f: f[1].__setitem__(spec.ACTION, np.full(6, np.nan)), "frame 1 has non-finite"),
    (lambda f: f[1].__setitem__(spec.STAGE, 2), "stage"),
    (lambda f: f[2].__setitem__("timestamp", 0.5), "timestamps must step"),
])
def test_bad_frames_are_refused_with_the_key_named(damage, message):
    frames = _frames()
    damage(frames)
    with pytest.raises(FrameError, match=message.replace("[", r"\[").replace("]", r"\]")):
        encode_episode(frames, frame_features())


def test_float64_actions_are_stored_as_float32():
    encoded = encode_episode(_frames(), frame_features())
    assert encoded.table.schema.field("action").type == pa.list_(pa.float32(), 6) and encoded.length == 3


def test_plan_follows_the_paper_design():
    plan = make_plan()
    assert len(plan) == 450 and len({e.key for e in plan}) == 450
    for subject in range(10):
        for task in range(1, 6):
            reps = [e for e in plan if e.subject == subject and e.task == task]
            assert len(reps) == 9
            assert {e.start_direction for e in reps} == set(range(8))
            assert sorted(e.lying_position for e in reps) == sorted(["nominal", "higher", "lower"] * 3)
    assert [e.task for e in make_plan(episodes=3)] == [1, 2, 3]
    assert len({e.seed(0, a) for e in plan for a in range(3)}) == 1350
    assert parse_index_list("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(PlanError, match="out of range"):
        parse_index_list("0-6", tuple(range(1, 6)), what="task")
    with pytest.raises(PlanError, match="outside 1..450"):
        make_plan(episodes=451)


def test_v3_data_rolls_over_to_new_files_without_splitting_episodes(v3_dataset, tmp_path, collect_synthetic):
    root = tmp_path / "ds"
    collect_synthetic(root, episodes=6, data_file_mb=0.6)  # ~0.3-0.5 MB per synthetic episode
    files = sorted((root / "data").rglob("*.parquet"))
    assert len(files) >= 3 and files[1].name == "file-001.parquet"
    episodes = _episodes(root)
    for ep in episodes:  # each episode lies whole in the file its row names
        path = root / f"data/chunk-{ep['data/chunk_index']:03d}/file-{ep['data/file_index']:03d}.parquet"
        indices = pq.read_table(path, columns=["episode_index"]).column("episode_index").to_pylist()
        assert indices.count(ep["episode_index"]) == ep["length"]
    assert _data_table(root).equals(_data_table(v3_dataset[0]))
    assert check_dataset(root, decode="all").ok
