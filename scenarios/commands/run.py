"""``forceu run``: one episode of a policy on a task and subject, ending on success (standard plane held ≥ 1 s
with the force in band), the time limit or a protective stop.

    forceu run --policy hybrid --task 2 --subject 3 --seed 0 [--controller admittance] [--json] [--out DIR]

Several tasks and subjects (``--task 1 2 3 4 5 --subject 0-9``) run every pair, one JSON line each with
``--json`` and a success count at the end (``--workers N`` processes; ``--start-direction cycle`` uses
direction (subject + task) mod 8 per pair).

The controller defaults to the policy's own (``controller`` attribute of the classical scanners) or
``position``. ``--out DIR`` writes ``series.npz`` (every series), ``series.csv`` (the 15 Hz series),
``metrics.json``, ``episode.json`` (the record a sweep stores per episode, ``scenarios.sweep.engine.episode_record``:
policy, controller, seed, start direction, condition, code version, metrics, series) and ``force.png`` (the
probe-axis force over time with the 3–8 N band and the set-point); with several episodes each goes to its own
sub-folder ``DIR/task<T>-subject<S>/``.

``--force-setpoint`` is the episode's one set-point: the classical scanners (any policy whose constructor takes
``force_setpoint_n``) hold it and the metrics score against it. A set-point given in the policy name
(``hybrid?force_setpoint_n=8``) is used when ``--force-setpoint`` is not given; the two may not differ.
Every value is checked before the first episode starts.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.commands.checks import check_number, check_output_dir, check_output_file
from scenarios.policies.failsafe import HoldOnFailure, PolicyFailedError
from controllers.scanners.base import SETPOINT_RANGE_N as SCANNER_SETPOINT_RANGE_N
from scenarios.policies.registry import default_controller, episode_setpoint, resolve
from scenarios.protocol.model import MAX_SHIFT_M
from twin import spec
from twin.errors import ForceuError, UsageError
from twin.io import atomic_write_json, json_safe
from twin.tasks import TASKS, task_by_name

MIN_DURATION_S, MAX_DURATION_S = 1.0 / spec.POLICY_HZ, 3600.0  # at least one policy step; the protocols' limit
SETPOINT_RANGE_N = spec.FORCE_SETPOINT_RANGE_N  # an episode's; the scanners hold a narrower one (their message says)
JSON_KEYS = ("success", "timesteps", "force_mean_n", "force_std_n", "force_rmse_n", "force_hold_rmse_n",
             "force_peak_n", "force_in_band_frac", "protective_stops")


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``forceu run``."""
    from controllers import CONTROLLERS

    parser.add_argument("--policy", required=True, help="policy name: hybrid, admittance, expert, vla:PATH, "
                        "module:Class, an installed plug-in, or ws://host:port")
    parser.add_argument("--task", required=True, nargs="+", help="task id 1-5 or name (several: every pair)")
    parser.add_argument("--subject", required=True, nargs="+", type=_subjects, metavar="ID",
                        help="subject id (0-9 training pool, >= 10 held out), or a range like 0-9")
    parser.add_argument("--seed", type=int, default=0, help="episode seed, >= 0 (default 0)")
    parser.add_argument("--controller", choices=sorted(CONTROLLERS), default=None,
                        help="low-level controller (default: the policy's own, else position)")
    parser.add_argument("--body-type", choices=spec.BODY_TYPES, default=None, help="override the subject's")
    parser.add_argument("--lying-position", choices=sorted(spec.LYING_POSITIONS), default="nominal")
    parser.add_argument("--start-direction", type=_direction, default=0, metavar="D",
                        help="approach direction 0-7, or 'cycle': (subject + task) mod 8 (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="processes for several episodes (default 1)")
    parser.add_argument("--breathing", choices=("none", "normal", "deep"), default="normal")
    parser.add_argument("--patient-shift", type=float, default=None, metavar="M",
                        help=f"the patient slides this far along the bed mid-scan, within +-{MAX_SHIFT_M:g} [m]")
    parser.add_argument("--max-duration", type=float, default=None, metavar="S",
                        help=f"time limit, {MIN_DURATION_S:.3g}-{MAX_DURATION_S:g} [s] (default 40)")
    parser.add_argument("--force-setpoint", type=float, default=None, metavar="N",
                        help=f"contact-force set-point held by the scanners and scored by the metrics, "
                             f"{SETPOINT_RANGE_N[0]:g}-{SETPOINT_RANGE_N[1]:g} N; hybrid, admittance and expert "
                             f"hold {SCANNER_SETPOINT_RANGE_N[0]:g}-{SCANNER_SETPOINT_RANGE_N[1]:g} N (default: the "
                             f"policy name's force_setpoint_n, else {spec.DEFAULT_FORCE_SETPOINT_N:g})")
    parser.add_argument("--held-force", choices=("on", "off"), default=None,
                        help="the safety supervisor's held-force governor (7 N of |F|, or the set-point + 2 N "
                             "above 5 N; docs/control.md): on or off (default: the supervisor's, off)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    parser.add_argument("--out", default=None, metavar="DIR", help="write the time series and force.png here")
    parser.add_argument("--video", default=None, metavar="FILE.mp4",
                        help="record an MP4 of the episode: side camera, B-mode fan, force trace (15 fps)")
    parser.add_argument("--rerun", default=None, metavar="FILE.rrd",
                        help="record the episode for rerun: the scene in 3D, B-mode, cameras, forces, chunks "
                             "(open it with forceu view FILE.rrd)")


def _subjects(text: str) -> list[int]:
    if text.strip().startswith("-"):
        raise argparse.ArgumentTypeError(f"subject ids must be >= 0, got {text!r}")
    lo, sep, hi = text.partition("-")
    try:
        ids = list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"subject must be an id or a range like 0-9, got {text!r}") from None
    if sep and int(hi) < int(lo):
        raise argparse.ArgumentTypeError(f"subject range {text!r} is empty: write it low-high, like {hi}-{lo}")
    if min(ids) < 0:
        raise argparse.ArgumentTypeError(f"subject ids must be >= 0, got {text!r}")
    return ids


def _direction(text: str) -> int | str:
    if text == "cycle":
        return text
    if text.isdigit() and int(text) in spec.START_DIRECTIONS:
        return int(text)
    raise argparse.ArgumentTypeError(f"start direction must be 0-7 or 'cycle', got {text!r}")


def _policy(name: str, **kwargs):
    from scenarios.policies.registry import make_policy

    return make_policy(name, **kwargs)


def _check_args(args: argparse.Namespace, episodes: int) -> None:
    """Refuse bad values before any episode runs (each message names the flag and the valid values)."""
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be a non-negative integer")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    check_number("--max-duration", args.max_duration, MIN_DURATION_S, MAX_DURATION_S, "s")
    check_number("--patient-shift", args.patient_shift, -MAX_SHIFT_M, MAX_SHIFT_M,
                 "m (the scenario model's MAX_SHIFT_M)")
    check_number("--force-setpoint", args.force_setpoint, *SETPOINT_RANGE_N, "N")
    if args.video is not None:  # a folder, a path under a file, a read-only folder: refused before the episode
        check_output_file("--video", args.video)
    if args.out is not None:
        check_output_dir("--out", args.out)
        if episodes > 1:
            print(f"forceu run: {episodes} episodes: each writes into {args.out}/task<T>-subject<S>/",
                  file=sys.stderr)


RUN_EPISODE_FN = "scenarios.commands.run:main"  # the episode function a forceu run record names


def condition_name(episode) -> str:
    """A condition name for an EpisodeSpec's patient conditions, as the protocols name theirs (``nominal``,
    ``lying_higher``, ``deep_breathing``, ...; several joined by ``+``)."""
    parts = [f"lying_{episode.lying_position}"] if episode.lying_position != "nominal" else []
    parts += [f"{episode.breathing}_breathing"] if episode.breathing != "normal" else []
    parts += [f"patient_shift_{episode.patient_shift_m:+g}m"] if episode.patient_shift_m else []
    parts += [episode.fault] if episode.fault else []
    return "+".join(parts) or "nominal"


def episode_record(result, policy: str) -> dict[str, Any]:
    """The record of a run's episode in a sweep's format: its plan (scenario ``forceu-run``), arm and metrics."""
    from scenarios.protocol import EpisodePlan
    from scenarios.sweep.engine import Arm, EpisodeJob
    from scenarios.sweep.engine import episode_record as sweep_record

    e, m = result.spec, result.metrics
    plan = EpisodePlan(episode_id=f"t{e.task}-s{e.subject}-d{e.start_direction}-seed{e.seed}", scenario="forceu-run",
                       task=e.task, subject=e.subject, body_type=m["body_type"], trial=0, seed=e.seed,
                       start_direction=e.start_direction, condition=condition_name(e),
                       lying_position=e.lying_position, breathing=e.breathing, patient_shift_m=e.patient_shift_m,
                       max_duration_s=e.max_duration_s, force_setpoint_n=e.force_setpoint_n, fault=e.fault,
                       held_force=e.held_force)
    job = EpisodeJob(Arm(str(policy), m["controller"]), plan)
    out = {"success": result.success, "metrics": m, "series": result.series}
    return sweep_record(job, RUN_EPISODE_FN, out, m["wall_s"])


def write_outputs(result, out_dir: Path, policy: str) -> list[Path]:
    """Write series.npz, series.csv, metrics.json, episode.json (:func:`episode_record` of ``policy``, the name
    the episode ran) and force.png of an EpisodeResult; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    series = result.series
    np.savez_compressed(out_dir / "series.npz", **series)
    cols = [k for k, v in series.items() if not k.startswith("tick_") and len(v) == len(series["t"])]
    table = np.column_stack([np.asarray(series[k], float) for k in cols])
    np.savetxt(out_dir / "series.csv", table, delimiter=",", header=",".join(cols), comments="", fmt="%.6g")
    (out_dir / "metrics.json").write_text(json.dumps(json_safe(result.metrics), indent=2))
    try:
        record = episode_record(result, policy)  # as a sweep stores it
    except ForceuError as exc:  # a ws:// name's label asks its server, which may be the very thing that died
        print(f"forceu run: warning: episode.json not written: {exc}", file=sys.stderr)
    else:
        atomic_write_json(out_dir / "episode.json", record, compact=True)
    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=110)
    lo, hi = spec.FORCE_BAND_N
    ax.axhspan(lo, hi, color="tab:green", alpha=0.12, label=f"stable band {lo:g}-{hi:g} N")
    ax.axhline(spec.SOFT_FORCE_LIMIT_N, color="tab:orange", lw=0.8, ls="--", label="soft limit 15 N")
    ax.plot(series["tick_t"], series["tick_normal_force"], lw=0.6, color="tab:blue",
            label="FT probe-axis force (500 Hz)")
    target = np.asarray(series["force_target"], float)
    if np.isfinite(target).any():
        ax.plot(series["t"], target, lw=1.0, color="k", ls=":", label="force target")
    ok = np.asarray(series["plane_ok"], bool)
    if ok.any():
        ax.plot(series["t"][ok], np.full(ok.sum(), -0.5), "|", color="tab:purple", ms=6, label="standard plane ok")
    m = result.metrics
    ax.set_title(f"{TASKS[m['task']].name} · subject {m['subject']} ({m['body_type']}) · {m['controller']} · "
                 f"{'success' if result.success else m['stop_reason']}", fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    top = max(10.0, float(np.nanmax(series["tick_normal_force"])) + 1.0) if len(series["tick_t"]) else 10.0
    ax.set_ylim(-1.0, top)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "force.png")
    plt.close(fig)
    return [out_dir / n for n in ("series.npz", "series.csv", "metrics.json", "episode.json", "force.png")]


def _episode(args: argparse.Namespace, task_id: int, subject: int, setpoint_n: float):
    from scenarios.runner.episode import EpisodeSpec

    direction = (subject + task_id) % 8 if args.start_direction == "cycle" else int(args.start_direction)
    kwargs = {} if args.max_duration is None else {"max_duration_s": float(args.max_duration)}
    if getattr(args, "held_force", None) is not None:
        kwargs["held_force"] = args.held_force == "on"
    return EpisodeSpec(task=task_id, subject=subject, seed=int(args.seed), body_type=args.body_type,
                       lying_position=args.lying_position, start_direction=direction, breathing=args.breathing,
                       patient_shift_m=args.patient_shift, force_setpoint_n=setpoint_n, **kwargs)


def _run_one(job: tuple) -> dict[str, Any]:
    """One episode of several (a worker's job): the metrics and the episode's identity."""
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    policy_name, policy_kwargs, controller, episode, out = job
    policy = _policy(policy_name, **policy_kwargs)
    try:
        result = run_episode(policy, episode, world=process_world(),
                             controller=controller or default_controller(policy)
                             or "position")
    finally:
        spec.close_policy(policy)
    if out is not None:
        write_outputs(result, Path(out), policy_name)
    return json_safe({"policy": policy_name, "start_direction": episode.start_direction, "seed": episode.seed,
                       **{k: result.metrics.get(k) for k in JSON_KEYS}, **result.metrics})


def _run_many(args: argparse.Namespace, tasks: list, subjects: list[int], policy_kwargs: dict,
              setpoint_n: float) -> int:
    from scenarios.sweep.pool import map_jobs

    jobs = [(args.policy, policy_kwargs, args.controller, _episode(args, t.id, s, setpoint_n),
             None if args.out is None else str(Path(args.out) / f"task{t.id}-subject{s}"))
            for t in tasks for s in subjects]
    results = []
    for r in map_jobs(_run_one, jobs, args.workers, ordered=True):
        results.append(r)
        print(json.dumps(r) if args.json else _line(r), flush=True)
    wins = sum(bool(r["success"]) for r in results)
    summary = {"policy": args.policy, "episodes": len(results), "successes": wins,
               "success_rate": wins / len(results) if results else None}
    print(json.dumps(summary) if args.json else f"{wins}/{len(results)} episodes succeeded", flush=True)
    return 0


def _line(r: dict[str, Any]) -> str:
    return (f"task {r['task']} subject {r['subject']} ({r['body_type']}) dir {r['start_direction']}: "
            f"{'success' if r['success'] else r['stop_reason']} in {r['timesteps_run']} steps, "
            f"force RMSE {r['force_rmse_n'] if r['force_rmse_n'] is None else round(r['force_rmse_n'], 2)} N")


def main(args: argparse.Namespace) -> int:
    """Run the episode; print a summary (or JSON); write outputs with ``--out``."""
    from scenarios.runner.episode import run_episode

    subjects = [s for group in args.subject for s in group]
    tasks = [task_by_name(t) for t in args.task]
    if args.video and len(tasks) * len(subjects) > 1:
        raise UsageError("--video records one episode; give one --task and one --subject (or use "
                         "forceu compare --videos N for several)")
    if args.rerun and len(tasks) * len(subjects) > 1:
        raise UsageError("--rerun records one episode; give one --task and one --subject (or use "
                         "forceu compare --rerun N for several)")
    if args.rerun:
        from scenarios.recording.errors import check_rrd_path

        check_rrd_path(args.rerun)
    _check_args(args, len(tasks) * len(subjects))
    policy_name = resolve(args.policy)  # the name is read and its class imported once
    policy_kwargs, setpoint_n = episode_setpoint(policy_name, args.force_setpoint)
    policy = _policy(policy_name, **policy_kwargs)
    if len(tasks) * len(subjects) > 1:
        spec.close_policy(policy)
        return _run_many(args, tasks, subjects, policy_kwargs, setpoint_n)
    task = tasks[0]
    controller = args.controller or default_controller(policy)
    episode = _episode(args, task.id, subjects[0], setpoint_n)
    subscribers = []
    if args.video:
        from scenarios.runner.video import VideoRecorder

        subscribers.append(VideoRecorder(args.video))
    if args.rerun:
        from scenarios.recording.recorder import RerunRecorder

        recorder = RerunRecorder(args.rerun)
        policy = recorder.wrap(policy)  # a pass-through that shows the recorder each chunk
        subscribers.append(recorder)
    guarded = HoldOnFailure(policy)  # a policy failing mid-episode: hold, finish, write, then report it
    try:
        result = run_episode(guarded, episode, controller=controller, subscribers=subscribers)
    finally:
        for sub in subscribers:
            sub.close()
        spec.close_policy(policy)
    m = result.metrics
    _print_summary(result, args, task, subjects[0], controller)  # before the files: a failing disk loses nothing
    if args.out:
        write_outputs(result, Path(args.out), args.policy)
        if not args.json:
            print(f"wrote {args.out}/series.npz, series.csv, metrics.json, episode.json, force.png", file=sys.stderr)
        if args.video:
            print(f"wrote {args.video} ({subscribers[0].frames} frames at 15 fps)", file=sys.stderr)
    if args.rerun:
        print(f"wrote {args.rerun} ({recorder.steps} steps; open it with forceu view {args.rerun})", file=sys.stderr)
    _report_failure(guarded, args, m["stop_reason"])
    return 0


def _print_summary(result, args: argparse.Namespace, task, subject: int, controller: str) -> None:
    """The episode's metrics: one JSON object with ``--json``, else three lines (outcome, force, safety)."""
    m = result.metrics
    if args.json:
        print(json.dumps(json_safe({**{k: m.get(k) for k in JSON_KEYS}, **m})))
        return
    print(f"{'SUCCESS' if result.success else 'FAILED'} ({m['stop_reason']}) task {task.id} {task.name}, "
          f"subject {subject} ({m['body_type']}), {args.policy} on {controller}: "
          f"{m['timesteps_run']} steps, {m['duration_s']:.1f} s simulated, {m['wall_s']:.1f} s wall")
    fm = m["force_mean_n"]
    if fm is not None:
        print(f"force in contact: mean {fm:.2f} N, std {m['force_std_n']:.2f} N, RMSE {m['force_rmse_n']:.2f} N"
              f" to {m['force_setpoint_n']:g} N, peak {m['force_peak_n']:.2f} N, in band "
              f"{100 * m['force_in_band_frac']:.0f} %")
    effective = m.get("force_setpoint_effective_mean_n")
    if effective is not None and effective < m["force_setpoint_n"] - 1e-9:  # the held-force governor's ceiling
        print(f"held-force ceiling: the force loop regulated {effective:.2f} N on the probe axis on average over the "
              f"hold (asked {m['force_setpoint_n']:g} N: |F| kept under the governor), hold RMSE to it "
              f"{m['force_hold_rmse_effective_n']:.2f} N")
    print(f"protective stops {m['protective_stops']}, interventions {m['interventions'] or 'none'}", flush=True)


def _report_failure(guarded: HoldOnFailure, args: argparse.Namespace, stop_reason: str) -> None:
    """Once the episode's outputs are out: raise PolicyFailedError if the policy failed mid-episode."""
    if guarded.failure is None:
        return
    written = [str(p) for p in (args.out, args.video) if p]
    raise PolicyFailedError(
        f"{args.policy} failed at policy call {guarded.failed_at_call}: {guarded.failure}\nthe robot held from "
        f"then to the end of the episode ({stop_reason}); the metrics above"
        + (f" and {', '.join(written)}" if written else "") + " cover the whole episode")
