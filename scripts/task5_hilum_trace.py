"""Trace the learned task-5 scanner's hilum estimate through one episode: what each sweep frame shows.

    python scripts/task5_hilum_trace.py "hybrid?perception=learned&hilum=plane" "[15,5,0,2]" 40

Spec and seed as ``scripts/task5_episodes.py``. One JSON line per sweep frame (the frames ``HilumEstimate.add``
sees): the step (the latest the subscribers saw), the window (0: the atlas's, then the survey's in turn; the wide
sweep after the survey is numbered after them), the vessel and kidney pixels of the class image, the hilum pixels
(``hilum_pixels``) and those kept within ``SEARCH_RADIUS_M`` of the atlas hilum, the nearest hilum pixel's distance
from the atlas hilum [mm], and the oracle's view at that step (visible share, offset [mm] from the subject's own
hilum: the step's plane quality, truth, for the measurement only); then a summary line. Refuses protocol subjects.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from controllers.perception import hilum as H
from scenarios.policies.registry import default_controller, make_policy
from scenarios.protocol.pools import refuse_protocol_subjects
from scenarios.runner.episode import EpisodeSpec, run_episode
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.world import process_world

LYING = ("nominal", "higher", "lower")
BODIES = ("slim", "normal", "obese")


def main(argv: list[str]) -> None:
    name, (subject, direction, lying, body), limit_s = argv[0], json.loads(argv[1]), float(argv[2])
    refuse_protocol_subjects([subject], "scripts/task5_hilum_trace.py")
    policy = make_policy(name)
    frames: list[dict] = []
    last: dict = {}  # the latest step's oracle view (a subscriber), for the frame the scanner is scoring
    add = H.HilumEstimate.add

    def traced_add(est: H.HilumEstimate, classes: np.ndarray, T_torso_probe: np.ndarray) -> int:
        rows, cols = H.hilum_pixels(classes)
        near = None
        if rows.size:
            pts = H.pixel_points(ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes))), rows, cols, T_torso_probe)
            near = round(1e3 * float(np.linalg.norm(pts - est.atlas_hilum, axis=1).min()), 1)
        kept = add(est, classes, T_torso_probe)
        frames.append(dict(**last, window=len(policy.swept), vessel=int((classes == H.VESSEL_CLASS).sum()),
                           kidney=int((classes == H.KIDNEY_CLASS).sum()), hilum=int(rows.size), kept=kept,
                           nearest_mm=near))
        return kept

    class OracleView:
        def on_step(self, step) -> None:
            last.update(step=step.step, vis=round(float(step.quality["visible_frac"]), 2),
                        off_mm=round(1e3 * float(step.quality["offset_err_m"]), 1))

    H.HilumEstimate.add = traced_add
    spec = EpisodeSpec(task=5, subject=subject, seed=1000 + subject * 10 + direction, start_direction=direction,
                       lying_position=LYING[lying], max_duration_s=limit_s,
                       body_type=BODIES[body] if body >= 0 else None)
    r = run_episode(policy, spec, controller=default_controller(policy), world=process_world(),
                    subscribers=[OracleView()])
    for f in frames:
        print(json.dumps(f))
    print(json.dumps({"name": name, "spec": [subject, direction, lying, body], "succ": bool(r.success),
                      "windows_swept": len(policy.swept), "sweep_frames": len(frames),
                      "frames_with_hilum": sum(f["hilum"] > 0 for f in frames),
                      "hilum_points": sum(f["hilum"] for f in frames), "kept": sum(f["kept"] for f in frames),
                      "min_points": H.MIN_POINTS}))


if __name__ == "__main__":
    main(sys.argv[1:])
