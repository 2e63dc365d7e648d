"""Print the checkpoints/README.md table from training runs: steps, wall time, threads, final loss, validation.

Usage: python scripts/presets_table.py RUNS_DIR PRESET [PRESET ...]
Reads RUNS_DIR/<preset>/summary.json (written by `forceu train --encoders`), train_log.jsonl and validation.jsonl.
"""

import json
import sys
from pathlib import Path


def row(run: Path) -> str:
    summary = json.loads((run / "summary.json").read_text())
    log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines() if line.strip()]
    last = log[-100:]
    loss = sum(r["action"] for r in last) / max(len(last), 1)
    validation = [json.loads(line) for line in (run / "validation.jsonl").read_text().splitlines() if line.strip()]
    val = ", ".join(f"{v['success']:.0%} @ {v['step']}" for v in validation)
    best = max(validation, key=lambda v: (v["success"], v["step"]))["step"] if validation else "-"
    wall = summary["seconds_per_step"] * summary["step"]
    return (f"| `{summary['preset']}` | {summary['step']} | {wall / 60:.1f} | {summary['threads']} | {loss:.3f} | "
            f"{val} | {best} |")


if __name__ == "__main__":
    root = Path(sys.argv[1])
    print("| preset | steps | wall [min] | threads | action loss (last 100 steps) | validation success | shipped step |")
    print("|---|---|---|---|---|---|---|")
    for name in sys.argv[2:]:
        print(row(root / name))
