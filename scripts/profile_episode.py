"""Where one recorded episode's CPU goes: the episode run again as a sweep's worker runs it, timed by parts.

Reads one episode record of a sweep (``OUT/episodes/<arm>/<episode>.json``: its plan, policy and controller), builds
the policy and the world as a worker does (``scenarios.sweep.engine.episode_setup``, ``twin.world.process_world``),
runs a 1 s warm-up
episode on that world, then the episode: its real-time factor on this thread's CPU and whether its metrics equal
the record's (success, timesteps, forces: a profile of another episode than the recorded one says little). Then,
as asked, the same episode again under ``twin.profile.PartProfile`` (CPU ms per simulated second of the twin's
parts, the policy's ``infer``, and within the B-mode its label and picture passes) and/or ``cProfile``
(self and cumulative time; it inflates small calls, so read its shares of the large ones only). docs/twin.md,
"A VLA episode's CPU", has the figures this gave.

    PYTHONPATH=<clean worktree> python scripts/profile_episode.py \\
        out/quick-main-47cf8d8/episodes/<arm>/t1-slim-001.json --mode parts
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import sys
import time
from pathlib import Path

MODES = ("plain", "parts", "cprofile", "both")
COMPARED = ("timesteps", "force_mean_n", "force_hold_rmse_n", "force_peak_n")
# inside the default parts' B-mode ("B-mode/...": not counted again in the rest): its label pass and picture
EXTRA_PARTS = (("twin.ultrasound.simulator", "UltrasoundSimulator._label_image", "B-mode/label pass"),
               ("twin.ultrasound.simulator", "UltrasoundSimulator._form_image", "B-mode/picture"))


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring); a missing or unreadable record is refused by name."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("record", help="an episode record of a sweep (OUT/episodes/<arm>/<episode>.json)")
    p.add_argument("--mode", choices=MODES, default="parts")
    p.add_argument("--dump", help="cprofile: also write the raw statistics here (pstats format)")
    args = p.parse_args(argv)
    try:
        args.record_data = json.loads(Path(args.record).read_text())
        args.record_data["plan"], args.record_data["policy"], args.record_data["controller"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        p.error(f"{args.record} is not a sweep's episode record with a plan and a policy (and their controller) "
                f"({exc!r})")
    return args


def main(argv: list[str] | None = None) -> int:
    """Profile the episode; returns 0."""
    import cProfile
    import pstats

    from scenarios.protocol.model import EpisodePlan
    from scenarios.runner.episode import run_episode
    from scenarios.sweep.engine import episode_setup
    from twin.profile import DEFAULT_PARTS, PartProfile
    from twin.world import process_world

    args = parse(argv)
    record = args.record_data
    policy, _, spec = episode_setup(record["policy"], EpisodePlan.from_dict(record["plan"]))
    controller, world = record["controller"], process_world()

    def run():
        return run_episode(policy, spec, controller=controller, world=world)

    run_episode(policy, dataclasses.replace(spec, max_duration_s=1.0), controller=controller, world=world)
    start = time.thread_time()
    result = run()
    cpu, sim = time.thread_time() - start, result.metrics["duration_s"]
    same = result.success == record["success"] and all(result.metrics.get(k) == record["metrics"].get(k)
                                                       for k in COMPARED)
    print(f"success {result.success}, {result.metrics['timesteps']} steps, {sim:.2f} s simulated in {cpu:.2f} s of "
          f"CPU (real-time factor {sim / cpu:.2f}); the record's metrics {'equal' if same else 'DIFFER'}", flush=True)
    if args.mode in ("parts", "both"):
        with PartProfile(parts=list(DEFAULT_PARTS) + list(EXTRA_PARTS), extra=[(policy, "infer", "policy")]) as prof:
            run()
        for part, ms in sorted(prof.per_sim_second(sim).items(), key=lambda kv: -kv[1]):
            print(f"  {part:55s} {ms:8.1f} ms per simulated s {prof.calls.get(part, 0):8d} calls")
    if args.mode in ("cprofile", "both"):
        profiler = cProfile.Profile()
        profiler.enable()
        run()
        profiler.disable()
        text = io.StringIO()
        stats = pstats.Stats(profiler, stream=text)
        stats.sort_stats("tottime").print_stats(40)
        stats.sort_stats("cumulative").print_stats(60)
        print(f"cProfile: {stats.total_tt:.2f} s, {1e3 * stats.total_tt / sim:.1f} ms per simulated s")
        print(text.getvalue())
        if args.dump:
            profiler.dump_stats(args.dump)
    return 0


if __name__ == "__main__":
    sys.exit(main())
