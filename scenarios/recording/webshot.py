"""A screenshot of rerun's web viewer showing a recording, taken by headless Chromium over the DevTools protocol
(tests, and the picture in docs/report.md)::

    python -m scenarios.recording.webshot FILE.rrd OUT.png [--wait S | --settle S] [--in-contact]

Chromium's own ``--screenshot`` fires before the viewer's WebAssembly has loaded the recording (it waits on
virtual time, not on the viewer), so the page is opened over the DevTools protocol, left to load in real time,
and captured then. WebGL runs on SwiftShader (no GPU needed).
"""

from __future__ import annotations

import argparse
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from scenarios.recording.errors import RecordingError
from scenarios.recording.viewer import check_recordings, serve_web, stop, web_url

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
DEVTOOLS_PORT = 9333


def find_chromium() -> str | None:
    """The path of a Chromium (or Chrome) executable, or None."""
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


def _page_socket(port: int, timeout_s: float = 20.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=1.0) as reply:
                tabs = json.load(reply)
            return next(t["webSocketDebuggerUrl"] for t in tabs if t.get("type") == "page")
        except (OSError, StopIteration, ValueError):
            time.sleep(0.2)
    raise RecordingError(f"Chromium's DevTools did not answer on port {port} within {timeout_s:g} s")


def capture(url: str, out: str | Path, wait_s: float = 40.0, size: tuple[int, int] = (1400, 900),
            ready=None, timeout_s: float = 300.0, poll_s: float = 10.0, settle_s: float | None = None,
            then=None) -> Path:
    """Open ``url`` in headless Chromium and write a PNG screenshot to ``out``: after ``wait_s`` [s] of real time,
    or, with ``ready`` (a test of the PNG's bytes), at the first screenshot every ``poll_s`` that passes it (the
    last one after ``timeout_s``), and then ``settle_s`` [s] later (default ``poll_s``: the views finish drawing,
    the playback moves on), or with ``then`` at the first screenshot after that which passes it. SwiftShader compiles each of the viewer's shaders on the CPU: on a busy
    machine a recording takes minutes to appear.

    Raises:
        RecordingError: no Chromium installed, or DevTools not answering.
    """
    from websockets.sync.client import connect

    exe = find_chromium()
    if exe is None:
        raise RecordingError("no Chromium found (apt-get install -y chromium)")
    with tempfile.TemporaryDirectory() as profile:
        proc = subprocess.Popen([exe, "--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                                 "--enable-unsafe-swiftshader", f"--window-size={size[0]},{size[1]}",
                                 f"--remote-debugging-port={DEVTOOLS_PORT}", f"--user-data-dir={profile}",
                                 "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with connect(_page_socket(DEVTOOLS_PORT), max_size=None) as ws:
                call = _caller(ws)
                call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                     mobile=False)
                call("Page.navigate", url=url)
                start = time.monotonic()
                time.sleep(wait_s if ready is None else poll_s)
                data = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
                while ready is not None and not ready(data) and time.monotonic() - start < timeout_s:
                    time.sleep(poll_s)
                    data = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
                if ready is not None and ready(data):  # loaded: let the views finish drawing
                    time.sleep(poll_s if settle_s is None else settle_s)
                    data = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
                    deadline = time.monotonic() + timeout_s
                    while then is not None and not then(data) and time.monotonic() < deadline:
                        time.sleep(poll_s / 4)  # the playback loops: wait for a moment that passes ``then``
                        data = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return out


def _caller(ws):
    """``call(method, **params) -> result`` over a DevTools websocket (events in between are skipped)."""
    calls = iter(range(1, 1 << 30))

    def call(method: str, **params):
        n = next(calls)
        ws.send(json.dumps({"id": n, "method": method, "params": params}))
        while True:
            message = json.loads(ws.recv())
            if message.get("id") == n:
                return message.get("result", {})

    return call


def screenshot_recording(rrd: str | Path, out: str | Path, wait_s: float = 40.0, web_port: int = 9190,
                         file_port: int = 9191, ready=None, timeout_s: float = 300.0,
                         settle_s: float | None = None, when: str | None = None, then=None) -> Path:
    """Serve ``rrd`` with ``forceu view --web`` on localhost and screenshot it in headless Chromium (``capture``)."""
    files = check_recordings([rrd])
    server = serve_web(files, web_port, file_port)
    try:
        return capture(web_url(files, web_port, file_port, when), out, wait_s, ready=ready, timeout_s=timeout_s,
                       settle_s=settle_s, then=then)
    finally:
        stop(server)


def _grey(png: bytes):
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("L"))


def timeline_shown(png: bytes) -> bool:
    """Whether a screenshot shows the viewer with a recording's time line: the time panel's streams tree
    (bottom-left) lists entities, which the welcome screen and a page still loading have not got."""
    img = _grey(png)
    panel = img[int(0.87 * img.shape[0]):, :160]  # the STREAMS tree: dark text on the light panel
    return bool((panel < 120).mean() > 0.01)


def views_filled(png: bytes) -> bool:
    """Whether the default layout's 2D views show images (the B-mode fan's black surround top right, the side
    camera below it), so the recording's steps have been loaded, not just its static scene."""
    img = _grey(png)
    h, w = img.shape
    bmode = img[int(0.07 * h):int(0.31 * h), int(0.61 * w):int(0.99 * w)]
    side = img[int(0.38 * h):int(0.62 * h), int(0.81 * w):int(0.99 * w)]
    return bool((bmode < 30).mean() > 0.1 and (side > 240).mean() < 0.5 and timeline_shown(png))


def bmode_bright(png: bytes) -> bool:
    """Whether the B-mode view shows an image in contact (tissue echoes, not the black frame off the skin)."""
    img = _grey(png)
    h, w = img.shape
    view = img[int(0.07 * h):int(0.31 * h), int(0.61 * w):int(0.99 * w)]
    return bool(((view > 60) & (view < 235)).mean() > 0.15)  # grey echoes; not the view's white margin


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="screenshot rerun's web viewer showing a recording")
    parser.add_argument("rrd")
    parser.add_argument("out")
    parser.add_argument("--wait", type=float, default=None,
                        help="seconds the viewer is given to load (default: until its views show images, <= 300 s)")
    parser.add_argument("--settle", type=float, default=None,
                        help="seconds from the views showing to the screenshot (the playback runs meanwhile)")
    parser.add_argument("--in-contact", action="store_true",
                        help="then wait for a moment with the probe on the skin (the B-mode view shows tissue)")
    args = parser.parse_args(argv)
    ready = views_filled if args.wait is None else None
    print(screenshot_recording(args.rrd, args.out, args.wait or 0.0, ready=ready, settle_s=args.settle,
                               then=bmode_bright if args.in_contact else None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
