"""``forceu demo``: a short demonstration episode — the probe approaches the abdomen, presses to 5 N, and the
side and wrist cameras and a force plot are saved. Needs only the twin (no policy, no anatomy beyond the skin)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``forceu demo``."""
    parser.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    parser.add_argument("--subject", type=int, default=0, help="subject id (default 0)")
    parser.add_argument("--force", type=float, default=5.0, help="force to press with [N] (default 5)")
    parser.add_argument("--seed", type=int, default=0)


def main(args: argparse.Namespace) -> int:
    """Run the demonstration and write side.png, wrist.png, force.png and demo.json."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from scenarios.commands.checks import check_int, check_number, check_output_dir, check_subject
    from twin.body import skin_pose
    from twin.spec import HARD_FORCE_LIMIT_N
    from twin.world import ScannerWorld

    check_subject("--subject", args.subject)
    check_number("--force", args.force, 0.0, HARD_FORCE_LIMIT_N, "N (the twin's hard force limit)")
    check_int("--seed", args.seed, 0)
    check_output_dir("--out", args.out)
    out = Path(args.out)
    world = ScannerWorld()
    world.reset(seed=args.seed, subject=args.subject, breathing="none")  # position control cannot follow breathing
    target = skin_pose(world.subject.shape, 0.06, 0.15)
    start = target.copy()
    start[:3, 3] -= 0.04 * target[:3, 2]  # 4 cm above the skin along the probe axis
    world.place_probe(start, 0.0)
    q_start = world.q.copy()
    depth = world.subject.tissue.indentation_for(args.force)
    goal = target.copy()
    goal[:3, 3] += depth * target[:3, 2]
    q_goal = world.ik_torso(goal, q0=q_start).q
    t, force = [], []
    n_ticks = 1500  # 3 s: 2 s approach and press (smooth-step), 1 s hold
    for k in range(n_ticks):
        s = min(1.0, k / 1000)
        s = s * s * (3 - 2 * s)
        world.command(q=q_start + s * (q_goal - q_start))
        world.step()
        t.append(world.t_s)
        force.append(world.robot_state().normal_force_n)
    Image.fromarray(world.render_camera("side", (480, 640))).save(out / "side.png")
    Image.fromarray(world.render_camera("wrist", (240, 320))).save(out / "wrist.png")
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(t, force, lw=1)
    ax.axhspan(3, 8, color="g", alpha=0.1, label="stable contact 3–8 N")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("FT 300-S normal force [N]")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "force.png", dpi=120)
    summary = {"subject": args.subject, "body_type": world.subject.body_type,
               "final_force_n": float(np.mean(force[-100:])), "target_force_n": args.force,
               "files": ["side.png", "wrist.png", "force.png"]}
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    world.close()
    return 0
