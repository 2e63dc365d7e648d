"""The success set of a task on a subject: the probe poses at the nominal force whose view the criterion accepts.

A privileged, offline search (it reads the subject's own anatomy). A pose is judged as an episode judges it
(``twin.views.plane_quality``: visible share of the target's section, angle and offset to the standard plane,
at end-expiration), with the probe seated on the skin (``planes.contact_onset`` along its axis) and pressed by the
indentation of ``NOMINAL_FORCE_N`` (``planes.pose_at_force``), and held clear of the bed (``planes.clear_of_bed``).
The geometric terms (angle, offset, bed) need no image, so a pose that fails them is never rendered; the visible
share needs the label image only (no B-mode).

The search, per (subject, task):

1. the standard plane's view;
2. where it fails: a compass search of the view's *slack* (the smallest of the three terms' normalised margins to
   their thresholds, :func:`slack`; ≥ 0 exactly when the view is acceptable) over five probe-frame moves — slide
   along the array (sx), elevation slide (sy), rotation about the beam (yaw), tilt about the array (fan) and
   in-plane rock — from the standard plane and from the best other acoustic windows of the task
   (``planes.window_shares``, ranked by their unobstructed section), and where none of those reaches an
   acceptable view, from every other window of the task before the pair is called a defect;
3. the *target*: the standard plane where it passes, else the acceptable pose nearest it on the SE(3) geodesic from
   the standard plane to the best pose found, with at least ``TARGET_SLACK`` slack (or the best pose);
4. the target's *margin*: how far each move can go, both ways, before the view fails (``MARGIN_STEPS_M`` and
   ``MARGIN_STEPS_RAD``, the largest passing step).

A pair whose search finds no acceptable pose is a twin defect: no policy can succeed there. ``forceu atlas``
tabulates the search over many subjects (scenarios/commands/atlas.py, docs/anatomy_ultrasound.md, "The success
set").
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from twin.breathing import Breathing
from twin.spec import DEFAULT_US_SIZE, pose_exp, pose_log
from twin.tasks import TASKS
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views.planes import (check_task, clear_of_bed, contact_onset, plane_error, pose_at_force, standard_plane,
                               window_shares)
from twin.views.quality import plane_quality

NOMINAL_FORCE_N = 5.0  # the indentation of the nominal contact (the standard plane's window choice uses the same)
MOVES = ("sx", "sy", "yaw", "fan", "rock")  # probe-frame moves: x, y slides [m]; rotations about z, x, y [rad]
INITIAL_STEP = np.array([0.004, 0.002, math.radians(3.0), math.radians(3.0), math.radians(5.0)])
MIN_STEP = INITIAL_STEP / 4.0
SEARCH_BUDGET = 48  # compass evaluations per seed
SEEDS = 3  # other acoustic windows searched from, besides the standard plane
TARGET_SLACK = 0.25  # the target's least slack (visible 0.7, angle and offset 75 % of their tolerances)
GEODESIC_STEPS = 8  # points tried on the geodesic from the standard plane to the best pose
MARGIN_STEPS_M = (0.001, 0.003)  # a coarse ladder: 20 label images at most per pose
MARGIN_STEPS_RAD = tuple(math.radians(v) for v in (1.0, 3.0))
ROT_WEIGHT_M_PER_RAD = 0.03  # 1 rad of orientation counts as 30 mm in the distance to the standard plane


class View(NamedTuple):
    """The view of one probe pose.

    Attributes:
        T_torso_probe: 4x4 probe_tip pose at contact onset (as ``StandardPlane.T_torso_probe``; the view is taken
            pressed ``NOMINAL_FORCE_N`` deeper).
        visible_frac: NaN where the geometric terms fail (not rendered).
        angle_err_rad, offset_err_m: to the standard plane.
        ok: the task's criterion (and clear of the bed).
        slack: :func:`slack` of the terms (≥ 0 exactly when ``ok``).
    """

    T_torso_probe: np.ndarray
    visible_frac: float
    angle_err_rad: float
    offset_err_m: float
    ok: bool
    slack: float


class Margin(NamedTuple):
    """How far a pose can move and stay acceptable: the largest passing step of each move, each way.

    Attributes:
        m: the smallest over the slides (sx±, sy±) [m]; 0 when a slide of ``MARGIN_STEPS_M[0]`` fails.
        rad: the smallest over the rotations (yaw±, fan±, rock±) [rad].
        per_move: ``{"sx+": ..., "sx-": ..., ...}`` [m or rad].
    """

    m: float
    rad: float
    per_move: dict


class SuccessSet(NamedTuple):
    """The search's result for one (subject, task).

    Attributes:
        subject_id, body_type, task_id: the pair.
        standard: the standard plane's view.
        best: the view of largest slack evaluated.
        target: the teacher's target (the standard plane where it passes; see the module docstring).
        target_margin: the target's Margin (zeros when no pose is acceptable).
        acceptable: some evaluated pose is acceptable (False: a twin defect).
        evaluations: views rendered; seconds: the search's wall time [s].
    """

    subject_id: int
    body_type: str
    task_id: int
    standard: View
    best: View
    target: View
    target_margin: Margin
    acceptable: bool
    evaluations: int
    seconds: float

    @property
    def standard_ok(self) -> bool:
        """The standard plane's view is acceptable."""
        return self.standard.ok

    @property
    def target_distance(self) -> tuple[float, float]:
        """(translation [m], rotation [rad]) of the target from the standard plane."""
        return pose_distance(self.standard.T_torso_probe, self.target.T_torso_probe)


def slack(visible_frac: float, angle_err_rad: float, offset_err_m: float, tolerance) -> float:
    """The least normalised margin of the three terms to their thresholds: (visible − v*) / (1 − v*),
    1 − angle / angle*, 1 − offset / offset*; ≥ 0 exactly when all three pass. A NaN visible share (not rendered)
    counts as the geometric terms only."""
    terms = [1.0 - angle_err_rad / tolerance.angle_rad, 1.0 - offset_err_m / tolerance.offset_m]
    if not math.isnan(visible_frac):
        terms.append((visible_frac - tolerance.visible_frac) / (1.0 - tolerance.visible_frac))
    return float(min(terms))


def pose_distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation [m], rotation angle [rad]) between two poses."""
    R = T_a[:3, :3].T @ T_b[:3, :3]
    cos = (float(np.trace(R)) - 1.0) / 2.0
    return float(np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])), math.acos(min(1.0, max(-1.0, cos)))


def probe_move(move: str, amount: float) -> np.ndarray:
    """The probe-frame transform of one move (``MOVES``) by ``amount`` [m or rad]."""
    T = np.eye(4)
    i = MOVES.index(move)
    if i < 2:
        T[i, 3] = amount
        return T
    axis = (2, 0, 1)[i - 2]  # yaw about z, fan about x, rock about y
    a, b = [(0, 1), (1, 2), (2, 0)][axis]
    c, s = math.cos(amount), math.sin(amount)
    T[a, a], T[a, b], T[b, a], T[b, b] = c, -s, s, c
    return T


class ViewJudge:
    """Judges probe poses of one subject and task as an episode would, at the nominal force (memoised).

    Args:
        subject: the subject; task_id: 1-5; size: the label image's (H, W) (the episode's by default).
    """

    def __init__(self, subject, task_id: int, size: tuple[int, int] = DEFAULT_US_SIZE):
        self.subject, self.task_id = subject, check_task(task_id)
        self.task = TASKS[self.task_id]
        self.plane = standard_plane(subject, self.task_id)
        self.sim = UltrasoundSimulator(subject, size=size, breathing=Breathing("none"))
        self.evaluations = 0
        self._memo: dict[bytes, View] = {}

    def seat(self, T_torso_probe: np.ndarray) -> np.ndarray:
        """The pose moved along its axis to contact onset on the undeformed skin."""
        T = np.array(T_torso_probe, float)
        T[:3, 3] = contact_onset(self.subject.shape, T[:3, :3], T[:3, 3])
        return T

    def view(self, T_torso_probe: np.ndarray, seated: bool = False) -> View:
        """The view of a pose (seated on the skin first unless ``seated``)."""
        T = np.array(T_torso_probe, float) if seated else self.seat(T_torso_probe)
        key = np.round(T, 9).tobytes()
        if key in self._memo:
            return self._memo[key]
        tol = self.task.tolerance
        pressed = pose_at_force(self.subject, T, NOMINAL_FORCE_N)
        angle, offset = plane_error(self.subject, self.task_id, pressed)
        if not (self.task.view_ok(1.0, angle, offset) and clear_of_bed(T)):  # the terms that need no image
            out = View(T, math.nan, angle, offset, False, min(slack(math.nan, angle, offset, tol), -1e-9))
        else:
            self.evaluations += 1
            frame = self.sim.render(pressed, NOMINAL_FORCE_N)
            q = plane_quality(frame.labels, self.subject, self.task_id, pressed)
            out = View(T, q.visible_frac, q.angle_err_rad, q.offset_err_m, bool(q.ok),
                       slack(q.visible_frac, q.angle_err_rad, q.offset_err_m, tol))
        self._memo[key] = out
        return out

    def moved(self, T_torso_probe: np.ndarray, move: str, amount: float) -> View:
        """The view after one probe-frame move of the pose."""
        return self.view(np.asarray(T_torso_probe, float) @ probe_move(move, amount))


def compass(judge: ViewJudge, start: View, budget: int = SEARCH_BUDGET) -> View:
    """The view of largest slack a compass search over ``MOVES`` reaches from ``start`` in ``budget`` evaluations:
    for each move in turn a step one way, then the other; an improving step is kept (and tried again), and the
    step is halved after both ways fail; it stops when every step is below ``MIN_STEP``."""
    best, step = start, INITIAL_STEP.copy()
    axis, sign, tried = 0, 1.0, False
    for _ in range(budget):
        if np.all(step < MIN_STEP):
            break
        while step[axis] < MIN_STEP[axis]:
            axis = (axis + 1) % len(MOVES)
        cand = judge.moved(best.T_torso_probe, MOVES[axis], sign * step[axis])
        if cand.slack > best.slack + 1e-4:
            best, tried = cand, True
        elif not tried:
            sign, tried = -sign, True
        else:
            step[axis] *= 0.5
            axis, sign, tried = (axis + 1) % len(MOVES), 1.0, False
    return best


def margin(judge: ViewJudge, T_torso_probe: np.ndarray) -> Margin:
    """The Margin of a pose: for each move and way, the largest step of the ladder (``MARGIN_STEPS_M`` for the
    slides, ``MARGIN_STEPS_RAD`` for the rotations) up to which every step stays acceptable."""
    per_move = {}
    for move in MOVES:
        ladder = MARGIN_STEPS_M if move in ("sx", "sy") else MARGIN_STEPS_RAD
        for sign, tag in ((1.0, "+"), (-1.0, "-")):
            reached = 0.0
            for amount in ladder:
                if not judge.moved(T_torso_probe, move, sign * amount).ok:
                    break
                reached = amount
            per_move[move + tag] = reached
    slides = [v for k, v in per_move.items() if k[:2] in ("sx", "sy")]
    turns = [v for k, v in per_move.items() if k[:2] not in ("sx", "sy")]
    return Margin(float(min(slides)), float(min(turns)), per_move)


def window_seeds(judge: ViewJudge, n: int | None = SEEDS) -> list[View]:
    """The views of the ``n`` other acoustic windows of the task (``planes.window_shares`` candidates) with the
    largest unobstructed section whose geometric terms pass, best first (``n=None``: every such window)."""
    cands, seen, _ = window_shares(judge.subject, judge.task_id)
    out = []
    for i in np.argsort(-seen, kind="stable"):
        T = cands[int(i)][0]
        if np.allclose(T, judge.plane.T_torso_probe):
            continue
        view = judge.view(T, seated=True)
        if not math.isnan(view.visible_frac):
            out.append(view)
        if n is not None and len(out) >= n:
            break
    return out


def nearest_target(judge: ViewJudge, standard: View, best: View) -> View:
    """The first view on the SE(3) geodesic from the standard plane to ``best`` (``GEODESIC_STEPS`` points) whose
    slack reaches ``TARGET_SLACK`` (or ``best``'s own, if smaller); ``best`` if none does."""
    xi = pose_log(np.linalg.inv(standard.T_torso_probe) @ best.T_torso_probe)
    need = min(TARGET_SLACK, best.slack)
    for k in range(1, GEODESIC_STEPS):
        view = judge.view(standard.T_torso_probe @ pose_exp(xi * k / GEODESIC_STEPS))
        if view.ok and view.slack >= need:
            return view
    return best


def success_set(subject, task_id: int) -> SuccessSet:
    """The success set's search for one subject and task (module docstring); memoised on the subject."""
    task_id = check_task(task_id)
    key = ("success_set", task_id)
    if key in subject.cache:
        return subject.cache[key]
    t0 = time.perf_counter()
    judge = ViewJudge(subject, task_id)
    standard = judge.view(judge.plane.T_torso_probe, seated=True)
    if standard.ok:
        target = standard
    else:
        found = [compass(judge, seed) for seed in (standard, *window_seeds(judge))]
        if not max(found, key=lambda v: v.slack).ok:  # before a pair is called a defect: every other window too
            found += [compass(judge, seed) for seed in window_seeds(judge, n=None)[SEEDS:]]
        best = max(found, key=lambda v: v.slack)
        target = nearest_target(judge, standard, best) if best.ok else best
    target_margin = margin(judge, target.T_torso_probe) if target.ok else Margin(0.0, 0.0, {})
    views = list(judge._memo.values())
    best = max(views, key=lambda v: v.slack)
    result = SuccessSet(int(subject.id), str(subject.body_type), task_id, standard, best, target, target_margin,
                        bool(best.ok), judge.evaluations, time.perf_counter() - t0)
    subject.cache[key] = result
    return result


def teacher_view(subject, task_id: int) -> View:
    """The view of the pose the labeller slides to: the standard plane where its view passes (one label image),
    else the success set's target (``success_set``: not ``ok`` only where no acceptable pose was found, a twin
    defect); memoised on the subject."""
    task_id = check_task(task_id)
    key = ("teacher_view", task_id)
    if key not in subject.cache:
        judge = ViewJudge(subject, task_id)
        view = judge.view(judge.plane.T_torso_probe, seated=True)
        subject.cache[key] = view if view.ok else success_set(subject, task_id).target
    return subject.cache[key]


def teacher_target(subject, task_id: int) -> np.ndarray:
    """T_torso_probe of ``teacher_view`` (a copy): the standard plane's own pose where its view passes."""
    return teacher_view(subject, task_id).T_torso_probe.copy()
