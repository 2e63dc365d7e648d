"""``forceu bench``: the project's speed figures, each measured side by side in one run.

Sections come from the package that owns each hot path; a section whose package is not installed is reported
as skipped with the reason. Speed targets live here, never in timed tests (shared machines are noisy).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

SECTIONS = {
    "tick": ("twin.bench", "bench_tick"),
    "setup": ("twin.bench", "bench_setup"),
    "cameras": ("twin.bench", "bench_cameras"),
    "kinematics": ("twin.bench", "bench_kinematics"),
    "ultrasound": ("twin.views.bench", "time_render"),
    "control": ("controllers.bench", "run_all"),
    "vla": ("vla.bench", "time_inference"),
    "segmentation": ("controllers.perception.bench", "time_segmentation"),
    "episode": ("scenarios.runner.bench", "bench_episodes"),
    "stacks": ("scenarios.runner.stacks_bench", "bench_stacks"),  # FORCEU_TICK python vs compiled
    "lockstep": ("scenarios.runner.lockstep_bench", "bench_lockstep"),  # N VLA episodes single vs lockstep
    "sweep": ("scenarios.sweep.bench", "bench_sweep"),  # a worker's VLA episodes: kept policy vs built per episode
}


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``forceu bench``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", nargs="+", choices=sorted(SECTIONS), metavar="SECTION",
                        help=f"run only these sections (of: {', '.join(SECTIONS)})")


def run_sections(names) -> dict:
    """Run the named sections and return {section: figures or {"skipped": reason}}."""
    from twin.errors import ForceuError
    from twin.io import load_attr

    results = {}
    for name in names:
        module_name, fn_name = SECTIONS[name]
        start = time.perf_counter()
        try:
            fn = load_attr(f"{module_name}:{fn_name}", f"bench section {name!r}")
        except ForceuError as exc:
            results[name] = {"skipped": str(exc)}
            continue
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        results[name] = fn()
        results[name]["section_s"] = round(time.perf_counter() - start, 2)
    return results


def main(args: argparse.Namespace) -> int:
    """Run the benchmark and print the figures."""
    names = args.only or list(SECTIONS)
    results = {"machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
               **run_sections(names)}
    if args.json:
        print(json.dumps(results, indent=2, default=float))
        return 0
    for section, figures in results.items():
        print(f"{section}:")
        for key, value in figures.items():
            print(f"  {key:32s} {value:.4g}" if isinstance(value, float) else f"  {key:32s} {value}")
    return 0
