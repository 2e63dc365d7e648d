"""`forceu view`: clear errors for bad paths, the summary read back with rerun's reader, and the web viewer in
headless Chromium showing the recording (skipped where Chromium is not installed)."""

import io
import json

import numpy as np
import pytest

pytest.importorskip("rerun")

from scenarios.cli import main as forceu  # noqa: E402
from scenarios.recording import stream  # noqa: E402


@pytest.fixture(scope="module")
def small_rrd(tmp_path_factory):
    """A recording of a few steps through the real logging functions (no episode: fast)."""
    from twin.anatomy import make_subject
    from twin.kinematics import URDF_PATH
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.geometry import ImageGeometry

    path = tmp_path_factory.mktemp("view") / "small.rrd"
    rec = stream.open_recording(path, "small", "small")
    geometry = ImageGeometry(DEFAULT_PROBE, (64, 64))
    stream.log_static_scene(rec, make_subject(0), None, geometry, URDF_PATH)
    T = np.eye(4)
    for k in range(5):
        stream.set_time(rec, k, k / 15)
        T[:3, 3] = (0.1 + 0.01 * k, 0.0, 0.9)
        stream.log_probe(rec, T, np.full((64, 64), 40 * k, np.uint8), geometry, [T[:3, 3].copy()])
        stream.log_step_scalars(rec, 1.0 * k, 5.0, int(k > 2))
    rec.flush()
    rec.disconnect()
    return path


def test_missing_and_wrong_files_are_named(tmp_path, capsys):
    assert forceu(["view", str(tmp_path / "none.rrd")]) == 2
    assert "none.rrd: no such file; give .rrd recordings written by forceu run --rerun" in capsys.readouterr().err
    other = tmp_path / "notes.txt"
    other.write_text("x")
    assert forceu(["view", str(other), "--summary"]) == 2
    assert "not a rerun recording (expected a .rrd file)" in capsys.readouterr().err
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(b"not a recording")
    assert forceu(["view", str(broken), "--summary"]) == 2
    assert "cannot be read as a rerun recording" in capsys.readouterr().err
    assert forceu(["view", str(broken), "--web", "--web-port", "0"]) == 2
    assert "--web-port 0: must be a port 1-65535" in capsys.readouterr().err


def test_the_native_viewer_without_a_display_points_to_the_web_one(small_rrd, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert forceu(["view", str(small_rrd)]) == 2
    assert "use forceu view FILE.rrd --web" in capsys.readouterr().err


def test_the_summary_lists_entities_and_rows(small_rrd, capsys):
    assert forceu(["view", str(small_rrd), "--summary", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)[str(small_rrd)]
    assert summary[stream.PROBE]["rows"] == summary[stream.BMODE]["rows"] == 5
    assert summary[stream.SKIN] == {"rows": 0, "static": True}


def test_the_web_viewer_shows_the_recording_in_headless_chromium(small_rrd, tmp_path):
    from scenarios.recording.webshot import find_chromium, screenshot_recording, timeline_shown

    if find_chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium)")
    from PIL import Image

    def bmode_grey(png: bytes) -> float:
        # the B-mode view (top right) shows the last step's image, a flat grey of 160 in a dark sector; the
        # welcome screen or a recording still loading is near-white there
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
        view = img[60:280, 850:1380].reshape(-1, 3).astype(int)
        return float(np.all(np.abs(view - 160) <= 3, axis=1).mean())

    png = screenshot_recording(small_rrd, tmp_path / "web.png", web_port=9390, file_port=9391,
                               ready=lambda data: bmode_grey(data) > 0.05, timeout_s=300.0)
    data = png.read_bytes()
    assert np.asarray(Image.open(png)).shape[:2] == (900, 1400)
    assert bmode_grey(data) > 0.05, "no B-mode fan in the web viewer's B-mode view"
    assert timeline_shown(data)  # the time panel lists the recording's entities


def test_run_and_dataset_view_refuse_a_bad_recording_path_before_running(tmp_path, capsys):
    assert forceu(["run", "--policy", "hybrid", "--task", "2", "--subject", "3", "--rerun", str(tmp_path)]) == 2
    assert "give a file name ending in .rrd" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert forceu(["run", "--policy", "hybrid", "--task", "2", "--subject", "3",
                   "--rerun", str(blocker / "sub" / "e.rrd")]) == 2
    assert "is not a folder this user can write into" in capsys.readouterr().err
    assert forceu(["run", "--policy", "hybrid", "--task", "2", "3", "--subject", "3",
                   "--rerun", str(tmp_path / "e.rrd")]) == 2
    assert "--rerun records one episode" in capsys.readouterr().err
    assert forceu(["dataset", "view", str(tmp_path), "--episode", "0", "--out", str(tmp_path / "x.mp4")]) == 2
    assert "--out" in capsys.readouterr().err
