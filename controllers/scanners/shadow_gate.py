"""The learned task-5 survey's shadow gate (``shadow=``): a window that scores well but is part-shadowed does not end it.

The survey (controllers.scanners.survey) stops at the first window whose best elevation bin scores ``GOOD_WINDOW``
of the section. The learned share divides the segmented kidney by the *atlas* subject's section and is capped at 1,
and on most validation subjects the subject's own section is 1.1-1.5 times the atlas's (still views of validation
subjects 10-19 and 160-199, ``scripts/task5_shadow_design.py``), so a window where a rib hides half of the section
still reads 0.75-1.00 and ends the survey: every test-set failure of the learned scanners swept that one window and
dwelt there with 0.36-0.56 of the section visible (docs/results/task5-learned-diagnosis/). ``shadow=gate`` lets the
window end the survey only where, over the best bin's frames, the segmented section in view is on average at least
``SHADOW_GATE`` of the section the image suggests (``controllers.perception.shadow.visible_ratio``: the segmented
kidney plus its estimated continuation under dark columns); else the next window is swept, and the best-scored
window is chosen as before. Only the B-mode frames and the segmentation are read. ``off``: the survey as before.
"""

from __future__ import annotations

import numpy as np

from controllers.perception.shadow import dark_mask, hidden_pixels, visible_ratio  # noqa: F401 (dark_mask: search)

SHADOWS = ("gate", "off")
# the gate's level: on still views of 70 validation (subject, body type) pairs, gating the atlas window's stop at 0.8
# put the search in a window whose best view is acceptable on 61 of 70 against 59 without (15 obese, 167 obese), at
# 9 more surveys; 0.7-0.75 gained one (scripts/task5_shadow_design.py, docs/control.md)
SHADOW_GATE = 0.8
DEFAULT_LEARNED_SHADOW = "off"


def default_shadow(perception: str) -> str:
    """``DEFAULT_LEARNED_SHADOW`` for ``perception="learned"``, ``off`` for the oracle (which reads the truth)."""
    return DEFAULT_LEARNED_SHADOW if perception == "learned" else "off"


def check_shadow(shadow: str, perception: str) -> str:
    """``shadow`` if one of ``SHADOWS`` (``gate`` with ``perception="learned"`` only), else a ValueError naming them."""
    if shadow not in SHADOWS or (shadow == "gate" and perception != "learned"):
        raise ValueError(f"shadow must be one of {', '.join(SHADOWS)} (gate with perception=learned only), got "
                         f"{shadow!r} with perception={perception!r}")
    return shadow


def frame_ratio(classes: np.ndarray, T_torso_probe: np.ndarray, dark: np.ndarray, task_id: int,
                T_atlas: np.ndarray, centre: np.ndarray | None = None) -> float:
    """The share of a segmented frame's section in view (within the task's ROI round ``centre``, default the atlas
    hilum) that its dark columns do not hide: ``visible_ratio`` of the segmented kidney and ``hidden_pixels``."""
    from controllers.perception.classes import task_classes
    from controllers.perception.segmenter import atlas_for
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.geometry import ImageGeometry
    from twin.views.planes import target_labels, target_section_mask

    plane, _ = atlas_for(task_id, T_atlas)
    point = plane.target_point if centre is None else np.asarray(centre, float)
    geometry = ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes)))
    kidney = np.array(task_classes(target_labels(task_id)))
    T = np.asarray(T_torso_probe, float)
    seen = target_section_mask(classes, kidney, geometry, T, point, plane.tolerance.roi_m)
    hidden = hidden_pixels(np.isin(classes, kidney), dark)
    hidden = target_section_mask(hidden.astype(np.uint8), np.array([1]), geometry, T, point, plane.tolerance.roi_m)
    return visible_ratio(seen, hidden)
