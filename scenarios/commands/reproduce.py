"""``forceu reproduce``: from nothing to the paper's experiments in the twin, in one resumable command.

Stages, each one of the project's own verbs (printed before it runs, so any stage can be rerun by hand):

1. ``collect`` — the Markov labeller's demonstrations (10 training subjects × 5 tasks × 9 repetitions);
2. ``encoders`` — pretrain the frozen encoders once and cache every frame's tokens (the recipe, docs/vla.md);
3. ``train`` — every preset with the shared recipe (same data, steps, batch and schedule);
4. ``dagger`` — DAgger rounds of forceu-vla with the labeller;
5. ``compare`` — the classical scanners and every trained policy on the protocol (``paper``; ``quick`` with
   ``--quick``), with the report (paired statistics, Table 2, Fig. 4–6, videos).

A stage whose output is complete is skipped, a stage that was interrupted resumes (every verb is resumable), and
``OUT/reproduce.json`` records each finished stage with its wall time. ``--quick`` is a small version of the whole
pipeline (fewer demonstrations and steps, three presets, one DAgger round, the quick protocol); ``--dry-run``
prints the commands and the per-stage estimates only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from twin.errors import UsageError
from twin.io import atomic_write_json

STATE_FILE = "reproduce.json"
PRESETS = ("forceu-vla", "pi0.5", "pi0.5+us", "pi0.5+us+f", "pi0", "pi0+us", "pi0+us+f", "pi0+us+f+s", "forcevla")
QUICK_PRESETS = ("forceu-vla", "pi0.5", "pi0.5+us+f")


@dataclass(frozen=True)
class Budget:
    """The sizes of a reproduction (full or quick)."""

    episodes: int | None  # demonstrations kept (None: the whole plan, 450)
    steps: int  # training steps per preset (batch 64)
    presets: tuple[str, ...]
    dagger_rounds: int
    dagger_episodes: int
    dagger_steps: int
    protocol: str
    videos: int
    validate: int  # closed-loop validation episodes per checkpoint (subjects 10-19)


FULL = Budget(None, 2000, PRESETS, 4, 60, 1500, "paper", 2, 10)
QUICK = Budget(90, 300, QUICK_PRESETS, 1, 20, 300, "quick", 1, 4)
CLASSICAL_EPISODE_S, VLA_EPISODE_S = 5.0, 15.0  # wall time of an episode on one loaded core (rough)
# The paper protocol's 90 s limit makes a VLA's failures longer: the mean wall time per episode over the 2,475 VLA
# and 450 classical episodes of docs/results/paper/ (their records' wall_s, 2 workers, 2026-12-21/22)
PAPER_CLASSICAL_EPISODE_S, PAPER_VLA_EPISODE_S = 4.2, 20.6


@dataclass
class Stage:
    """One stage: its name, the verb's argv, how to tell it is done, and an estimate [min] on 2 cores."""

    name: str
    argvs: Callable[[], list[list[str]]]  # built when the stage runs (what earlier stages made decides them)
    done: Callable[[], bool]
    estimate_min: float


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``forceu reproduce``."""
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of everything the reproduction makes")
    parser.add_argument("--quick", action="store_true", help="a small version of the whole pipeline (see --help)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes / CPU threads (default 2)")
    parser.add_argument("--dry-run", action="store_true", help="print the stages' commands and estimates only")
    parser.add_argument("--only", nargs="+", choices=("collect", "encoders", "train", "dagger", "compare"),
                        metavar="STAGE", help="run only these stages (their inputs must exist)")


def _estimates(b: Budget, workers: int) -> dict[str, float]:
    """Minutes per stage on this project's 2-core reference machine, scaled from the measured figures of the
    last full run (docs/vla.md, checkpoints/README.md): collection 274 s for 450 demonstrations on 2 workers,
    pretraining 198 s (a fixed 1500 steps, whatever the data) and caching the tokens 150 s per 400 demonstrations,
    a preset 12–29 min for 2000 steps on one thread (about 0.5 s a step, two runs side by side), a DAgger round
    about 15 min for 60 learner episodes and 1500 steps; an episode of the quick protocol about 5 s (classical)
    and 15 s (VLA) of wall time on one core, of the paper protocol 4.2 s and 20.6 s (its 90 s limit)."""
    demos = 450 if b.episodes is None else b.episodes
    per_step_min, vla_min = 0.5 / 60.0, VLA_EPISODE_S / 60.0
    validation = 2 * b.validate * vla_min  # two checkpoints per run are validated
    episodes = 225 if b.protocol == "paper" else 30
    classical_s, vla_s = ((PAPER_CLASSICAL_EPISODE_S, PAPER_VLA_EPISODE_S) if b.protocol == "paper"
                          else (CLASSICAL_EPISODE_S, VLA_EPISODE_S))
    return {"collect": 274 / 60 * demos / 450 * 2 / max(workers, 1),
            "encoders": (198 + 150 * demos / 400) / 60,
            # the presets train one after another on one thread each (_run_stage runs a stage's commands in turn)
            "train": len(b.presets) * (b.steps * per_step_min + validation),
            "dagger": b.dagger_rounds * (b.dagger_episodes * vla_min + b.dagger_steps * per_step_min + validation),
            "compare": episodes * (2 * classical_s + (len(b.presets) + 1) * vla_s) / 60 / max(workers, 1)}


def _stages(out: Path, b: Budget, workers: int) -> list[Stage]:
    data, enc, runs = out / "data" / "demos", out / "runs" / "encoders", out / "runs"
    est = _estimates(b, workers)
    collect = ["collect", "--out", str(data), "--workers", str(workers), "--no-progress"]
    if b.episodes:
        collect += ["--episodes", str(b.episodes)]
    encoders = ["train", "--config", "forceu-vla", "--data", str(data), "--encoders", str(enc), "--pretrain-encoders",
                "--prepare-only", "--threads", str(workers), "--no-progress"]
    train = lambda: [_train_argv(p, data, enc, runs / p, b.steps, b.validate) for p in b.presets  # noqa: E731
                     if not (runs / p / "summary.json").is_file()]
    dagger_out = runs / "forceu-vla-dagger"
    dagger = ["dagger", "--run", str(runs / "forceu-vla"), "--data", str(data), "--encoders", str(enc), "--out",
              str(dagger_out), "--rounds", str(b.dagger_rounds), "--episodes", str(b.dagger_episodes), "--steps",
              str(b.dagger_steps), "--validate", str(b.validate), "--workers", "1", "--threads", "1", "--no-progress"]
    compare = lambda: [["compare", "--protocol", b.protocol, "--policies", "hybrid", "admittance",  # noqa: E731
                        *(f"vla:{_best(runs / p)}" for p in b.presets),
                        f"vla:{_best(dagger_out / f'train-{b.dagger_rounds}')}", "--out", str(out / "results"),
                        "--workers", str(workers), "--resume", "--videos", str(b.videos), "--no-progress"]]
    return [
        Stage("collect", lambda: [collect], lambda: (data / "meta" / "info.json").is_file()
              and not (data / ".staging").exists(), est["collect"]),
        Stage("encoders", lambda: [encoders], lambda: any(enc.glob("frames-*")), est["encoders"]),
        Stage("train", train, lambda: all((runs / p / "summary.json").is_file() for p in b.presets), est["train"]),
        Stage("dagger", lambda: [dagger], lambda: _dagger_done(dagger_out, b.dagger_rounds), est["dagger"]),
        Stage("compare", compare, lambda: _compare_done(out / "results"), est["compare"]),
    ]


def _train_argv(preset: str, data: Path, enc: Path, run: Path, steps: int, validate: int) -> list[str]:
    start = ["--resume"] if (run / "checkpoints").is_dir() else ["--config", preset]
    return ["train", *start, "--data", str(data), "--encoders", str(enc), "--steps", str(steps), "--batch-size", "64",
            "--lr", "3e-4", "--warmup-steps", str(max(steps // 10, 1)), "--save-every", str(max(steps // 2, 1)),
            "--validate", str(validate), "--threads", "1", "--no-progress", "--out", str(run)]


def _best(run: Path) -> Path:
    """A training run's checkpoint chosen by closed-loop validation (``best/``), else the run (its latest)."""
    return run / "best" if (run / "best").is_dir() else run


def _dagger_done(out: Path, rounds: int) -> bool:
    path = out / "dagger.json"
    return path.is_file() and len(json.loads(path.read_text()).get("rounds", [])) >= rounds


def _compare_done(results: Path) -> bool:
    path = results / "metrics.json"
    return path.is_file() and bool(json.loads(path.read_text()).get("complete"))


def _run_stage(stage: Stage, state: dict, state_path: Path) -> None:
    from scenarios import cli

    t0 = time.perf_counter()
    for argv in stage.argvs():
        print("  $ forceu " + " ".join(argv), file=sys.stderr, flush=True)
        code = cli.main(argv)
        if code:
            raise UsageError(f"stage {stage.name!r} stopped (forceu {argv[0]} exited {code}); fix the cause and rerun "
                             "the same forceu reproduce command: finished work is kept")
    state["stages"][stage.name] = {"wall_min": round((time.perf_counter() - t0) / 60, 2),
                                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    atomic_write_json(state_path, state, indent=1)  # a kill mid-write leaves the last state, not half a file


def main(args: argparse.Namespace) -> int:
    """Run (or resume) the reproduction."""
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} is an existing file; --out names the reproduction's folder")
    budget = QUICK if args.quick else FULL
    stages = [s for s in _stages(out, budget, args.workers) if not args.only or s.name in args.only]
    total = sum(s.estimate_min for s in stages if not s.done())
    print(f"forceu reproduce{' --quick' if args.quick else ''}: {len(stages)} stages, about {total:.0f} min left "
          f"on 2 cores (estimates from the last measured run)", file=sys.stderr)
    if args.dry_run:
        for s in stages:
            print(f"[{s.name}] {'done' if s.done() else f'~{s.estimate_min:.0f} min'}")
            for argv in s.argvs():
                print("  forceu " + " ".join(argv))
        return 0
    from scenarios.commands.checks import check_output_dir

    check_output_dir("--out", out)  # an existing file, a path under a file, a read-only folder: before stage 1
    state_path = out / STATE_FILE
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"quick": args.quick, "stages": {}}
    for i, stage in enumerate(stages, 1):
        if stage.done():
            print(f"[{i}/{len(stages)}] {stage.name}: done", file=sys.stderr)
            continue
        print(f"[{i}/{len(stages)}] {stage.name}: about {stage.estimate_min:.0f} min", file=sys.stderr, flush=True)
        _run_stage(stage, state, state_path)
    print(f"results: {out / 'results' / 'report.html'}")
    return 0
