"""``forceu compare``: run a scenario protocol for several policies and write the comparison report.

Examples::

    forceu compare --out out/quick                                  # the main job: quick protocol, default policies
    forceu compare --protocol paper --workers 8 --out out/paper
    forceu compare --protocol paper --backend ray --address auto --out out/paper   # an existing Ray cluster
    forceu compare --policies hybrid admittance vla:checkpoints/forceu-vla --out out/q --resume
    forceu compare --protocol quick --set trials_per_body_type=1 --set 'tasks=[2]' --out out/tiny
    forceu compare --report-only --out out/quick                    # rebuild the report from the records

Default policies: every classical scanner (``hybrid``, ``admittance``) plus every VLA checkpoint found in a
``checkpoints/`` folder of the repository or of the current directory (a folder holding ``model.safetensors``
and a ``config.json`` of format ``forceu-vla``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Any

from twin.errors import ForceuError

CLASSICAL_SCANNERS = ("hybrid", "admittance")  # the expert knows the true plane: a reference, not a scanner
# the same scanners with perception from the image (learned segmentation, registration error; docs/control.md):
# in the default comparison when torch is installed, so the report shows what perfect perception is worth
REALISTIC_SCANNERS = ("hybrid?perception=learned", "admittance?perception=learned")
# a batchable arm's episodes run this many together per worker, one forward for all: 1, one at a time, so that a
# sweep's record is the episode `forceu run` gives bit for bit. 4 halves the policy's forward on the CPU and met
# issue 33's rule on the paper protocol, but bought x1.05 of CPU over whole VLA episodes of the quick protocol,
# side by side (docs/twin.md, "The main job's CPU"): opt-in
DEFAULT_LOCKSTEP = 1


def default_scanners() -> list[str]:
    """The classical arms of the default comparison: oracle perception, and realistic where torch is present."""
    import importlib.util

    return [*CLASSICAL_SCANNERS, *(REALISTIC_SCANNERS if importlib.util.find_spec("torch") else ())]
CHECKPOINT_WEIGHTS, CHECKPOINT_CONFIG, CHECKPOINT_FORMAT = "model.safetensors", "config.json", "forceu-vla"


class CompareError(ForceuError, ValueError):
    """A command-line value that cannot be used; the message names it and the valid choices."""


def configure(parser: argparse.ArgumentParser) -> None:
    from scenarios.sweep.engine import CONTROLLERS, DEFAULT_EPISODE_FN
    from scenarios.sweep.pool import BACKENDS

    parser.epilog = "Writes DIR/report.md, report.html, metrics.json, the PNGs and one record per episode."
    parser.add_argument("--protocol", default="quick", metavar="NAME|FILE",
                        help="scenario: quick (default), paper, robustness, faults, population (45 held-out subjects), "
                             "or a scenario JSON file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="overrides",
                        help="replace a protocol field (JSON value), e.g. --set trials_per_body_type=1 "
                             "--set 'tasks=[2,3]'; repeatable")
    parser.add_argument("--policies", nargs="+", metavar="POLICY",
                        help="policy names (hybrid, admittance, expert, vla:PATH, module:Class, ws://host:port); "
                             "default: the classical scanners and every shipped VLA checkpoint")
    parser.add_argument("--controller", choices=CONTROLLERS,
                        help="run every policy on this low-level controller (default: hybrid and admittance on "
                             "their own, the others on position control)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="episodes in parallel (default: the number of CPUs)")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local process pool (default) or ray")
    parser.add_argument("--lockstep", metavar="N", default=str(DEFAULT_LOCKSTEP),
                        help="run N episodes of a VLA (or batch-capable plug-in) arm together in each worker, one "
                             f"policy forward for all N (default {DEFAULT_LOCKSTEP}: one at a time; 4 is the size that pays "
                             "on the CPU); their records match one-at-a-time runs to float tolerance, not bit for bit, "
                             "and the success rates by issue 33's rule (docs/twin.md, 'The main job's CPU')")
    parser.add_argument("--address", help="Ray address of an existing cluster (e.g. auto, ray://head:10001); "
                                           "without it --backend ray starts a local Ray with --workers CPUs")
    parser.add_argument("--out", metavar="DIR", help="output directory (required unless --dry-run)")
    parser.add_argument("--resume", action="store_true",
                        help="continue a sweep in DIR (recorded episodes are kept, the others run)")
    parser.add_argument("--report-only", action="store_true", help="only rebuild the report from DIR's records")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the protocol's episodes and policies, run nothing")
    parser.add_argument("--force-task", type=int, metavar="T", help="task of the force-profile figure (default 2)")
    parser.add_argument("--reference", metavar="POLICY",
                        help="the paired comparisons' reference arm, as named in --policies or by its report label "
                             "(default: the first forceu-vla arm, else the first arm)")
    parser.add_argument("--videos", type=int, default=0, metavar="N",
                        help="record MP4s (side camera, B-mode, force) of N episodes per policy, starting with the "
                        "force figure's; the report embeds them (default 0)")
    parser.add_argument("--rerun", type=int, default=0, metavar="N",
                        help="record rerun recordings (.rrd) of the N episodes where the arms disagree most, for "
                             "every arm, in DIR/rerun/<arm>/ (forceu view opens them; default 0)")
    parser.add_argument("--checkpoints", action="append", metavar="DIR",
                        help="folder searched for VLA checkpoints for the default policies (repeatable)")
    parser.add_argument("--episode-fn", default=DEFAULT_EPISODE_FN, metavar="MODULE:FUNCTION",
                        help="episode function (default: the twin's runner; "
                             "scenarios.sweep.synthetic:synthetic_episode gives invented records, no physics)")
    parser.add_argument("--episode-option", action="append", default=[], metavar="KEY=VALUE",
                        help="option passed to the episode function (JSON value); repeatable")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print a JSON summary instead of text")


def _parse_pairs(pairs: list[str], what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise CompareError(f"{what} {pair!r} must read KEY=VALUE")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def discover_checkpoints(folders: list[str | Path] | None = None) -> list[str]:
    """``vla:PATH`` names of the VLA checkpoints under ``folders`` (default: ``checkpoints/`` of the repository
    and of the current directory), sorted; reads only ``config.json`` (no torch).

    A checkpoint folder holds ``model.safetensors`` and a ``config.json`` of format ``forceu-vla``. The step
    folders of a training run (``RUN/checkpoints/<step>/``) count once, as ``vla:RUN`` (its latest step). Only
    the folders' direct children are looked at (a checkpoint or a run each), so a sub-folder of more checkpoints
    (the shipped ``checkpoints/presets/``, the ablation presets) joins only when named with ``--checkpoints``.
    """
    if folders is None:
        repo = Path(__file__).resolve().parents[2]
        folders = [repo / "checkpoints", Path.cwd() / "checkpoints"]
    found: set[Path] = set()
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            continue
        candidates = [*folder.glob(CHECKPOINT_WEIGHTS), *folder.glob(f"*/{CHECKPOINT_WEIGHTS}"),
                      *folder.glob(f"*/checkpoints/*/{CHECKPOINT_WEIGHTS}")]
        for weights in sorted(candidates):
            directory = weights.parent.resolve()
            try:
                config = json.loads((directory / CHECKPOINT_CONFIG).read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if not isinstance(config, dict) or config.get("format") != CHECKPOINT_FORMAT:
                continue
            if directory.name.isdigit() and directory.parent.name == "checkpoints":
                directory = directory.parent.parent  # a training run: vla:RUN loads its latest step
            found.add(directory)
    names = []
    for directory in sorted(found):
        try:
            shown = directory.relative_to(Path.cwd())
        except ValueError:
            shown = directory
        names.append(f"vla:{shown}")
    return names


def resolve_arms(policies: list[str] | None, controller: str | None, checkpoint_dirs=None) -> list:
    """The (policy, controller) arms of a comparison, without duplicates, in the given order."""
    from scenarios.sweep.engine import Arm, natural_controller

    names = list(policies) if policies else [*default_scanners(), *discover_checkpoints(checkpoint_dirs)]
    arms: list = []
    for name in names:
        arm = Arm(name, controller or natural_controller(name))
        if arm not in arms:
            arms.append(arm)
    return arms


RAY_CONNECT_TIMEOUT_S = 5.0  # an address that accepts no TCP connection in this time is reported unreachable


def check_ray_address(address: str | None, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse a Ray ``--address`` (``host:port`` or ``ray://host:port``) that accepts no TCP connection within
    ``timeout_s``, instead of letting Ray retry for minutes; ``auto``, ``local`` and None are left to Ray."""
    import socket
    from urllib.parse import urlsplit

    if address is None or address in ("auto", "local"):
        return
    parts = urlsplit(address if "://" in address else f"ray://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise CompareError(f"--address {address!r} must read auto, HOST:PORT (the head's GCS, e.g. head:6379) or "
                           "ray://HOST:PORT (Ray Client, e.g. ray://head:10001)")
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise CompareError(f"cannot reach Ray at --address {address!r} ({host}:{port}: "
                           f"{exc.strerror or type(exc).__name__}, {timeout_s:g} s timeout); is the cluster up "
                           "(`ray status` on its head)?") from None


def check_inputs(args: argparse.Namespace, scenario) -> None:
    """Refuse what can be refused before any episode runs: an unusable --out, missing --checkpoints folders, a
    policy name that does not resolve (typos), a set-point in a policy name that contradicts the protocol's, an
    unreachable Ray --address."""
    from scenarios.commands.checks import check_output_dir
    from scenarios.policies.registry import check_policy_name, episode_setpoint, make_policy, resolve
    from twin.spec import close_policy

    for folder in args.checkpoints or ():
        if not Path(folder).is_dir():
            raise CompareError(f"--checkpoints {folder!r} is not a folder; give folders holding VLA checkpoints "
                               "(each with model.safetensors and config.json)")
    for name in args.policies or ():
        resolved = resolve(name)
        check_policy_name(resolved)
        kwargs, _ = episode_setpoint(resolved, scenario.force_setpoint_n)
        if resolved.form == "builtin":  # cheap to build (milliseconds): their arguments' values are checked
            close_policy(make_policy(resolved, **kwargs))
    check_ray_address(args.address)
    from scenarios.commands.checks import check_int

    check_int("--videos", args.videos, 0, what="episodes per policy to record")
    if args.force_task is not None and args.force_task not in scenario.tasks:  # else only the report would fail
        raise CompareError(f"--force-task {args.force_task} is not a task of protocol {scenario.name!r}; "
                           f"valid: {list(scenario.tasks)}")
    if not args.dry_run:  # last: it makes the folder, which a refused value above must not leave behind
        check_output_dir("--out", args.out)


def _print_atlas_check(scenario) -> None:
    """Say on stderr which of the protocol's pairs no policy can solve (forceu atlas), once the sweep has run, so that
    a refused input's error stays the first line a user reads."""
    from scenarios.protocol.atlas import ATLAS_TABLE, check_protocol

    if ATLAS_TABLE.exists():
        print(check_protocol(scenario).describe(scenario.name), file=sys.stderr)


def _check_reference(reference: str | None, arms) -> None:
    """Refuse a ``--reference`` that is none of the arms before any episode runs."""
    from scenarios.report.paper_sections import reference_arm
    from scenarios.sweep.engine import arm_labels
    from twin.errors import ForceuError

    if reference is None:
        return
    try:
        reference_arm(arm_labels(arms), {}, reference, [a.policy for a in arms])
    except ForceuError as exc:
        raise CompareError(str(exc)) from None


def _check_runner(episode_fn: str) -> None:
    from scenarios.sweep.engine import DEFAULT_EPISODE_FN

    if episode_fn == DEFAULT_EPISODE_FN and importlib.util.find_spec("scenarios.runner.episode") is None:
        raise CompareError("the twin's episode runner (scenarios.runner.episode) is not part of this installation; "
                           "try the report with --episode-fn scenarios.sweep.synthetic:synthetic_episode")


def _with_videos(args: argparse.Namespace, scenario, arms, files):
    """Record the chosen episodes' videos (re-run from their jobs) and rewrite the report with them."""
    from scenarios.report.document import write_report
    from scenarios.sweep.store import SweepStore
    from scenarios.sweep.videos import choose_episodes, record_videos

    records = SweepStore(args.out).load_records([a.slug for a in arms])
    ids = choose_episodes(records, [a.slug for a in arms], files.data.get("force_example_episode"), args.videos)
    print(f"recording {len(ids) * len(arms)} episode videos ...", file=sys.stderr)
    record_videos(args.out, scenario, arms, ids, workers=args.workers)
    return write_report(args.out, arms, args.force_task, args.reference)


def _report_only(args: argparse.Namespace) -> int:
    """``--report-only``: rebuild the report of DIR from its records."""
    from scenarios.report.document import write_report
    from scenarios.sweep.store import SweepError, SweepStore

    if not Path(args.out).is_dir():
        raise SweepError(f"--out {args.out!r} is not a folder; --report-only rebuilds the report of a sweep "
                         "folder written by forceu compare --out")
    manifest = SweepStore(args.out).read_manifest()
    if manifest is None:
        raise SweepError(f"{args.out} holds no sweep (no sweep.json) to report on")
    arms = resolve_arms(args.policies, args.controller) if args.policies else None
    files = write_report(args.out, arms, args.force_task, args.reference)
    print(f"report: {files.markdown}, {files.html}, {files.metrics}")
    return 0


def _print_plan(args: argparse.Namespace, scenario, arms) -> None:
    """``--dry-run``: the episodes each policy would run (JSON with ``--json``)."""
    from scenarios.sweep.engine import arm_labels

    plans = scenario.expand()
    out = {"protocol": scenario.name, "episodes_per_policy": len(plans),
           "policies": [a.to_dict() for a in arms], "episodes": [p.to_dict() for p in plans]}
    print(json.dumps(out, indent=2) if args.json else
          f"protocol {scenario.name}: {len(plans)} episodes per policy x {len(arms)} policies "
          f"({', '.join(arm_labels(arms))})\n" + "\n".join(
              f"  {p.episode_id}: subject {p.subject} ({p.body_type}), start {p.start_direction}, "
              f"{p.condition}, seed {p.seed}" for p in plans))


def main(args: argparse.Namespace) -> int:
    from scenarios.protocol import resolve_scenario
    from scenarios.report.document import write_report
    from scenarios.sweep.engine import run_sweep

    if not args.out and not args.dry_run:
        raise CompareError("--out DIR is required (the directory of the records and the report)")
    if args.report_only:
        return _report_only(args)
    if args.workers < 1:
        raise CompareError(f"--workers must be at least 1, got {args.workers}")
    from scenarios.runner.lockstep import check_lockstep

    lockstep = check_lockstep(args.lockstep)  # LockstepError: names the value and 1..64
    if args.rerun < 0:
        raise CompareError(f"--rerun must be a number of episodes >= 0, got {args.rerun}")
    if args.address and args.backend != "ray":
        raise CompareError("--address needs --backend ray")
    scenario = resolve_scenario(args.protocol, **_parse_pairs(args.overrides, "--set"))
    check_inputs(args, scenario)
    arms = resolve_arms(args.policies, args.controller, args.checkpoints)
    _check_reference(args.reference, arms)
    options = _parse_pairs(args.episode_option, "--episode-option")
    if args.dry_run:
        _print_plan(args, scenario, arms)
        return 0
    _check_runner(args.episode_fn)
    summary = run_sweep(args.out, scenario, arms, episode_fn=args.episode_fn, episode_options=options,
                        workers=args.workers, backend=args.backend, address=args.address, resume=args.resume,
                        progress=not args.no_progress and not args.json, argv=sys.argv[1:], lockstep=lockstep)
    _print_atlas_check(scenario)
    files = write_report(args.out, arms, args.force_task, args.reference)
    if args.videos > 0 and not summary.interrupted:
        files = _with_videos(args, scenario, arms, files)
    if args.rerun > 0 and not summary.interrupted:
        from scenarios.recording.sweep import RERUN_DIR, record_sweep_episodes

        done = record_sweep_episodes(args.out, scenario, arms, args.rerun, workers=args.workers)
        print(f"wrote {len(done)} recordings in {Path(args.out) / RERUN_DIR}/<arm>/<episode>.rrd; open one episode's "
              f"arms with forceu view {Path(args.out) / RERUN_DIR}/*/<episode>.rrd", file=sys.stderr)
    metrics = files.data
    if args.json:
        print(json.dumps({"out": str(args.out), "complete": metrics["complete"],
                          "recorded_episodes": metrics["recorded_episodes"], "ran": len(summary.ran),
                          "errors": len(summary.errors), "interrupted": summary.interrupted,
                          "wall_s": round(summary.wall_s, 2),
                          "success_rate": {a: s["success_rate"] for a, s in metrics["metrics"]["overall"].items()},
                          "report": str(files.html)}, indent=2))
    else:
        print(f"{len(summary.ran)} episodes run in {summary.wall_s:.0f} s, {summary.already_done} already recorded"
              + (f", {len(summary.errors)} raised (see the report)" if summary.errors else ""))
        for arm, stats in metrics["metrics"]["overall"].items():
            rate = "—" if stats["success_rate"] is None else f"{100 * stats['success_rate']:.1f}%"
            print(f"  {arm}: success {rate} ({stats['successes']}/{stats['n']})")
        print(f"report: {files.html} (and report.md, metrics.json)")
    if summary.interrupted:
        print(f"interrupted: rerun with --resume --out {args.out} to finish", file=sys.stderr)
        return 130
    return 1 if summary.errors else 0
