"""``forceu dataset``: verify (``check``), summarise (``info``) or view in rerun (``view``) a collected dataset.

Examples::

    forceu dataset check data/forceu-vla-data            # layout, counts, SHA-256, first/last images
    forceu dataset check data/forceu-vla-data --decode all
    forceu dataset info data/forceu-vla-data --json
    forceu dataset view data/forceu-vla-data --episode 3 [--web]   # episode 3 as a rerun recording
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="verify layout, counts, checksums and contents; exit 1 on problems")
    check.add_argument("root", type=Path, help="dataset directory")
    check.add_argument("--decode", choices=["none", "ends", "all"], default="ends",
                       help="images to decode: none, first/last of each episode (default), all")
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    info = sub.add_parser("info", help="counts by task, subject, body type, lying position, direction; size")
    info.add_argument("root", type=Path, help="dataset directory")
    info.add_argument("--json", action="store_true", help="print as JSON")
    view = sub.add_parser("view", help="one episode as a rerun recording (.rrd), opened in the viewer")
    view.add_argument("root", type=Path, help="dataset directory")
    view.add_argument("--episode", type=int, required=True, metavar="K", help="episode index")
    view.add_argument("--out", type=Path, default=None, metavar="FILE.rrd",
                      help="the recording (default: <dataset>-episode<K>.rrd in the current folder)")
    view.add_argument("--web", action="store_true", help="serve rerun's web viewer on localhost")
    view.add_argument("--no-open", action="store_true", help="only write the recording")


def _view(args: argparse.Namespace) -> int:
    """``forceu dataset view``: write the episode's recording, then open it (native viewer, or the web one)."""
    from scenarios.recording.dataset_view import record_dataset_episode
    from scenarios.recording.viewer import has_display, open_viewer

    from scenarios.recording.errors import check_rrd_path

    out = args.out or Path(f"{args.root.resolve().name}-episode{args.episode}.rrd")
    check_rrd_path(out, "--out")
    done = record_dataset_episode(args.root, args.episode, out)
    print(f"wrote {out} ({done['frames']} frames of episode {args.episode}: subject {done['subject']}, "
          f"{done['task']})", flush=True)
    if args.no_open:
        return 0
    if not args.web and not has_display():
        print(f"no display for the native viewer: forceu view {out} --web serves it to a browser")
        return 0
    return open_viewer([out], web=args.web)


def main(args: argparse.Namespace) -> int:
    if args.action == "view":
        return _view(args)
    if args.action == "check":
        from scenarios.dataset.check import check_dataset

        report = check_dataset(args.root, decode=args.decode)
        if args.json:
            print(json.dumps(report.as_dict(), indent=2))
        else:
            print(f"{report.root}: {report.format or 'unknown format'}, {report.episodes} episodes, "
                  f"{report.frames} frames, {report.files_hashed} files hashed, {report.images_decoded} images "
                  "decoded")
            print("ok" if report.ok else f"{len(report.problems)} problems:\n  " + "\n  ".join(report.problems))
        return 0 if report.ok else 1
    from scenarios.dataset.describe import describe

    summary = describe(args.root)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    fpe = summary["frames_per_episode"]
    print(f"{summary['root']}: {summary['format']} at {summary['fps']} Hz, {summary['episodes']} episodes, "
          f"{summary['frames']} frames ({fpe['min']}-{fpe['max']}, mean {fpe['mean']:.1f} per episode), "
          f"{summary['tasks']} tasks, {summary['bytes'] / 2**20:.1f} MiB")
    for key in ("by_task", "by_subject", "by_body_type", "by_lying_position", "by_start_direction"):
        print(f"  {key[3:]:>15}: " + ", ".join(f"{k} {v}" for k, v in summary[key].items()))
    if summary["discarded"] is not None:
        print(f"  discarded attempts: {summary['discarded']}; missing entries: {summary['missing'] or 'none'}")
    return 0
