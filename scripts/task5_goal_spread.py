"""Where task 5's labeller goal lies from the atlas plane, and how much of it the subject's hilum explains
(issue 32, the view-feature label fit). Reads the teacher targets of ``docs/results/atlas/atlas.json``.

    python scripts/task5_goal_spread.py [--subjects 0-9,20-99,104-153]

Per subject (its body type's row): the goal's position in the atlas frame [mm] and its rotation from the atlas
plane [deg], the part of that rotation about the plane's normal (the probe's y axis: task 5's approach angle
about the kidney's axis, ``twin.views.planes._kidney_candidates``' ``psi``, chosen by the acoustic window), and
how far the subject's own hilum lies from the atlas's [mm]; then medians and quartiles.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def spread(rows: list[dict]) -> np.ndarray:
    """(n, 4): goal distance from the atlas origin [mm], goal rotation [deg], its part about the atlas normal
    [deg, signed], the subject's hilum's distance from the atlas hilum [mm]."""
    from twin.anatomy import make_subject
    from twin.spec import pose_log
    from twin.views.planes import atlas_plane

    out = []
    for r in rows:
        plane = atlas_plane(5, r["body_type"])
        rel = pose_log(np.linalg.inv(plane.T_torso_probe) @ np.asarray(r["T_target"], float))
        hilum = make_subject(int(r["subject"]), r["body_type"]).anatomy.landmarks["left_hilum"]
        out.append([1e3 * np.linalg.norm(np.asarray(r["T_target"])[:3, 3] - plane.T_torso_probe[:3, 3]),
                    np.degrees(np.linalg.norm(rel[3:])), np.degrees(rel[4]),
                    1e3 * np.linalg.norm(np.asarray(hilum) - plane.target_point)])
    return np.array(out)


def _range(values: np.ndarray) -> str:
    return f"{values.min():.1f} to {values.max():.1f}" if len(values) else "none"


def main(argv=None) -> int:
    """Print the per-subject spread and its summary."""
    from scenarios.protocol.collection import parse_index_list

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--subjects", default="0-9,20-99,104-153", help="subject ids (default: the training pool)")
    p.add_argument("--atlas", default=str(ROOT / "docs" / "results" / "atlas" / "atlas.json"))
    args = p.parse_args(argv)
    wanted = set(parse_index_list(args.subjects, what="subject"))
    rows = [r for r in json.loads(Path(args.atlas).read_text())["rows"] if r["task"] == 5 and r["subject"] in wanted]
    if not rows:
        raise SystemExit(f"task5_goal_spread: no task-5 rows of subjects {args.subjects} in {args.atlas}")
    s = spread(rows)
    names = ("goal from the atlas origin [mm]", "goal rotation [deg]", "about the plane normal [deg]",
             "hilum from the atlas hilum [mm]")
    print(f"{len(rows)} task-5 subjects")
    for j, name in enumerate(names):
        col = np.abs(s[:, j]) if j == 2 else s[:, j]
        q = np.percentile(col, [25, 50, 75, 90])
        print(f"{name}: |.| quartiles {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f}, 90th {q[3]:.1f}")
    about = s[:, 2]
    rest = np.abs(about) <= 20.0
    print(f"rotation about the normal: {int((about > 20).sum())} above +20 deg (range {_range(about[about > 20])}), "
          f"{int((about < -20).sum())} below -20 deg (range {_range(about[about < -20])}), the other "
          f"{int(rest.sum())} within {np.abs(about[rest]).max() if rest.any() else float('nan'):.1f} deg")
    far = s[:, 0] > 20.0
    print(f"goal > 20 mm from the atlas origin: {far.sum()} of {len(s)}; their hilum shift median "
          f"{np.median(s[far, 3]) if far.any() else float('nan'):.1f} mm, |rotation about the normal| median "
          f"{np.median(np.abs(s[far, 2])) if far.any() else float('nan'):.1f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
