"""A screenshot of rerun's web viewer showing a recording, taken by headless Chromium over the DevTools protocol
(tests, and the picture in docs/report.md)::

    python -m scenarios.recording.webshot FILE.rrd OUT.png [--wait 40]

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


def capture(url: str, out: str | Path, wait_s: float = 40.0, size: tuple[int, int] = (1400, 900)) -> Path:
    """Open ``url`` in headless Chromium, wait ``wait_s`` [s] of real time, write a PNG screenshot to ``out``.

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
                calls = iter(range(1, 1 << 30))

                def call(method: str, **params):
                    n = next(calls)
                    ws.send(json.dumps({"id": n, "method": method, "params": params}))
                    while True:
                        message = json.loads(ws.recv())
                        if message.get("id") == n:
                            return message.get("result", {})

                call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                     mobile=False)
                call("Page.navigate", url=url)
                time.sleep(wait_s)
                data = call("Page.captureScreenshot", format="png")["data"]
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(base64.b64decode(data))
    return out


def screenshot_recording(rrd: str | Path, out: str | Path, wait_s: float = 40.0, web_port: int = 9190,
                         file_port: int = 9191) -> Path:
    """Serve ``rrd`` with ``forceu view --web`` on localhost and screenshot it in headless Chromium."""
    files = check_recordings([rrd])
    server = serve_web(files, web_port, file_port)
    try:
        return capture(web_url(files, web_port, file_port), out, wait_s)
    finally:
        stop(server)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="screenshot rerun's web viewer showing a recording")
    parser.add_argument("rrd")
    parser.add_argument("out")
    parser.add_argument("--wait", type=float, default=40.0, help="seconds the viewer is given to load")
    args = parser.parse_args(argv)
    print(screenshot_recording(args.rrd, args.out, args.wait))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
