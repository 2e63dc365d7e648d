"""Still sweeps of task 5's survey windows for the tilt estimate's design (issue 31; a diagnostic): per (subject, body
type) pair the atlas window swept ±2 cm and each ±40° window clear of the bed (``survey.survey_windows``) ±3 cm, 3 mm
apart, end-expiration, 5 N, exact registration, the segmented frames and poses saved (``.npz`` a pair) with the truth
(the plane's tilt off the subject's kidney axis about each window's array, ``fan``, and about its beam, ``yaw``, in the
search's convention: the plane is perpendicular at search parameters ``fan = -fan_truth``, ``yaw = -yaw_truth``), and
the atlas subject's own sweeps of the same windows once a body type (``atlas-BODY.npz``).

    PYTHONPATH=.:scripts python scripts/task5_tilt_frames.py 194:obese 10:obese --out out/a31t/frames

Truth is read to score estimates only. Refuses protocol subjects. About 10 CPU-s a pair.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

TASK = 5
ATLAS_M = np.arange(-0.02, 0.0201, 0.003)
WINDOW_M = np.arange(-0.03, 0.0301, 0.003)
PROTOCOL_SUBJECTS = set(range(101, 104)) | set(range(200, 245))


def windows_of(body: str) -> list[np.ndarray]:
    """The atlas window, then the survey's windows clear of the bed."""
    from controllers.scanners.survey import survey_windows
    from twin.views import atlas_plane

    T_atlas = atlas_plane(TASK, body).T_torso_probe
    return [T_atlas] + survey_windows(TASK, T_atlas)


def sweeps(subject, windows: list[np.ndarray], iq) -> dict:
    """Each window's frames: classes (W, N, H, W'), poses (W, N, 4, 4), elevations (W, N) (NaN-padded)."""
    from task5_failure_screen import renderer_of

    n = len(WINDOW_M)
    classes = np.zeros((len(windows), n) + (128, 128), np.uint8)
    poses = np.full((len(windows), n, 4, 4), np.nan)
    elevations = np.full((len(windows), n), np.nan)
    for w, T_window in enumerate(windows):
        render, _, _ = renderer_of(subject, T_window, iq)
        for i, dy in enumerate(ATLAS_M if w == 0 else WINDOW_M):
            T, cls, _, _ = render((float(dy), 0.0, 0.0, 0.0, 0.0))
            classes[w, i], poses[w, i], elevations[w, i] = cls, T, dy
    return {"classes": classes, "poses": poses, "elevations": elevations}


def truth(subject, windows: list[np.ndarray]) -> np.ndarray:
    """(W, 2): each window's (fan, yaw) tilt [deg] off the subject's kidney axis (the module docstring)."""
    e = subject.anatomy.landmarks["left_kidney_axis"]
    out = []
    for T in windows:
        x, n, z = T[:3, 0], T[:3, 1], T[:3, 2]
        e = e if e @ n > 0 else -e
        out.append((math.degrees(math.atan2(float(z @ (n - e)), float(n @ e))),
                    math.degrees(math.atan2(float(-x @ (n - e)), float(n @ e)))))
    return np.array(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="+", help="subject:body_type, e.g. 194:obese")
    parser.add_argument("--out", required=True, help="a folder")
    args = parser.parse_args(argv)
    from controllers.perception.segmenter import ImageQuality, atlas_for
    from twin.anatomy.subjects import make_subject

    iq = ImageQuality()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for pair in args.pairs:
        sid, body = pair.split(":")
        if int(sid) in PROTOCOL_SUBJECTS:
            raise SystemExit(f"subject {sid} belongs to a test protocol")
        windows = windows_of(body)
        atlas_file = out / f"atlas-{body}.npz"
        if not atlas_file.exists():
            _, atlas_subject = atlas_for(TASK, windows[0])
            np.savez_compressed(atlas_file, windows=np.array(windows), **sweeps(atlas_subject, windows, iq))
        subject = make_subject(int(sid), body)
        np.savez_compressed(out / f"{sid}-{body}.npz", windows=np.array(windows), truth=truth(subject, windows),
                            **sweeps(subject, windows, iq))
        print(pair, np.round(truth(subject, windows), 2).tolist(), flush=True)


if __name__ == "__main__":
    main()
