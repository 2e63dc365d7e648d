"""Whether the learned share can tell task 5's slide: the twin's own candidates scored by the segmentation, still.

    python scripts/task5_slide_observable.py 0 1 2 3 4 5 6 7 8 9

Task 5's standard plane is the best of the twin's candidates (``twin.views.planes._kidney_candidates``: the hilum
landmark slid 0 or ±6 mm along the kidney's axis, approach angles -40 to 56° round it), ranked by the share of each
candidate's own unshadowed section that its label image shows (``best_window_index``). For each subject (protocol
subjects are refused) every candidate is rendered at 5 N, end-expiration, and its B-mode segmented; the learned
share (``ImageQuality.share``, the section counted against the atlas's, the ROI round the candidate's own target
point, exact registration: the most a scanner could know) ranks them too. A JSON line: the twin's slide and the
learned share's first-ranked slide [mm], how many candidates stand at the share's cap of 1, and per slide the best
learned share and the best twin share (visible / section).
"""

from __future__ import annotations

import json
import sys

import numpy as np

from controllers.perception.segmenter import ImageQuality
from scenarios.protocol.pools import refuse_protocol_subjects
from twin.anatomy.subjects import make_subject
from twin.breathing import Breathing
from twin.probe import DEFAULT_PROBE
from twin.spec import DEFAULT_US_SIZE
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views import atlas_plane
from twin.views.planes import best_window_index, pose_at_force, window_shares

TASK = 5
SLIDES_MM = (-6, 0, 6)


def rank(subject_id: int, iq: ImageQuality) -> dict:
    """The twin's and the learned share's slide of one subject."""
    subject = make_subject(subject_id)
    atlas = atlas_plane(TASK, subject.body_type)
    cands, seen, section = window_shares(subject, TASK)
    marks = subject.anatomy.landmarks
    slides = np.array([round(1e3 * float(marks["left_kidney_axis"] @ (target - marks["left_hilum"])))
                       for _, target, _ in cands])
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    learned = []
    for T, target, _ in cands:
        T5 = pose_at_force(subject, T, 5.0)
        learned.append(iq.share(iq.segmenter.segment(sim.render(T5, 5.0).bmode), TASK, atlas.T_torso_probe, T5, target))
    learned = np.array(learned)
    twin = seen / np.maximum(section, 1.0)
    return {"s": subject_id, "body": subject.body_type, "twin_slide_mm": int(slides[best_window_index(seen, section)]),
            "learned_slide_mm": int(slides[int(np.argmax(learned))]), "at_cap": int((learned >= 1.0).sum()),
            "learned_best": {str(k): round(float(learned[slides == k].max()), 3) for k in SLIDES_MM},
            "twin_best": {str(k): round(float(twin[slides == k].max()), 3) for k in SLIDES_MM}}


def main(argv: list[str]) -> None:
    subjects = [int(a) for a in argv]
    refuse_protocol_subjects(subjects, "scripts/task5_slide_observable.py")
    iq = ImageQuality()
    for s in subjects:
        print(json.dumps(rank(s, iq)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
