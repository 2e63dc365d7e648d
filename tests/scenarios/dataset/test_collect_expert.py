"""The real thing: 3 expert episodes through the twin's runner, written, checked and read back.

Skipped until the episode runner (``scenarios.runner.episode``) and the expert policy exist.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

pytest.importorskip("scenarios.runner.episode")
pytest.importorskip("scenarios.policies.registry")

from scenarios.cli import main as forceu  # noqa: E402
from scenarios.dataset import check_dataset  # noqa: E402
from twin import spec  # noqa: E402
from twin.tasks import TASKS  # noqa: E402


@pytest.fixture(scope="module")
def expert_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("expert") / "ds"
    code = forceu(["collect", "--out", str(root), "--episodes", "3", "--workers", "1", "--no-progress",
                   "--max-attempts", "2", "--json"])
    assert code == 0
    return root


def test_three_expert_episodes_round_trip_with_info_json_dtypes_and_shapes(expert_dataset):
    root = expert_dataset
    info = json.loads((root / "meta/info.json").read_text())
    manifest = json.loads((root / "meta/forceu_manifest.json").read_text())["collection"]
    assert info["total_episodes"] == manifest["kept"] >= 1
    assert manifest["kept"] + len(manifest["missing"]) == 3
    data = pa.concat_tables([pq.read_table(p) for p in sorted((root / "data").rglob("*.parquet"))])
    assert data.num_rows == info["total_frames"] > 0
    for name, ft in info["features"].items():
        column = data.column(name)
        if ft["dtype"] == "image":
            h, w, c = ft["shape"]
            for value in column.to_pylist()[:: max(1, len(column) // 20)]:
                img = np.asarray(Image.open(io.BytesIO(value["bytes"])))
                assert img.dtype == np.uint8 and img.shape == (h, w, c), name
        elif ft["shape"] == [1]:
            assert column.type == {"float32": pa.float32(), "int64": pa.int64()}[ft["dtype"]], name
        else:
            assert column.type == pa.list_(pa.float32(), ft["shape"][0]), name
            values = np.stack(column.to_pylist())
            assert values.shape == (data.num_rows, ft["shape"][0]) and np.all(np.isfinite(values)), name
    stage = data.column("stage").to_numpy()
    assert set(np.unique(stage)) <= {0, 1} and stage[-1] == 1  # an expert success ends in skin contact
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    prompts = {t.instruction for t in TASKS.values()}
    for ep in episodes:
        assert ep["success"] is True and ep["body_type"] in spec.BODY_TYPES and ep["tasks"][0] in prompts
    assert check_dataset(root, decode="all").ok


def test_the_loader_reads_the_expert_dataset(expert_dataset):
    torch = pytest.importorskip("torch")
    from vla.lerobot_loader import LeRobotFrames

    ds = LeRobotFrames(expert_dataset, horizon=10)
    item = ds[len(ds) // 2]
    assert item["wrist_image"].dtype == torch.uint8 and item["ultrasound"].ndim == 2
    assert item["actions"].shape == (10, 6) and item["prompt"] in {t.instruction for t in TASKS.values()}
