"""Still check of the learned scanner's tilt estimate (``tilt=depth``; controllers.perception.kidney_axis) on
validation or fresh (subject, body type) pairs (issue 31): the atlas window swept in elevation (±2 cm as the survey's
first sweep, 3 mm apart, end-expiration, 5 N, exact registration), the estimate of the plane's tilt about the array
against the truth (the angle between the plane's normal and the subject's kidney axis, its part about the array), and
the criterion's angle at the window as it is and as ``tilt=depth`` turns it.

    PYTHONPATH=.:scripts python scripts/task5_tilt_still.py 194:obese 185:obese 10:slim --out logs/a31/still.jsonl

Truth is read to score the estimate only. Refuses protocol subjects.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

TASK = 5
ELEVATIONS_M = np.arange(-0.02, 0.0201, 0.003)
PROTOCOL_SUBJECTS = set(range(101, 104)) | set(range(200, 245))


def angle_deg(n: np.ndarray, e: np.ndarray) -> float:
    """The criterion's angle [deg] between a plane normal and the kidney's axis."""
    return math.degrees(math.acos(min(1.0, abs(float(n @ e)))))


def pair_line(subject_id: int, body: str, iq) -> dict:
    """One pair's sweep, estimate and angles (the module docstring)."""
    from task5_failure_screen import renderer_of

    from controllers.perception.kidney_axis import atlas_depth_slope, depth_slope, fan_tilt
    from controllers.scanners.tilt import MAX_TILT_RAD, MIN_TILT_RAD, turned_window
    from twin.anatomy.subjects import make_subject
    from twin.views import atlas_plane

    subject = make_subject(subject_id, body)
    T_atlas = atlas_plane(TASK, body).T_torso_probe
    render, _, _ = renderer_of(subject, T_atlas, iq)
    frames = [render((float(dy), 0.0, 0.0, 0.0, 0.0))[1::-1] for dy in ELEVATIONS_M]
    e = subject.anatomy.landmarks["left_kidney_axis"]
    n = T_atlas[:3, 1]
    e = e if e @ n > 0 else -e
    truth_fan = math.degrees(math.atan2(float(T_atlas[:3, 2] @ (n - e)), float(n @ e)))
    slope = depth_slope(frames, T_atlas)
    atlas = atlas_depth_slope(TASK, T_atlas, T_atlas, iq.segmenter, 0.02)
    fan = math.nan if slope is None else fan_tilt(slope, atlas)
    turned = T_atlas
    if not math.isnan(fan) and abs(fan) >= MIN_TILT_RAD:
        turned = turned_window(T_atlas, 0.0, frames, float(np.clip(fan, -MAX_TILT_RAD, MAX_TILT_RAD)))
    return {"subject": subject_id, "body": body, "angle_deg": round(angle_deg(n, e), 2),
            "fan_truth_deg": round(truth_fan, 2), "fan_estimate_deg": round(math.degrees(fan), 2),
            "slope": slope, "atlas_slope": atlas, "angle_turned_deg": round(angle_deg(turned[:3, 1], e), 2)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="+", help="subject:body_type, e.g. 194:obese")
    parser.add_argument("--out", required=True, help="JSON lines, one per pair")
    args = parser.parse_args(argv)
    from controllers.perception.segmenter import ImageQuality

    iq = ImageQuality()
    with open(args.out, "a") as out:
        for pair in args.pairs:
            sid, body = pair.split(":")
            if int(sid) in PROTOCOL_SUBJECTS:
                raise SystemExit(f"subject {sid} belongs to a test protocol")
            line = pair_line(int(sid), body, iq)
            print(json.dumps(line), flush=True)
            out.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
