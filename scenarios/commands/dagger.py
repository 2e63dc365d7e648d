"""``forceu dagger``: DAgger rounds with the twin's privileged labeller (Ross et al., AISTATS 2011).

Each round: the current learner (a VLA run's best, else latest, checkpoint) scans training subjects 0-9 on the
controller its checkpoint names; the Markov labeller (``controllers.scanners.labeller``) labels every state it
visits (privileged keys go to the labeller, never to the network); the frames are written as a LeRobot dataset
``OUT/round-K`` whose episodes carry ``source = dagger-K``; the learner is then trained on the demonstrations plus
every round so far, starting from its weights, with the same recipe (``forceu train --encoders``), and scored in
closed loop on validation subjects 10-19. Everything is resumable after a kill at any point: collection resumes
from its staging files, training from its checkpoints, and ``OUT/dagger.json`` records the finished rounds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from controllers.scanners.labeller import HOLD_RULES, TARGETS

STATE_FILE = "dagger.json"
ROUND_SEED_STRIDE = 7_000_001  # each round's episodes get their own seeds, away from the demonstrations'


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    from scenarios.dataset.validation import LAYOUTS

    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.add_argument("--run", required=True, metavar="DIR", help="the learner's training run (round 0)")
    parser.add_argument("--data", required=True, nargs="+", metavar="DIR", help="the expert demonstrations")
    parser.add_argument("--encoders", required=True, metavar="DIR", help="the recipe's frozen encoders")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the rounds' datasets and runs")
    parser.add_argument("--rounds", type=int, default=2, help="DAgger rounds")
    parser.add_argument("--episodes", type=int, default=60, help="learner episodes per round (the first N of the "
                        "plan over --subjects and --tasks)")
    parser.add_argument("--subjects", default="0-9",
                        help="training subjects of the learner episodes, e.g. 0-9 or 0-9,20-99; never the validation "
                        "subjects 10-19 nor a held-out protocol's")
    parser.add_argument("--tasks", metavar="TASKS", default=None, type=_tasks,
                        help="task ids of the learner episodes, e.g. 1,5 for the weak ones (default all five)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps per round")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--validate", type=int, default=10, help="validation episodes per checkpoint")
    parser.add_argument("--workers", type=int, default=2, help="collection worker processes")
    parser.add_argument("--max-duration", type=float, default=20.0, help="time limit of a learner episode [s]")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads for training")
    parser.add_argument("--hold", choices=HOLD_RULES, default="view",
                        help="the labeller's hold rule (as forceu collect --hold): view or breath")
    parser.add_argument("--target", choices=TARGETS, default="standard",
                        help="the labeller's slide target (as forceu collect --target): standard or nearest")
    parser.add_argument("--us-history", action="store_true",
                        help="the retrained models also see the previous chunk request's B-mode frame (forceu train "
                             "--us-history; a learner without it is the first round's starting weights)")
    parser.add_argument("--us-history-gap", type=int, default=None, metavar="STEPS",
                        help="with --us-history: how many policy steps old the history frame is (forceu train "
                             "--us-history-gap; default the learner's, else replan_steps)")
    parser.add_argument("--validate-layout", default="crossed", choices=LAYOUTS,
                        help="the validation episodes of the retrained models (forceu train --validate-layout)")
    parser.add_argument("--no-progress", action="store_true")


def _round_source(args: argparse.Namespace, learner: Path, k: int) -> str:
    """The collection source of round ``k``: the learner acts, the labeller (its hold rule and target) labels."""
    from scenarios.dataset.sources import labeller_options

    options = labeller_options(args.hold, args.target)
    return f"dagger:{learner}?round={k}" + ("&" + options if options else "")


def _learner(run: Path) -> Path:
    if (run / "best").is_dir():
        return run / "best"
    from vla.checkpoint import resolve_checkpoint

    return resolve_checkpoint(run)


def main(args: argparse.Namespace) -> int:
    """Run the rounds; returns the exit status."""
    from scenarios.commands import train as train_verb
    from scenarios.dataset.collect import CollectConfig, collect

    subjects = _subjects(args.subjects)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / STATE_FILE
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"rounds": []}
    run = Path(args.run) if not state["rounds"] else Path(state["rounds"][-1]["run"])
    for k in range(len(state["rounds"]) + 1, args.rounds + 1):
        learner = _learner(run)
        print(f"dagger round {k}/{args.rounds}: learner {learner}", file=sys.stderr)
        round_data = out / f"round-{k}"
        summary = collect(CollectConfig(out=round_data, source=_round_source(args, learner, k),
                                        episodes=args.episodes, workers=args.workers, max_attempts=1,
                                        subjects=subjects,
                                        **({"tasks": args.tasks} if args.tasks else {}),
                                        base_seed=k * ROUND_SEED_STRIDE, max_duration_s=args.max_duration,
                                        progress=not args.no_progress))
        rounds = [str(out / f"round-{j}") for j in range(1, k + 1)]
        next_run = out / f"train-{k}"
        parser = argparse.ArgumentParser()
        train_verb.configure(parser)
        from vla.checkpoint import list_checkpoints, load_config

        argv = ["--out", str(next_run), "--data", *args.data, *rounds, "--encoders", args.encoders,
                "--steps", str(args.steps), "--batch-size", str(args.batch_size), "--lr", str(args.lr),
                "--warmup-steps", "100", "--save-every", str(max(args.steps // 3, 1)),
                "--validate", str(args.validate), "--validate-layout", args.validate_layout,
                "--init-from", str(learner)]
        learned = load_config(learner)
        preset = f"{learned.name}-tiny" if learned.size == "tiny" else learned.name
        if list_checkpoints(next_run):  # a resumed run keeps the config its checkpoints were trained with
            argv.append("--resume")
        else:
            argv += ["--config", preset] + (["--us-history"] if learned.us_history or args.us_history else [])
            gap = args.us_history_gap if args.us_history_gap is not None else learned.us_history_gap or None
            argv += ["--us-history-gap", str(gap)] if gap is not None else []
        if args.threads:
            argv += ["--threads", str(args.threads)]
        if args.no_progress:
            argv.append("--no-progress")
        code = train_verb.main(parser.parse_args(argv))
        if code:
            return code
        validation = json.loads((next_run / "summary.json").read_text()).get("validation") or []
        state["rounds"].append({"round": k, "learner": str(learner), "data": str(round_data),
                                "episodes": summary.kept, "frames": summary.frames, "run": str(next_run),
                                "learner_success_on_training_subjects": _success_share(round_data),
                                "validation": [{"step": v["step"], "success": v["success"]} for v in validation]})
        state_path.write_text(json.dumps(state, indent=1) + "\n")
        print(f"dagger round {k}: {summary.kept} learner episodes ({summary.frames} frames), learner success on "
              f"them {state['rounds'][-1]['learner_success_on_training_subjects']:.0%}; validation "
              f"{[v['success'] for v in validation]}", file=sys.stderr)
        run = next_run
    print(json.dumps(state))
    return 0


def _tasks(text: str) -> tuple[int, ...]:
    """``1,5`` -> (1, 5); raises argparse.ArgumentTypeError naming the valid task ids."""
    try:
        tasks = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        tasks = ()
    if not tasks or any(t not in range(1, 6) for t in tasks):
        raise argparse.ArgumentTypeError(f"{text!r}: give task ids 1-5 separated by commas, e.g. 1,5")
    return tasks


def _subjects(text: str) -> tuple[int, ...]:
    """The learner's subjects; refuses the validation subjects and every held-out protocol's (UsageError)."""
    from scenarios.dataset.validation import VALIDATION_SUBJECTS
    from scenarios.protocol import held_out_subject_ids
    from scenarios.protocol.collection import parse_index_list
    from twin.errors import UsageError

    subjects = tuple(parse_index_list(text, what="subject"))
    evaluated = held_out_subject_ids()
    reserved = sorted(set(subjects) & (set(VALIDATION_SUBJECTS) | evaluated))
    if reserved:
        raise UsageError(f"--subjects {text!r} holds {reserved}: validation subjects {min(VALIDATION_SUBJECTS)}-"
                         f"{max(VALIDATION_SUBJECTS)} and the evaluation protocols' subjects "
                         f"{sorted(evaluated)} never train a policy; choose others, e.g. 0-9,20-99")
    return subjects


def _success_share(root: Path) -> float:
    import pyarrow.parquet as pq

    rows = []
    for path in sorted((root / "meta/episodes").glob("*/*.parquet")):
        rows += pq.read_table(path, columns=["success"]).column("success").to_pylist()
    return sum(bool(r) for r in rows) / max(len(rows), 1)
