"""``forceu preview`` writes the PNGs a person looks at, and ``time_render`` reports for ``forceu bench``."""

import json

import numpy as np
from PIL import Image

from scenarios.commands import preview
from twin.views.bench import time_render


def test_preview_writes_the_images(tmp_path):
    summary = preview.make_preview(4, 2, tmp_path, cameras=True, camera_size=(60, 80))
    for name in ("bmode_standard", "bmode_lifted", "bmode_off_plane", "labels", "bmode_raw", "wrist", "side"):
        assert (tmp_path / f"{name}.png").is_file(), name
    lifted = np.asarray(Image.open(tmp_path / "bmode_lifted.png"))
    standard = np.asarray(Image.open(tmp_path / "bmode_standard.png"))
    assert lifted.max() == 0 and standard.mean() > 20.0
    assert np.asarray(Image.open(tmp_path / "wrist.png")).shape == (60, 80, 3)
    saved = json.loads((tmp_path / "preview.json").read_text())
    assert saved["standard"]["ok"] and not saved["off_plane"]["ok"] and saved["lifted"]["coupled_frac"] == 0.0


def test_preview_cli_rejects_unknown_task(tmp_path, capsys):
    from scenarios.cli import main

    assert main(["preview", "--task", "9", "--subject", "0", "--out", str(tmp_path), "--no-cameras"]) == 2
    assert "Valid: 1, 2, 3, 4, 5" in capsys.readouterr().err


def test_time_render_reports_median_milliseconds():
    figures = time_render(n=10)
    assert figures["n"] == 10 and figures["size"] == [128, 128]
    assert 0.0 < figures["black_median_ms"] < figures["median_ms"]
    assert figures["labels_cpu_median_ms"] > 0.0 and figures["cpu_median_ms"] > 0.0  # the label pass alone, too
