"""Opening recordings: the native rerun viewer, or rerun's web viewer served on localhost.

The native viewer is the rerun program that rerun-sdk installs (``python -m rerun FILE.rrd``). The web viewer is
rerun's bundled one (``rerun.serve_web_viewer``, HTTP on ``--web-port``, default 9090) opened on the recordings,
which a small HTTP server beside it hands over whole (``--file-port``, default 9091): the viewer downloads each
file and loads it at once. (Streaming a file through rerun's gRPC relay, ``rerun --web-viewer FILE.rrd``, left
the web viewer with only the static part of a recording after minutes on a loaded 2-core machine.)
"""

from __future__ import annotations

import functools
import http.server
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

from scenarios.recording.errors import RecordingError

WEB_PORT, FILE_PORT = 9090, 9091


def check_recordings(paths: list[str | Path]) -> list[Path]:
    """The paths as Paths, each an existing .rrd file.

    Raises:
        RecordingError: no path, a missing file or one that is not .rrd (named, with where recordings come from).
    """
    if not paths:
        raise RecordingError("no recording given; give .rrd files")
    out = []
    for p in map(Path, paths):
        if not p.is_file():
            raise RecordingError(f"{p}: no such file; give .rrd recordings written by forceu run --rerun FILE.rrd, "
                                 "forceu compare --rerun N (DIR/rerun/) or forceu dataset view")
        if p.suffix != ".rrd":
            raise RecordingError(f"{p}: not a rerun recording (expected a .rrd file)")
        out.append(p)
    return out


def web_url(files: list[Path], web_port: int = WEB_PORT, file_port: int = FILE_PORT, when: str | None = None) -> str:
    """The address that opens the served recordings in a browser (one ``url`` parameter per file); ``when``
    (``TIMELINE@VALUE``, e.g. ``step@40``) puts the time cursor there (rerun's ``#when=`` fragment)."""
    fragment = f"#when={when}" if when else ""
    query = "&".join("url=" + quote(f"http://127.0.0.1:{file_port}/{i}/{quote(p.name)}{fragment}", safe="")
                     for i, p in enumerate(files))
    return f"http://127.0.0.1:{web_port}/?{query}"


class _FileHandler(http.server.BaseHTTPRequestHandler):
    """Serves exactly the given files, as ``/<index>/<name>``, to any origin (the viewer's page is on another port)."""

    files: list[Path] = []

    def _file(self) -> Path | None:
        parts = self.path.lstrip("/").split("/", 1)
        try:
            return self.files[int(parts[0])]
        except (ValueError, IndexError):
            self.send_error(404)
            return None

    def _headers(self, size: int) -> None:
        self.send_response(200)
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(size))
        self.end_headers()

    def do_HEAD(self) -> None:  # noqa: N802 (http.server's names); the viewer asks for the size first
        path = self._file()
        if path is not None:
            self._headers(path.stat().st_size)

    def do_GET(self) -> None:  # noqa: N802
        path = self._file()
        if path is not None:
            data = path.read_bytes()
            self._headers(len(data))
            self.wfile.write(data)

    def do_OPTIONS(self) -> None:  # noqa: N802 (a CORS preflight)
        self.send_response(204)
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS")
        self.send_header("Access-Control-Allow-Headers", "*")
        self.end_headers()

    def log_message(self, *args) -> None:  # quiet
        pass


def serve_in_process(paths: list[str | Path], web_port: int = WEB_PORT, file_port: int = FILE_PORT) -> str:
    """Start the web viewer and the file server in this process (both stop with it); returns the address.

    Raises:
        RecordingError: bad paths, or a port already taken.
    """
    import rerun as rr

    files = check_recordings(list(paths))
    handler = type("Files", (_FileHandler,), {"files": [p.resolve() for p in files]})
    try:
        server = http.server.ThreadingHTTPServer(("127.0.0.1", file_port), handler)
        rr.serve_web_viewer(web_port=web_port, open_browser=False)
    except (OSError, RuntimeError) as exc:
        raise RecordingError(f"cannot serve on ports {web_port} and {file_port} ({exc}); choose others with "
                             "--web-port and --file-port") from None
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return web_url(files, web_port, file_port)


def serve_web(paths: list[str | Path], web_port: int = WEB_PORT, file_port: int = FILE_PORT,
              ready_timeout_s: float = 60.0) -> subprocess.Popen:
    """``forceu view --web`` in a child process (its own process group); returns it once the viewer's port answers.
    Stop it with :func:`stop`.

    Raises:
        RecordingError: bad paths, or a server that exits or does not answer within ``ready_timeout_s``.
    """
    import urllib.request

    files = check_recordings(list(paths))
    cmd = [sys.executable, "-m", "scenarios.cli", "view", *map(str, files), "--web", "--web-port", str(web_port),
           "--file-port", str(file_port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + ready_timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace")[-500:] if proc.stderr else ""
            raise RecordingError(f"forceu view --web exited ({proc.returncode}): {err.strip()}")
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=1.0).close()
            return proc
        except OSError:
            time.sleep(0.3)
    stop(proc)
    raise RecordingError(f"the web viewer did not answer on port {web_port} within {ready_timeout_s:g} s")


def stop(proc: subprocess.Popen) -> None:
    """Stop a process started with its own group (``serve_web``), and whatever it started."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=10)


def has_display() -> bool:
    """Whether a native window can open (on Linux: DISPLAY or WAYLAND_DISPLAY is set)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_viewer(paths: list[str | Path], web: bool = False, web_port: int = WEB_PORT,
                file_port: int = FILE_PORT) -> int:
    """Open the recordings and wait until the viewer (or, with ``web``, the server: Ctrl-C) ends; its exit status.

    Raises:
        RecordingError: bad paths or taken ports; no display for the native viewer (use ``web``).
    """
    files = check_recordings(list(paths))
    if web:
        url = serve_in_process(files, web_port, file_port)
        print(f"serving {len(files)} recording(s) with rerun's web viewer: open {url}\n(Ctrl-C stops)", flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            return 0
    if not has_display():
        raise RecordingError("no display for the native viewer (DISPLAY and WAYLAND_DISPLAY are unset); use "
                             "forceu view FILE.rrd --web and open the address it prints")
    return subprocess.call([sys.executable, "-m", "rerun", *map(str, files)])
