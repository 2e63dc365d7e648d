"""``forceu dagger``: DAgger rounds with the twin's privileged labeller (Ross et al., AISTATS 2011).

Each round: the current learner (a VLA run's best, else latest, checkpoint) scans training subjects on the
controller its checkpoint names, each episode as long as the evaluation's (``--max-duration``, 90 s) or until it
succeeds; the Markov labeller (``controllers.scanners.labeller``) labels every state it visits, the drifted ones
included (privileged keys go to the labeller, never to the network); ``--labeller expert-survey`` makes task 5's
surveying labeller (``controllers.survey_labeller``) the labeller, reset at each episode and replayed along the
learner's states (its survey advances on the learner's own frames; ``scenarios.dataset.sources``). The round's episodes are drawn with weights
towards what fails on the validation pool (``--oversample``, ``scenarios.dataset.dagger_plan``), optionally with
the labeller playing a share of the chunks (``--beta``) and with the labeller's own noisy episodes beside them
(``--dart-episodes``). Each round's frames stay in their own LeRobot dataset (``OUT/round-K``, and
``OUT/round-K-dart``) whose episodes record their source (``dagger-K``, ``mix-K``, ``dart-K``); the learner is then
trained on the demonstrations plus every round so far (the aggregate), starting from its weights, with the same
recipe (``forceu train --encoders``, ``--ema-decay``), and scored in closed loop on the validation subjects.
``--final-fit STEPS`` trains a model from scratch on the final aggregate (``OUT/final``). Everything is
resumable after a kill at any point: collection from its staging files, training from its checkpoints, and
``OUT/dagger.json`` records the finished rounds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from controllers.scanners.labeller import HOLD_RULES, TARGETS
from scenarios.dataset.dagger_plan import DEFAULT_OVERSAMPLE
from scenarios.dataset.sources import EVALUATION_MAX_DURATION_S
from scenarios.protocol.model import training_pool
from twin.io import atomic_write_json

STATE_FILE = "dagger.json"
ROUND_SEED_STRIDE = 7_000_001  # each round's episodes get their own seeds, away from the demonstrations'
DART_SEED_OFFSET = 3_500_000  # a round's DART episodes: seeds away from its learner episodes'


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    from scenarios.dataset.validation import LAYOUTS

    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.add_argument("--run", required=True, metavar="DIR", help="the learner's training run (round 0)")
    parser.add_argument("--data", required=True, nargs="+", metavar="DIR", help="the expert demonstrations")
    parser.add_argument("--encoders", required=True, metavar="DIR", help="the recipe's frozen encoders")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the rounds' datasets and runs")
    parser.add_argument("--rounds", type=int, default=2, help="DAgger rounds")
    parser.add_argument("--episodes", type=int, default=60, help="learner episodes per round (drawn from the plan "
                        "over --subjects and --tasks with the --oversample weights)")
    parser.add_argument("--subjects", default="0-9",
                        help="training subjects of the learner episodes, e.g. 0-9,20-99,104-153 (the training pool); "
                        "never a validation subject nor a held-out protocol's")
    parser.add_argument("--tasks", metavar="TASKS", default=None, type=_tasks,
                        help="task ids of the learner episodes, e.g. 1,5 for the weak ones (default all five)")
    parser.add_argument("--oversample", default=DEFAULT_OVERSAMPLE, metavar="KEY=W,...",
                        help="weights of the plan's entries by task (task1-task5), lying position (nominal, higher, "
                             "lower) and body type (slim, normal, obese); none: the plan's first --episodes entries")
    parser.add_argument("--beta", type=float, default=0.0, metavar="B",
                        help="round K plays the labeller's chunk with probability B**K, else the learner's "
                             "(Ross et al.'s mixture; 0: the learner alone)")
    parser.add_argument("--dart-episodes", type=int, default=0, metavar="N",
                        help="also N episodes per round of the labeller acting with noise, clean labels (DART)")
    parser.add_argument("--dart-sigma-mm", type=float, default=1.0, help="DART noise per step on dx, dy [mm]")
    parser.add_argument("--dart-sigma-deg", type=float, default=0.5, help="DART noise per step on rotations [deg]")
    parser.add_argument("--steps", type=int, default=3000, help="training steps per round")
    parser.add_argument("--final-fit", type=int, default=0, metavar="STEPS",
                        help="after the last round, train from scratch on the final aggregate for STEPS (OUT/final)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--ema-decay", type=float, default=None, metavar="D",
                        help="moving average of the weights in training (forceu train --ema-decay)")
    parser.add_argument("--dagger-share", type=float, default=None, metavar="S",
                        help="share of every training batch drawn from the rounds' frames, the rest from --data "
                             "(forceu train --data-shares, each side split by frames); default: uniform over all "
                             "frames")
    parser.add_argument("--validate", type=int, default=10, help="validation episodes per checkpoint")
    parser.add_argument("--workers", type=int, default=2, help="collection worker processes")
    parser.add_argument("--max-duration", type=float, default=EVALUATION_MAX_DURATION_S,
                        help="time limit of a learner episode [s] (the evaluation's)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads for training")
    parser.add_argument("--hold", choices=HOLD_RULES, default="view",
                        help="the labeller's hold rule (as forceu collect --hold): view or breath")
    parser.add_argument("--target", choices=TARGETS, default="standard",
                        help="the labeller's slide target (as forceu collect --target): standard or nearest")
    parser.add_argument("--labeller", default="expert", metavar="NAME",
                        help="who labels (as forceu collect --labeller): expert (Markov) or expert-survey (task 5's "
                        "window survey, replayed along each learner episode; not with --beta or --dart-episodes)")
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
    """The collection source of round ``k``: the learner acts (β-mixed), the labeller (its options) labels."""
    from scenarios.dataset.sources import labeller_options, parse_labeller

    options = labeller_options(args.hold, args.target, **parse_labeller(getattr(args, "labeller", "expert")))
    beta = args.beta ** k if args.beta else 0.0
    return f"dagger:{learner}?round={k}" + (f"&beta={beta:g}" if beta else "") + ("&" + options if options else "")


def _learner(run: Path) -> Path:
    if (run / "best").is_dir():
        return run / "best"
    from vla.checkpoint import resolve_checkpoint

    return resolve_checkpoint(run)


def round_datasets(out: Path, k: int) -> list[Path]:
    """The datasets round ``k`` collected: its learner episodes, and its DART episodes when it has them."""
    dart = out / f"round-{k}-dart"
    return [out / f"round-{k}"] + ([dart] if (dart / "meta" / "info.json").is_file() else [])


def _collect_round(args: argparse.Namespace, learner: Path, k: int, subjects: tuple[int, ...], weights: dict):
    """Collect round ``k``'s learner episodes (and DART episodes); returns the learner collection's summary and
    the plan's shares."""
    from scenarios.dataset.collect import CollectConfig, collect
    from scenarios.dataset.dagger_plan import oversampled_plan, plan_shares
    from scenarios.dataset.sources import labeller_options
    from scenarios.protocol.collection import PAPER_TASKS, make_plan

    tasks = args.tasks or PAPER_TASKS
    plan = oversampled_plan(subjects, tasks, args.episodes, weights, seed=k) if weights \
        else make_plan(subjects, tasks, episodes=args.episodes)
    common = dict(subjects=subjects, tasks=tasks, workers=args.workers, max_attempts=1,
                  max_duration_s=args.max_duration, progress=not args.no_progress)
    summary = collect(CollectConfig(out=Path(args.out) / f"round-{k}", source=_round_source(args, learner, k),
                                    plan=tuple(plan), base_seed=k * ROUND_SEED_STRIDE, **common))
    if args.dart_episodes:
        dart_plan = oversampled_plan(subjects, tasks, args.dart_episodes, weights or {}, seed=k + DART_SEED_OFFSET)
        options = labeller_options(args.hold, args.target)
        source = (f"dart?round={k}&sigma_mm={args.dart_sigma_mm:g}&sigma_deg={args.dart_sigma_deg:g}"
                  + ("&" + options if options else ""))
        collect(CollectConfig(out=Path(args.out) / f"round-{k}-dart", source=source, plan=tuple(dart_plan),
                              base_seed=k * ROUND_SEED_STRIDE + DART_SEED_OFFSET, **common))
    return summary, plan_shares(plan)


def _train_argv(args: argparse.Namespace, out_run: Path, roots: list[str], steps: int, init_from: Path | None,
                preset_from: Path) -> list[str]:
    """``forceu train`` arguments of a round (from the learner's weights) or of the final fit (from scratch)."""
    from vla.checkpoint import list_checkpoints, load_config

    argv = ["--out", str(out_run), "--data", *roots, "--encoders", args.encoders, "--steps", str(steps),
            "--batch-size", str(args.batch_size), "--lr", str(args.lr),
            "--warmup-steps", "100" if init_from else "200", "--save-every", str(max(steps // 3, 1)),
            "--validate", str(args.validate), "--validate-layout", args.validate_layout]
    argv += ["--init-from", str(init_from)] if init_from else []
    argv += ["--ema-decay", str(args.ema_decay)] if args.ema_decay else []
    shares = dagger_shares(roots, len(args.data), args.dagger_share)
    argv += ["--data-shares", ",".join(map(repr, shares))] if shares else []
    learned = load_config(preset_from)
    if list_checkpoints(out_run):  # a resumed run keeps the config its checkpoints were trained with
        argv.append("--resume")
    else:
        preset = f"{learned.name}-tiny" if learned.size == "tiny" else learned.name
        argv += ["--config", preset] + (["--us-history"] if learned.us_history or args.us_history else [])
        gap = args.us_history_gap if args.us_history_gap is not None else learned.us_history_gap or None
        argv += ["--us-history-gap", str(gap)] if gap is not None else []
    argv += ["--threads", str(args.threads)] if args.threads else []
    return argv + (["--no-progress"] if args.no_progress else [])


def _train(argv: list[str], out_run: Path) -> tuple[int, list[dict]]:
    """Run ``forceu train``; returns (exit status, the run's validations)."""
    from scenarios.commands import train as train_verb

    parser = argparse.ArgumentParser()
    train_verb.configure(parser)
    code = train_verb.main(parser.parse_args(argv))
    if code:
        return code, []
    validation = json.loads((out_run / "summary.json").read_text()).get("validation") or []
    return 0, [{"step": v["step"], "success": v["success"]} for v in validation]


def _check_labeller(args: argparse.Namespace) -> None:
    """Refuse an unknown labeller or option, and a labeller with memory where it would also act (β, DART)."""
    from scenarios.dataset.errors import SourceError
    from scenarios.dataset.sources import has_memory, parse_labeller
    from twin.errors import UsageError

    try:
        labeller = parse_labeller(args.labeller)
    except SourceError as exc:
        raise UsageError(f"--labeller {args.labeller}: {exc}") from None
    if has_memory(**labeller) and (args.beta or args.dart_episodes):
        raise UsageError(f"--labeller {args.labeller} has memory (its survey): it labels the learner's episodes "
                         "only, not with --beta or --dart-episodes")


def _check_args(args: argparse.Namespace) -> None:
    """Refuse bad numbers before anything runs (UsageError naming the flag)."""
    from twin.errors import UsageError

    for flag, value, least in (("--rounds", args.rounds, 1), ("--episodes", args.episodes, 1),
                               ("--dart-episodes", args.dart_episodes, 0), ("--final-fit", args.final_fit, 0),
                               ("--steps", args.steps, 1)):
        if value < least:
            raise UsageError(f"{flag} {value}: must be an integer >= {least}")
    if not 0.0 <= args.beta <= 1.0:
        raise UsageError(f"--beta {args.beta:g}: the labeller's share of the chunks must lie in [0, 1]")
    if args.dagger_share is not None and not 0.0 <= args.dagger_share <= 1.0:  # NaN too
        raise UsageError(f"--dagger-share {args.dagger_share:g}: the rounds' share of each batch must lie in [0, 1]")
    from scenarios.commands.checks import check_duration, check_int, check_number

    _check_labeller(args)
    check_duration("--max-duration", args.max_duration)  # NaN and inf too, as forceu run and collect
    check_int("--workers", args.workers, 1)
    check_int("--batch-size", args.batch_size, 1)
    check_number("--lr", args.lr, 0.0, 1.0)


def main(args: argparse.Namespace) -> int:
    """Run the rounds (and the final fit); returns the exit status."""
    from scenarios.dataset.dagger_plan import parse_oversample

    _check_args(args)
    subjects, weights = _subjects(args.subjects), parse_oversample(args.oversample)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / STATE_FILE
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"rounds": []}
    run = Path(args.run) if not state["rounds"] else Path(state["rounds"][-1]["run"])
    for k in range(len(state["rounds"]) + 1, args.rounds + 1):
        learner = _learner(run)
        print(f"dagger round {k}/{args.rounds}: learner {learner}", file=sys.stderr)
        t0, c0 = time.perf_counter(), time.process_time()
        summary, shares = _collect_round(args, learner, k, subjects, weights)
        roots = [*args.data, *(str(p) for j in range(1, k + 1) for p in round_datasets(out, j))]
        next_run = out / f"train-{k}"
        t1, c1 = time.perf_counter(), time.process_time()
        code, validation = _train(_train_argv(args, next_run, roots, args.steps, learner, learner), next_run)
        if code:
            return code
        # this invocation's wall and CPU seconds (the CPU of this process only: collection workers > 1 not counted)
        walls = {"collect": round(t1 - t0, 1), "train": round(time.perf_counter() - t1, 1),
                 "collect_cpu": round(c1 - c0, 1), "train_cpu": round(time.process_time() - c1, 1)}
        state["rounds"].append({"round": k, "learner": str(learner), "data": [str(p) for p in round_datasets(out, k)],
                                "episodes": summary.kept, "frames": summary.frames, "run": str(next_run),
                                "trained_on": roots, "sources": aggregate_sources(roots), "plan_shares": shares,
                                "data_shares": dagger_shares(roots, len(args.data), args.dagger_share),
                                "beta": args.beta ** k if args.beta else 0.0,
                                "learner_success_on_training_subjects": _success_share(out / f"round-{k}"),
                                "validation": validation, "wall_s": walls})
        atomic_write_json(state_path, state, indent=1)
        print(f"dagger round {k}: {summary.kept} learner episodes ({summary.frames} frames), learner success on "
              f"them {state['rounds'][-1]['learner_success_on_training_subjects']:.0%}; validation "
              f"{[v['success'] for v in validation]}", file=sys.stderr)
        run = next_run
    if args.final_fit and state["rounds"] and "final" not in state:
        code = _final_fit(args, out, state)
        if code:
            return code
        atomic_write_json(state_path, state, indent=1)
    print(json.dumps(state))
    return 0


def _final_fit(args: argparse.Namespace, out: Path, state: dict) -> int:
    """Train the preset from scratch on the demonstrations plus every round (``OUT/final``); records it in state."""
    roots = [*args.data, *(str(p) for r in state["rounds"] for p in round_datasets(out, r["round"]))]
    final = out / "final"
    print(f"dagger final fit: from scratch on {len(roots)} datasets, {args.final_fit} steps", file=sys.stderr)
    code, validation = _train(_train_argv(args, final, roots, args.final_fit, None, Path(state["rounds"][-1]["run"])),
                              final)
    if not code:
        state["final"] = {"run": str(final), "steps": args.final_fit, "trained_on": roots,
                          "sources": aggregate_sources(roots), "validation": validation}
    return code


def dagger_shares(roots: list[str], demos: int, share: float | None) -> list[float] | None:
    """``forceu train --data-shares`` weights of ``roots`` (the first ``demos`` of them the demonstrations): the
    rounds' roots ``share`` of each batch, the demonstrations the rest, each side split by its roots' frames
    (None: no share asked, uniform over all frames)."""
    if share is None:
        return None
    frames = [sum(aggregate_sources([root])[str(root)].values()) for root in roots]
    weights = []
    for k, n in enumerate(frames):
        side, total = (1.0 - share, sum(frames[:demos])) if k < demos else (share, sum(frames[demos:]))
        weights.append(side * n / total if total else 0.0)
    return weights


def aggregate_sources(roots: list[str]) -> dict[str, dict[str, int]]:
    """Per dataset root, the frames of each per-episode source (``expert``, ``dagger-K``, ``mix-K``, ``dart-K``)."""
    import pyarrow.parquet as pq

    out = {}
    for root in roots:
        counts: dict[str, int] = {}
        for path in sorted((Path(root) / "meta/episodes").glob("*/*.parquet")):
            table = pq.read_table(path, columns=["source", "length"]).to_pydict()
            for source, length in zip(table["source"], table["length"]):
                counts[source] = counts.get(source, 0) + int(length)
        out[str(root)] = counts
    return out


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
    """The learner's subjects; refuses the validation pool's and every held-out protocol's (UsageError)."""
    from scenarios.protocol.collection import parse_index_list
    from scenarios.protocol.pools import VALIDATION_SUBJECTS, id_ranges, protocol_subject_ids
    from twin.errors import UsageError

    subjects = tuple(parse_index_list(text, what="subject"))
    evaluated = protocol_subject_ids()
    reserved = sorted(set(subjects) & (set(VALIDATION_SUBJECTS) | evaluated))
    if reserved:
        raise UsageError(f"--subjects {text!r} holds {id_ranges(reserved)}: the validation subjects "
                         f"{id_ranges(VALIDATION_SUBJECTS)} and the evaluation protocols' subjects "
                         f"{id_ranges(evaluated)} never train a policy; choose others from the training pool "
                         f"{training_pool()}")
    return subjects



def _success_share(root: Path) -> float:
    import pyarrow.parquet as pq

    rows = []
    for path in sorted((root / "meta/episodes").glob("*/*.parquet")):
        rows += pq.read_table(path, columns=["success"]).column("success").to_pylist()
    return sum(bool(r) for r in rows) / max(len(rows), 1)
