"""The labeller's alternative task-5 target: the clear acoustic window nearest the atlas plane.

An experiment of 2026-12-22 (``MarkovLabeller(target="nearest")``, docs/vla.md, "The nearest clear window and fifty
new subjects"), kept apart from ``twin.views.planes``, whose ``standard_plane`` stays the task's definition; it
reads the same memoised window scores (``planes.window_shares``).
"""

from __future__ import annotations

import math

import numpy as np

from twin.views.planes import (StandardPlane, best_window_index, candidate_plane, check_task, standard_plane,
                                 window_shares)

# nearest_clear_plane: the tasks whose candidates are different acoustic windows of one imaging plane (task 5: the
# approach angle about the kidney's axis), and the unobstructed share of the section a window must show
WINDOW_TASKS = (5,)
CLEAR_SHARE = 0.85
CLEAR_SECTION = 0.75  # and at least this share of the standard window's section (a small section sits at the edge)
MIN_TURN_GAIN_RAD = 0.1  # the standard window unless a clear one is at least this much nearer the atlas


def nearest_clear_plane(subject, task_id: int, T_torso_atlas: np.ndarray) -> StandardPlane:
    """The clear acoustic window nearest the atlas plane ``T_torso_atlas`` (an experiment's labeller target,
    ``MarkovLabeller(target="nearest")``; not the task's definition, which stays ``standard_plane``).

    For the tasks of ``WINDOW_TASKS`` every candidate images the same plane from another window, so the success
    criterion accepts any of them whose view is not shadowed. Of the candidates showing at least ``CLEAR_SHARE``
    of their section unobstructed at 5 N (or the best share, if none does) and at least ``CLEAR_SECTION`` of the
    standard window's section, it is the one whose orientation is nearest the atlas's (of equal ones, the earlier
    candidate: the plane through the hilum's centre), where that is at least ``MIN_TURN_GAIN_RAD`` nearer than the
    standard window; else the standard plane. The standard plane is the best window wherever it lies,
    which makes a learner turn 40° away from an atlas window it sees clear (docs/vla.md, "Why task 5 (the left renal
    hilum) stays the weak one"); this target holds at such a window. Other tasks: the standard plane. Memoised on the
    subject.
    """
    task_id = check_task(task_id)
    if task_id not in WINDOW_TASKS:
        return standard_plane(subject, task_id)
    T_atlas = np.asarray(T_torso_atlas, float)
    key = ("nearest_clear_plane", task_id, T_atlas.tobytes())
    if key in subject.cache:
        return subject.cache[key]
    cands, seen, section = window_shares(subject, task_id)
    share = seen / np.maximum(section, 1.0)
    best = best_window_index(seen, section)
    clear = (share >= min(CLEAR_SHARE, float(share.max()))) & (section >= CLEAR_SECTION * section[best])
    R_atlas = T_atlas[:3, :3]

    def turn(i: int) -> tuple[float, int]:  # the windows of one approach angle share their orientation exactly:
        # of those, the earlier candidate (the plane through the hilum's centre before the ±6 mm ones), as
        # standard_plane breaks its ties
        cos = (float(np.trace(R_atlas.T @ cands[i][0][:3, :3])) - 1.0) / 2.0
        return math.acos(min(1.0, max(-1.0, cos))), i

    near = min([*np.flatnonzero(clear).tolist(), best], key=turn)
    plane = standard_plane(subject, task_id) if turn(best)[0] - turn(near)[0] < MIN_TURN_GAIN_RAD \
        else candidate_plane(subject, task_id, cands[near])
    subject.cache[key] = plane
    return plane
