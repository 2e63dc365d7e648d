"""What a view-input checkpoint sees and does at each chunk of chosen stratified-layout episodes (issue 32;
docs/results/view-input/): per chunk request its six view numbers (``vla.view_input``), the privileged plane quality
it is given but does not read (``ok``: the view acceptable by the task's criterion) and the lateral slide of the two
steps it executes; per episode the hold share where the view is acceptable and the numbers there. A diagnostic.

    cd /tmp/wt-c32 && PYTHONPATH=/tmp/wt-c32 bash $MAIN/scripts/view_input.sh probe   # 66, 69, 183
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# the code is the tree on PYTHONPATH (the record's, patched), never this script's checkout: no sys.path entry here;
# the kernels are set by the caller (scripts/view_input.sh probe exports them)

HOLD_MM = 0.05  # a step sliding less than this is a hold (the survey-hold offline check's threshold)


def episode_summary(rows: list[dict]) -> dict:
    """Per episode: chunks, acceptable chunks, the hold share on and off them, the score there, the longest run of
    acceptable chunks."""
    import numpy as np

    ok = np.array([r["ok"] for r in rows], bool)
    hold = np.array([r["slide_mm"] < HOLD_MM for r in rows], bool)
    skin = np.array([r["on_skin"] for r in rows], bool)
    score = np.array([r["view"][0] for r in rows])
    run = best = 0
    for o in ok:
        run = run + 1 if o else 0
        best = max(best, run)
    pick = lambda m, x: float(np.median(x[m])) if m.any() else None  # noqa: E731
    return {"chunks": len(rows), "on_skin": int(skin.sum()), "acceptable": int(ok.sum()),
            "longest_acceptable_chunks": best,
            "hold_share_acceptable": float(hold[ok].mean()) if ok.any() else None,
            "hold_share_on_skin_not_acceptable": float(hold[skin & ~ok].mean()) if (skin & ~ok).any() else None,
            "score_median_acceptable": pick(ok, score), "score_median_on_skin_not_acceptable": pick(skin & ~ok, score),
            "located_share": float(np.mean([r["view"][2] for r in rows]))}


def main(argv=None) -> int:
    """Run the episodes, log every chunk, write OUT/chunks.jsonl and OUT/summary.json."""
    import numpy as np

    import scenarios.dataset.selection as S
    from scenarios.dataset.validation import validation_episodes
    from vla import view_input as V
    from vla.policy import VLAPolicy

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policy")
    p.add_argument("--indices", required=True)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    update, infer = V.EpisodeView.update, VLAPolicy.infer

    def logged_update(self, obs, context=None):
        numbers = update(self, obs, context)
        rows.append({"view": [round(float(x), 4) for x in numbers], "on_skin": V.on_skin(obs["observation/force"])})
        return numbers

    def logged_infer(self, obs):  # the full observation (update sees the public one)
        result = infer(self, obs)
        q = obs.get("privileged/plane_quality", {})
        rows[-1].update(ok=bool(q.get("ok", False)), visible_frac=float(q.get("visible_frac", float("nan"))),
                        slide_mm=float(1e3 * np.linalg.norm(result["actions"][:2, :2], axis=1).mean()))
        return result

    V.EpisodeView.update, VLAPolicy.infer = logged_update, logged_infer
    summary = {}
    episodes = validation_episodes(200, "stratified")
    with (out / "chunks.jsonl").open("w") as fh:
        for i in [int(x) for x in args.indices.split(",")]:
            rows.clear()
            c0 = time.process_time()
            record = S.episode_record(args.policy, episodes[i])
            for k, r in enumerate(rows):
                fh.write(json.dumps({"index": i, "chunk": k, **r}) + "\n")
            summary[i] = {**record, **episode_summary(rows), "cpu_s": round(time.process_time() - c0, 1)}
            print(json.dumps({"index": i, **summary[i]}), flush=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
