"""Task 5's surveying labeller beside the default one, paired, on validation-pool task-5 episodes.

    python scripts/survey_labeller_validation.py 16 > logs/survey-labeller.jsonl

The episodes are the first ``N`` task-5 episodes of the stratified validation layout (``task5_validation_pair.
task5_episodes``) (validation pool 10-19, 160-199; never a protocol subject), each run by ``expert`` (the Markov
labeller) and ``expert-survey`` (``controllers.survey_labeller``) on the position controller, 90 s. One JSON line per
episode and policy (success, time to success, the survey's window scores and choice),
then a paired summary line. Lines already in ``--resume FILE`` are skipped.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from scenarios.policies.registry import default_controller, make_policy
from scenarios.runner.episode import run_episode
from task5_validation_pair import task5_episodes
from twin.world import process_world

POLICIES = ("expert", "expert-survey")


def _summary(rows: list[dict]) -> dict:
    by = {(r["i"], r["policy"]): r for r in rows}
    both = sorted({i for i, p in by if all((i, q) in by for q in POLICIES)})
    ok = {p: [by[(i, p)]["success"] for i in both] for p in POLICIES}
    t = {p: [by[(i, p)]["t_success_s"] for i in both if by[(i, p)]["success"]] for p in POLICIES}
    gains = sum(1 for a, b in zip(ok["expert"], ok["expert-survey"]) if b and not a)
    losses = sum(1 for a, b in zip(ok["expert"], ok["expert-survey"]) if a and not b)
    return {"summary": True, "episodes": len(both), **{f"success_{p}": int(sum(ok[p])) for p in POLICIES},
            "gains": gains, "losses": losses,
            **{f"t_success_median_s_{p}": float(np.median(t[p])) if t[p] else math.nan for p in POLICIES}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("n", type=int)
    p.add_argument("--resume", help="a JSON-lines file of this command whose episodes are skipped")
    args = p.parse_args()
    rows = []
    if args.resume:
        with open(args.resume) as f:
            rows = [json.loads(line) for line in f if line.startswith('{"i"')]
    done = {(r["i"], r["policy"]) for r in rows}
    policies = {name: make_policy(name) for name in POLICIES}
    for i, (_, ep) in enumerate(task5_episodes(args.n)):  # i: the episode's place among the task-5 ones
        for name, policy in policies.items():
            if (i, name) in done:
                continue
            t0 = time.perf_counter()
            r = run_episode(policy, ep, controller=default_controller(policy), world=process_world())
            steps = r.metrics.get("timesteps")
            row = {"i": i, "policy": name, "subject": ep.subject, "body": ep.body_type, "lying": ep.lying_position,
                   "direction": ep.start_direction, "seed": ep.seed, "success": bool(r.success),
                   "t_success_s": round(steps / 15.0, 2) if r.success and steps else None,
                   "stop": r.metrics.get("stop_reason"), "wall_s": round(time.perf_counter() - t0, 1)}
            if name == "expert-survey":
                row.update(survey_scores=[round(s, 3) for s in policy.scores], survey_chosen=policy.chosen)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps(_summary(rows)), flush=True)


if __name__ == "__main__":
    main()
