"""``forceu view``: open rerun recordings (.rrd) in the native viewer, or serve the web viewer on localhost.

Examples::

    forceu view out/episode.rrd                        # the native viewer (needs a display)
    forceu view out/episode.rrd --web                  # prints http://127.0.0.1:9090/?url=... (Ctrl-C stops)
    forceu view out/q/rerun/*/quick-t2-s0.rrd          # one episode's arms together
    forceu view out/episode.rrd --summary [--json]     # entities and rows, read back with rerun's reader

Recordings come from ``forceu run --rerun FILE.rrd``, ``forceu compare --rerun N`` and ``forceu dataset view``.
"""

from __future__ import annotations

import argparse
import json

from scenarios.recording.viewer import FILE_PORT, WEB_PORT


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE.rrd", help="rerun recordings")
    parser.add_argument("--web", action="store_true", help="serve rerun's web viewer on localhost instead")
    parser.add_argument("--web-port", type=int, default=WEB_PORT, help=f"HTTP port of the web viewer ({WEB_PORT})")
    parser.add_argument("--file-port", type=int, default=FILE_PORT,
                        help=f"HTTP port that hands the recordings to the web viewer ({FILE_PORT})")
    parser.add_argument("--summary", action="store_true",
                        help="print each recording's entities and rows instead of opening a viewer")
    parser.add_argument("--json", action="store_true", help="with --summary: print JSON")


def _summary(files: list, as_json: bool) -> int:
    from scenarios.recording.readback import summarize
    from scenarios.recording.viewer import check_recordings

    out = {}
    for path in check_recordings(files):
        entities = summarize(path)
        out[str(path)] = {e: {"rows": s.rows, "static": s.static} for e, s in sorted(entities.items())}
    if as_json:
        print(json.dumps(out, indent=2))
        return 0
    for path, entities in out.items():
        print(f"{path}: {len(entities)} entities")
        for entity, s in entities.items():
            print(f"  {entity}: {s['rows']} rows" + (" + static" if s["static"] else ""))
    return 0


def main(args: argparse.Namespace) -> int:
    from scenarios.recording.viewer import open_viewer
    from twin.errors import UsageError

    for flag in ("web_port", "file_port"):
        if not 1 <= getattr(args, flag) <= 65535:
            raise UsageError(f"--{flag.replace('_', '-')} {getattr(args, flag)}: must be a port 1-65535")
    if args.summary:
        return _summary(args.files, args.json)
    return open_viewer(args.files, web=args.web, web_port=args.web_port, file_port=args.file_port)
