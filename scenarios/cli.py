"""The ``forceu`` command line: one entry point, one module per verb.

Each verb module defines ``configure(parser)`` and ``main(args) -> int`` and is imported only when its verb
runs, so ``forceu --help`` stays fast and never imports torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# verb -> (module, one-line help). Modules are imported lazily.
VERBS: dict[str, tuple[str, str]] = {
    "demo": ("scenarios.commands.demo", "run a short demonstration episode and save a side-camera picture"),
    "bench": ("scenarios.commands.bench", "time the twin's hot paths side by side (--json for machine output)"),
    "preview": ("scenarios.commands.preview", "write B-mode, label and camera PNGs for a task and subject"),
    "run": ("scenarios.commands.run", "run one episode of a policy on a task and subject"),
    "compare": ("scenarios.commands.compare", "run a scenario protocol for several policies and write a report"),
    "collect": ("scenarios.commands.collect", "collect expert demonstrations as a LeRobot dataset"),
    "dataset": ("scenarios.commands.dataset", "inspect and verify a collected dataset"),
    "train": ("scenarios.commands.train", "train a VLA preset on a dataset (or the synthetic generator)"),
    "serve": ("scenarios.commands.serve", "serve a policy over the openpi websocket protocol"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """Return the top-level parser and the imported verb modules (those that import cleanly)."""
    parser = argparse.ArgumentParser(prog="forceu", description="forceu-twin: a digital twin of a robotic "
                                     "ultrasound scanner for comparing force-controlled scanning policies.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    modules: dict[str, object] = {}
    for verb, (module_name, help_text) in VERBS.items():
        if verb not in sys.argv[1:2] and "--help" not in sys.argv[1:2] and "-h" not in sys.argv[1:2] \
                and len(sys.argv) > 1:
            sub.add_parser(verb, help=help_text)  # not the verb being run: no import needed
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith(module_name):
                continue  # verb not built yet
            raise
        verb_parser = sub.add_parser(verb, help=help_text, description=help_text)
        module.configure(verb_parser)
        modules[verb] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``forceu`` console script."""
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser, modules = build_parser()
    args = parser.parse_args(sys.argv[1:])
    if args.verb is None:
        parser.print_help()
        return 0
    if args.verb not in modules:
        parser.error(f"verb {args.verb!r} is not available in this installation")
    return int(modules[args.verb].main(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
