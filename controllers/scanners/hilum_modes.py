"""The learned task-5 scanner's score modes (``hilum=``): where its share's ROI is centred and its plane term.

The learned-perception scanner (``controllers.scanners.search``, ``perception=learned``) scores a task-5 view by the
share of the atlas's kidney section its segmentation shows round a hilum, and in the modes of ``PLANE_TERM_HILUMS``
less that hilum's distance from the imaging plane (docs/control.md, "Task 5 with learned perception").
"""

from __future__ import annotations

import math

# learned, task 5: the ROI round the atlas hilum or the one located in the sweeps; "plane": located, and the score
# less the located hilum's distance from the imaging plane / PLANE_SCALE_M (a gradient where the share is capped)
HILUMS = ("atlas", "located", "plane", "band", "side", "slides", "pin")
# the modes whose score has a plane term to the located hilum
PLANE_TERM_HILUMS = ("plane", "band", "side", "slides", "pin")
# "band": as "plane", but the distance counts only beyond HILUM_BAND_M. The located hilum is where segmented vessels
# leave the kidney's contour, and in this twin those pixels lie in a band to one side of the hilum, either side: still
# sweeps of training subjects 0-9 (1-2 mm apart, three windows) put it 4.9-6.9 mm from the subject's hilum along the
# plane's normal on 9 of 10 (0.5 mm on the tenth; docs/control.md), so "plane" pulled the plane that far off the hilum,
# and the breath's ±3.75 mm took the view past the 8 mm tolerance for part of every breath
HILUM_BAND_M = 0.006
# "side": the locator finds the hilum itself (within 1.1 mm on those sweeps); the criterion's target is the hilum slid
# 6 mm along the kidney's axis, to the side the twin's window shows best (twin.views.planes), so the plane term is taken
# to the better-scoring of the two points hilum.SIDE_SLIDE_M either side along the atlas plane's normal (an experiment)
# "slides": "plane", then, once the search settles, its plane and 6 mm either side each scored over a breath, the best
# kept (controllers/scanners/slides.py; an experiment)
# "pin": "plane" with the distance over PIN_SCALE_M, so the share cannot pull the plane off the located hilum: with the
# target 0 or ±6 mm from it, the view then stays within 8 mm over most of a breath (an experiment)
PIN_SCALE_M = 0.005
# the learned scanner's default since 2026-12-24: on the stratified validation layout's first 16 task-5 episodes
# (validation-pool subjects only) hybrid solved 15 with it against 12 with the atlas share, none lost
# (docs/results/task5-learned-validation/); hilum=atlas is the opt-out, the score of before
DEFAULT_LEARNED_HILUM = "plane"
PLANE_SCALE_M = 0.03  # the offset term's scale, as the task's dense view score's (twin.tasks.Task.view_score)


def learned_score(share: float, distance_m: float, hilum: str = "plane") -> float:
    """The learned task-5 score of a view: its share, less the located hilum's distance [m] from the imaging plane /
    ``PLANE_SCALE_M`` (``hilum="band"``: only the distance beyond ``HILUM_BAND_M``); the share alone where the
    distance is NaN (no hilum located, or a mode outside ``PLANE_TERM_HILUMS``); ``hilum="pin"``: the distance over
    ``PIN_SCALE_M``."""
    if math.isnan(distance_m):
        return share
    if hilum == "pin":
        return share - distance_m / PIN_SCALE_M
    if hilum == "band":
        return share - max(0.0, distance_m - HILUM_BAND_M) / PLANE_SCALE_M
    return share - distance_m / PLANE_SCALE_M
