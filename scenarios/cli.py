"""The ``forceu`` command line: one entry point, one module per verb.

Each verb module defines ``configure(parser)`` and ``main(args) -> int`` and is imported only when its verb
runs, so ``forceu --help`` stays fast and never imports torch. A :class:`twin.errors.ForceuError` from a verb
is printed as ``forceu VERB: error: …`` with exit status 2, here and nowhere else.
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
    "dagger": ("scenarios.commands.dagger", "DAgger rounds: the learner scans, the privileged labeller labels"),
    "serve": ("scenarios.commands.serve", "serve a policy over the openpi websocket protocol"),
    "reproduce": ("scenarios.commands.reproduce", "from nothing to the paper's experiments in the twin, resumable"),
    "view": ("scenarios.commands.view", "open rerun recordings (.rrd) in the native viewer or the web viewer"),
    "atlas": ("scenarios.commands.atlas", "tabulate the success set: where each (subject, task) has an acceptable view"),
}


def build_parser(verb: str | None = None) -> tuple[argparse.ArgumentParser, object | None]:
    """Return the top-level parser and the module of ``verb`` (the only verb module imported)."""
    parser = argparse.ArgumentParser(prog="forceu", description="forceu-twin: a digital twin of a robotic "
                                     "ultrasound scanner for comparing force-controlled scanning policies.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    module = None
    for name, (module_name, help_text) in VERBS.items():
        verb_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == verb:
            module = importlib.import_module(module_name)
            module.configure(verb_parser)
    return parser, module


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``forceu`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = argv[0] if argv and argv[0] in VERBS else None
    parser, module = build_parser(verb)
    args = parser.parse_args(argv)
    if module is None:
        parser.print_help()
        return 0
    from twin.errors import ForceuError

    try:
        return int(module.main(args) or 0)
    except ForceuError as exc:  # the user's input; anything else is a bug and keeps its traceback
        print(f"forceu {verb}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`forceu ... | head`): stop quietly, as other CLI tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    raise SystemExit(main())
