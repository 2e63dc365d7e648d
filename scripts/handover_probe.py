"""Hand-over probe: on validation-pool episodes, the learner scans until T seconds, then the privileged labeller
(``expert``) takes over (scenarios/policies/handover.py). Does the labeller get back to an acceptable held view from
the learner's drifted states, how fast, and where was the probe at the hand-over? A DAgger diagnostic (docs/vla.md,
"Hand-over: does the labeller recover from the learner's drifted states?").

    python scripts/handover_probe.py vla:checkpoints/forceu-vla+pool-dagger --indices 156,163 --at 0 30 60 \
        --out out/handover

Each (episode, T) record is appended to ``OUT/handover.jsonl`` as it ends (a killed run resumes; the key line names
the learner, the labeller, the clock, the layout and the code, ``git describe``, and a file of another key is
refused); each episode's per-call trace goes to ``OUT/traces/INDEX-T.json``. Validation subjects only: the layout
refuses protocol subjects.
"""

import argparse
import json
import sys
from pathlib import Path

from scenarios.dataset.selection import SelectionError, code_version
from scenarios.policies.handover import CLOCKS, HandOver, after_handover, before_handover
from scenarios.protocol.collection import parse_index_list
from twin.errors import ForceuError
from twin.io import atomic_write_json


def run_one(learner, labeller, episode, at_s: float, clock: str) -> tuple[dict, list]:
    """One hand-over episode: (its record, its trace)."""
    from scenarios.policies.registry import default_controller
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    policy = HandOver(learner, labeller, at_s, clock)
    result = run_episode(policy, episode, controller=default_controller(learner), world=process_world())
    m = result.metrics
    duration = float(m.get("duration_s", float("nan")))
    record = {"task": episode.task, "subject": episode.subject, "lying": episode.lying_position, "at_s": at_s,
              "success": bool(result.success), "duration_s": duration, "stop_reason": result.stop_reason,
              "force_peak_n": float(m.get("force_peak_n", float("nan"))),
              "force_in_band_frac": float(m.get("force_in_band_frac", float("nan"))),
              "handed_over": policy.handed_over, "handover": policy.handover,
              "labeller_s": round(duration - policy.handover["t_s"], 3) if policy.handed_over and result.success
              else None, **after_handover(policy.trace)}
    return record, policy.trace


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("learner", help="the learner, e.g. vla:checkpoints/forceu-vla+pool-dagger")
    parser.add_argument("--labeller", default="expert", help="the privileged policy that takes over")
    parser.add_argument("--indices", required=True, help="validation episodes of the layout, e.g. 156,163,186")
    parser.add_argument("--at", type=float, nargs="+", required=True, help="hand-over times T [s] (0: the labeller "
                        "from the start)")
    parser.add_argument("--clock", choices=CLOCKS, default="time", help="T counts episode time or time in contact")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--layout", default="stratified")
    parser.add_argument("--out", required=True)
    parser.add_argument("--table", action="store_true", help="run nothing: print the table of OUT's records")
    args = parser.parse_args(argv)
    try:
        return _table(Path(args.out)) if args.table else _run(args)
    except (ForceuError, OSError, KeyError, IndexError, ValueError) as exc:
        print(f"handover_probe: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from scenarios.dataset.validation import validation_episodes
    from scenarios.policies.registry import make_policy

    indices = parse_index_list(args.indices, what="episode")
    episodes = validation_episodes(args.episodes, args.layout, None)
    bad = [i for i in indices if not 0 <= i < len(episodes)]
    if bad:
        raise SelectionError(f"episode indices {bad}: the {args.layout} layout has episodes 0-{len(episodes) - 1}")
    out = Path(args.out)
    (out / "traces").mkdir(parents=True, exist_ok=True)
    file = out / "handover.jsonl"
    key = {"learner": args.learner, "labeller": args.labeller, "clock": args.clock, "episodes": args.episodes,
           "layout": args.layout, "code": code_version()}
    lines = file.read_text().splitlines() if file.is_file() else []
    if lines and json.loads(lines[0]) != key:
        raise SelectionError(f"{file} holds another run ({lines[0]}); this one is {json.dumps(key)}: "
                             "give another --out")
    if not lines:
        file.write_text(json.dumps(key) + "\n")
    done = set()
    for line in lines[1:]:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a kill
            continue
        done.add((record["index"], record["at_s"]))
    learner, labeller = make_policy(args.learner), make_policy(args.labeller)
    for index in indices:
        for at_s in args.at:
            if (index, at_s) in done:
                continue
            record, trace = run_one(learner, labeller, episodes[index], at_s, args.clock)
            atomic_write_json(out / "traces" / f"{index}-{at_s:g}.json", trace)
            with file.open("a") as stream:
                stream.write(json.dumps({"index": index, **record}) + "\n")
            print(json.dumps({"index": index, **{k: record[k] for k in ("at_s", "success", "duration_s")}}),
                  flush=True)
    return 0


def _table(out: Path) -> int:
    """Print OUT's records as a markdown table (one row per episode and hand-over time)."""
    lines = (out / "handover.jsonl").read_text().splitlines()
    print(f"code {json.loads(lines[0])['code']}")
    print("| episode | task | T [s] | success | at hand-over: goal lateral [mm] / angle [deg] | visible / offset [mm] "
          "| labeller: first ok / success after T [s] | learner before T: ok calls / longest ok [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for line in lines[1:]:
        r = json.loads(line)
        h = r["handover"] or {}
        trace = json.loads((out / "traces" / f"{r['index']}-{r['at_s']:g}.json").read_text())
        mine = before_handover(trace)
        first_ok = None if r["first_ok_s"] is None or not h else round(r["first_ok_s"] - h["t_s"], 2)
        ok = "—" if mine["ok_share"] is None else f"{mine['ok_share']:.0%} / {mine['longest_ok_s']:.2f}"
        success = f"{'yes' if r['success'] else 'no'} {r['duration_s']:.1f} s"
        dash = lambda v: "—" if v is None else v  # noqa: E731
        offset = round(1e3 * h["offset_err_m"], 1) if h else None
        print(f"| {r['index']} | {r['task']} | {r['at_s']:g} | {success} "
              f"| {dash(h.get('goal_lateral_mm'))} / {dash(h.get('goal_deg'))} | {dash(h.get('visible_frac'))} / "
              f"{dash(offset)} | {dash(first_ok)} / {dash(r['labeller_s'])} | {ok} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
