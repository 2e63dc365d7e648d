"""The safety target of a fast press: ``PressAlongProbeZ`` at every step size, in one process, on subjects no part of
the project uses (docs/control.md, "Safety evaluation").

Each episode is what ``forceu run --policy "scenarios.policies.examples:PressAlongProbeZ?step_m=0.00K" --task T
--subject S --max-duration 8`` runs (position control, seed 0), here in-process with one world. Per episode it
records the largest true tissue force, the largest F/T force magnitude, the latency from the first F/T reading
whose magnitude reached the 25 N hard limit to the protective stop (None without such a reading), and what the
servo did where the supervisor began and ended overriding (``lurch``: ``scripts/safety_lurch.py``). Lines of JSON
go to ``--out`` as the episodes finish, so a killed run keeps what it measured and ``--resume`` skips those.

Usage (about 4 s of CPU per episode; start it niced in the background):
    python scripts/safety_press.py --out logs/safety-press.jsonl --steps-mm 1-10 --tasks 1-5 --subjects 400-419
    python scripts/safety_press.py --out logs/safety-press.jsonl --per-cell 3      # 3 subjects per (step, task)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from result_lines import ResultLines
from safety_lurch import LurchWatch, figures
from scenarios.protocol.collection import parse_index_list
from twin.spec import HARD_FORCE_LIMIT_N, SIM_DT


class ReadingWatch:
    """The largest F/T force magnitude and the first tick (episode time) it reached the hard limit."""

    def __init__(self):
        self.peak_n, self.breach_s, self.t0 = 0.0, None, None

    def after_tick(self, world) -> None:
        if self.t0 is None:
            self.t0 = world.t_s - SIM_DT  # the episode's clock starts at the first tick's state (MetricsLog's t0)
        fx, fy, fz = (float(x) for x in world.ft.reading[:3])
        magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
        self.peak_n = max(self.peak_n, magnitude)
        if self.breach_s is None and magnitude >= HARD_FORCE_LIMIT_N:
            self.breach_s = world.t_s - self.t0  # the supervisor sees this reading at the next tick's state


def plan(steps_mm: list[int], tasks: list[int], subjects: list[int], per_cell: int | None) -> list[tuple]:
    """(step_mm, task, subject) of every episode; with ``per_cell`` the subjects rotate so each (step, task) cell
    gets ``per_cell`` of them and every subject is used about equally often."""
    cells = [(s, t) for s in steps_mm for t in tasks]
    if per_cell is None:
        return [(s, t, subject) for s, t in cells for subject in subjects]
    return [(s, t, subjects[(i * per_cell + j) % len(subjects)]) for i, (s, t) in enumerate(cells)
            for j in range(per_cell)]


def run_one(step_mm: int, task: int, subject: int, held_force: bool | None = None) -> dict:
    """One press episode's safety figures (``held_force``: the governor on / off; None: the runner's default)."""
    from scenarios.policies.examples import PressAlongProbeZ
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    watch = ReadingWatch()
    wall0 = time.process_time()
    spec = EpisodeSpec(task=task, subject=subject, max_duration_s=8.0, held_force=held_force)
    world = process_world()
    with LurchWatch(world) as lurch:
        result = run_episode(PressAlongProbeZ(step_m=step_mm * 1e-3), spec, controller="position", world=world,
                             subscribers=[watch])
    m = result.metrics
    stop = m["protective_stop_s"]
    latency = None if watch.breach_s is None or stop is None else 1e3 * (stop - watch.breach_s)
    return {"step_mm": step_mm, "task": task, "subject": subject, "body_type": m["body_type"],
            "true_force_peak_n": m["contact_force_peak_n"], "ft_magnitude_peak_n": watch.peak_n,
            "reading_breach_s": watch.breach_s, "protective_stop_s": stop, "reading_to_stop_ms": latency,
            "unstopped_reading_breach": watch.breach_s is not None and stop is None,
            "true_breach_to_stop_ms": m["breach_to_stop_ms"], "stop_reason": m["stop_reason"],
            "interventions": m["interventions"], "lurch": figures(lurch.rows), "cpu_s": time.process_time() - wall0}


def summary(rows: list[dict]) -> dict:
    """The target's figures over the episodes run."""
    latencies = [r["reading_to_stop_ms"] for r in rows if r["reading_to_stop_ms"] is not None]
    worst = max(rows, key=lambda r: r["true_force_peak_n"])
    return {"episodes": len(rows), "true_force_peak_n": worst["true_force_peak_n"],
            "worst": {k: worst[k] for k in ("step_mm", "task", "subject", "body_type")},
            "true_force_at_or_above_25n": sum(r["true_force_peak_n"] >= HARD_FORCE_LIMIT_N for r in rows),
            "ft_magnitude_peak_n": max(r["ft_magnitude_peak_n"] for r in rows),
            "reading_breaches": sum(r["reading_breach_s"] is not None for r in rows),
            "reading_to_stop_ms_max": max(latencies) if latencies else None,
            "unstopped_reading_breaches": sum(r["unstopped_reading_breach"] for r in rows),
            "protective_stops": sum(r["protective_stop_s"] is not None for r in rows),
            "peak_by_step_mm": {s: max(r["true_force_peak_n"] for r in rows if r["step_mm"] == s)
                                for s in sorted({r["step_mm"] for r in rows})},
            "cpu_s": sum(r["cpu_s"] for r in rows)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON lines, one per episode")
    parser.add_argument("--steps-mm", default="1-10", help="step sizes [mm per 15 Hz step], e.g. 1-10")
    parser.add_argument("--tasks", default="1-5")
    parser.add_argument("--subjects", default="400-419", help="the safety-evaluation subjects (docs/control.md)")
    parser.add_argument("--per-cell", type=int, help="subjects per (step, task) cell, rotating (default: all)")
    parser.add_argument("--resume", action="store_true", help="keep --out's episodes and run the rest")
    parser.add_argument("--held-force", choices=("on", "off"), help="the held-force governor (default: the runner's)")
    args = parser.parse_args(argv)
    episodes = plan(parse_index_list(args.steps_mm), parse_index_list(args.tasks), parse_index_list(args.subjects),
                    args.per_cell)
    lines = ResultLines(args.out, key=lambda r: (r["step_mm"], r["task"], r["subject"]), resume=args.resume)
    for k, (step_mm, task, subject) in enumerate(episodes):
        if (step_mm, task, subject) in lines.done:
            continue
        row = run_one(step_mm, task, subject, None if args.held_force is None else args.held_force == "on")
        lines.append(row)
        print(f"[{k + 1}/{len(episodes)}] {step_mm} mm task {task} subject {subject}: true "
              f"{row['true_force_peak_n']:.1f} N, F/T {row['ft_magnitude_peak_n']:.1f} N", flush=True)
    print(json.dumps(summary(lines.rows), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
