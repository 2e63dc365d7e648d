"""The five standard-plane tasks of the paper (docs/design.md, "The five tasks"), each with its success rule.

One :class:`Task` per standard plane holds everything a task is: the instruction a policy is prompted with, the
target organ, the tissues the view shows, the plane's tolerances, the force band, the hold time and the terms of
the view score. :meth:`Task.evaluate` is the only success rule: the episode runner, the Gymnasium env and the
metrics read its :class:`Evaluation`; nothing else compares a hold time or a force band for success.

Usage::

    from twin.tasks import task_by_name
    task = task_by_name(5)                   # or "left_kidney_transverse"
    held = 0
    for step in steps:                       # every 15 Hz step
        verdict = task.evaluate(step.quality, step.normal_force_n, step.stage, held)
        held = verdict.held_steps
        if verdict.success:
            break

Why the tolerances are what they are: docs/anatomy_ultrasound.md, "Tolerances".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from twin.errors import UnknownNameError
from twin.spec import FORCE_BAND_N, POLICY_HZ

SUCCESS_HOLD_S = 1.0  # the view held this long counts as acquired
# the view score's scales (the Gymnasium env's dense reward): an error this large costs the whole visible fraction
SCORE_ANGLE_SCALE_RAD = math.radians(30.0)
SCORE_OFFSET_SCALE_M = 0.03


@dataclass(frozen=True)
class Tolerance:
    """Acceptance of a plane: angle [rad], offset of the target from the plane [m], visible fraction, ROI [m]."""

    angle_rad: float
    offset_m: float
    visible_frac: float = 0.6
    roi_m: float = math.inf  # only target pixels within this distance of the target point count


class Evaluation(NamedTuple):
    """One 15 Hz step judged against a task's success conditions (:meth:`Task.evaluate`).

    Attributes:
        plane_ok: the view's terms (visible fraction, angle, offset) within the task's tolerance.
        force_in_band: the probe-axis force within the task's force band.
        contact: the probe touches the skin (stage 1).
        held_steps: consecutive steps up to this one, this one included, with all three (0 if this one fails).
        held: ``held_steps`` reached the task's hold (``Task.hold_steps``): the task is acquired.
    """

    plane_ok: bool
    force_in_band: bool
    contact: bool
    held_steps: int
    held: bool

    @property
    def acceptable(self) -> bool:
        """This step meets every condition but the hold."""
        return self.plane_ok and self.force_in_band and self.contact

    @property
    def success(self) -> bool:
        """The episode's success at this step (the same as ``held``)."""
        return self.held


@dataclass(frozen=True)
class Task:
    """One of the paper's five standard-plane tasks.

    **Task description.** Bring the convex probe from its start pose onto the subject's own standard plane of
    ``organ`` (``twin.views.planes.standard_plane``) and hold the view with a stable contact force.

    **Randomizations** (set by the scenario, not the task): subject and body type, lying position, start
    direction, breathing, a patient shift, sensor noise (the seed).

    **Success conditions** (:meth:`evaluate`), at one 15 Hz step:

    1. *plane ok*: the view's terms within ``tolerance`` — the visible share of the target's expected section
       ≥ ``tolerance.visible_frac``, the angle to the standard plane ≤ ``tolerance.angle_rad``, the target
       landmark's distance from the imaging plane ≤ ``tolerance.offset_m`` (``twin.views.quality``);
    2. *force in band*: ``force_band_n[0]`` ≤ the F/T probe-axis force ≤ ``force_band_n[1]`` [N];
    3. *contact*: the probe touches the skin (stage 1);
    4. *held*: 1–3 true at ``hold_steps`` consecutive steps (``hold_s`` at 15 Hz). The episode succeeds at the
       step that completes the hold.

    Attributes:
        id: 1–5; name: the task's short name; instruction: the prompt; organ: the target organ;
        target_labels: the tissue names (``twin.anatomy.labels.LABELS``) counted as the target's section;
        expected_labels: tissue names the view shows;
        tolerance: the plane's acceptance; force_band_n: the stable contact band [N]; hold_s: the hold [s].
    """

    id: int
    name: str
    instruction: str
    organ: str
    target_labels: tuple[str, ...]
    expected_labels: tuple[str, ...]
    tolerance: Tolerance
    force_band_n: tuple[float, float] = FORCE_BAND_N
    hold_s: float = SUCCESS_HOLD_S

    @property
    def hold_steps(self) -> int:
        """The hold in 15 Hz steps."""
        return round(self.hold_s * POLICY_HZ)

    def view_ok(self, visible_frac: float, angle_err_rad: float, offset_err_m: float) -> bool:
        """Success condition 1: the view's terms within the tolerance."""
        tol = self.tolerance
        return bool(visible_frac >= tol.visible_frac and angle_err_rad <= tol.angle_rad
                    and offset_err_m <= tol.offset_m)

    def force_in_band(self, normal_force_n: float) -> bool:
        """Success condition 2: the probe-axis force [N] within the band."""
        lo, hi = self.force_band_n
        return bool(lo <= normal_force_n <= hi)

    def view_score(self, quality: Mapping[str, Any]) -> float:
        """The view's dense score: visible fraction − angle / 30° − offset / 3 cm, each error term clipped to 1."""
        return float(quality["visible_frac"]) - min(1.0, quality["angle_err_rad"] / SCORE_ANGLE_SCALE_RAD) \
            - min(1.0, quality["offset_err_m"] / SCORE_OFFSET_SCALE_M)

    def describe(self) -> str:
        """The success conditions in words, with this task's numbers (the comparison report prints them)."""
        tol, (lo, hi) = self.tolerance, self.force_band_n
        roi = "" if math.isinf(tol.roi_m) else f" within {100 * tol.roi_m:g} cm of the landmark"
        angle_deg, offset_mm = math.degrees(tol.angle_rad), 1e3 * tol.offset_m
        return (f"task {self.id}: at least {100 * tol.visible_frac:g} % of the target's section visible{roi}, the "
                f"imaging plane within {angle_deg:g}° of the standard plane and {offset_mm:g} mm of its landmark, "
                f"{lo:g}–{hi:g} N in skin contact, all held {self.hold_s:g} s")

    def evaluate(self, quality: Mapping[str, Any], normal_force_n: float, contact: Any,
                 held_steps: int = 0) -> Evaluation:
        """Judge one 15 Hz step: the only success rule (see the class docstring).

        Args:
            quality: the step's plane quality (``visible_frac``, ``angle_err_rad``, ``offset_err_m``; the
                runner's dict or a ``twin.views.PlaneQuality`` as ``_asdict()``).
            normal_force_n: the F/T probe-axis force [N].
            contact: the step's stage (truthy in skin contact).
            held_steps: the previous step's ``Evaluation.held_steps`` (0 at the first step).

        Returns:
            The per-condition results and the hold.
        """
        plane_ok = self.view_ok(quality["visible_frac"], quality["angle_err_rad"], quality["offset_err_m"])
        in_band, touching = self.force_in_band(normal_force_n), bool(contact)
        held = held_steps + 1 if (plane_ok and in_band and touching) else 0
        return Evaluation(plane_ok, in_band, touching, held, held >= self.hold_steps)


TASKS: dict[int, Task] = {
    1: Task(1, "aorta_sagittal", "acquire the abdominal aorta sagittal (long-axis) view", "aorta", ("aorta",),
            ("aorta", "vertebra", "artery"), Tolerance(math.radians(10.0), 0.005)),
    2: Task(2, "subxiphoid_transverse", "acquire the subxiphoid transverse view", "liver", ("liver",),
            ("liver", "hepatic_vein", "portal_vein", "aorta"), Tolerance(math.radians(15.0), 0.010, roi_m=0.04)),
    3: Task(3, "right_subcostal_oblique",
            "acquire the right subcostal oblique view through the right hepatic dome", "liver", ("liver",),
            ("liver", "hepatic_vein", "lung"), Tolerance(math.radians(15.0), 0.010, roi_m=0.04)),
    4: Task(4, "left_kidney_long_axis", "acquire the left kidney long-axis view", "left_kidney",
            ("left_kidney", "left_renal_sinus"), ("left_kidney", "left_renal_sinus", "perirenal_fat"),
            Tolerance(math.radians(10.0), 0.008)),
    # the transverse view through the hilum shows the renal vessels: they count as the target's section
    5: Task(5, "left_kidney_transverse",
            "acquire the left kidney transverse view through the renal hilum", "left_kidney",
            ("left_kidney", "left_renal_sinus", "renal_vessel"), ("left_kidney", "left_renal_sinus", "renal_vessel"),
            Tolerance(math.radians(10.0), 0.008, roi_m=0.03)),
}


def task_by_name(name_or_id: str | int) -> Task:
    """Return a task from its id (1–5, as int or str) or its name.

    Raises:
        twin.errors.UnknownNameError: neither an id nor a name; lists the valid ones.
    """
    key = str(name_or_id).strip()
    if key.isdigit() and int(key) in TASKS:
        return TASKS[int(key)]
    for task in TASKS.values():
        if task.name == key:
            return task
    raise UnknownNameError("task", key, [str(i) for i in TASKS] + [t.name for t in TASKS.values()])
