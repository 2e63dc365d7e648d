"""Task 5's surveying labeller: the Markov labeller that looks through the acoustic windows before it converges.

The Markov labeller (``controllers.scanners.labeller``) slides from the atlas landing straight to the subject's
own plane, which for task 5 lies behind whichever of the kidney's acoustic windows the twin found least shadowed:
for 60 of the 140 training-pool subjects 33-45° round the flank from the atlas plane (docs/vla.md, "Giving the
policy the view"). Its slide's direction is then a function of that privileged window, not of anything a policy
observes. This variant (``expert-survey``, opt-in) does on task 5 what the learned classical scanner's survey does
(``controllers.scanners.survey``): from the atlas landing it visits the atlas window and then the windows orbited by
``survey.WINDOW_TURNS_RAD`` about the atlas kidney's axis, in that fixed order, dwells ``dwell_steps`` steps on each
scoring every B-mode frame with the learned score, stops early on a window whose mean score reaches
``survey.GOOD_WINDOW``, slides to the best window seen (``survey.better_window``: a later window must beat an earlier
one by ``MIN_GAIN``) and only then converges on the subject's plane as the Markov labeller does.

What it uses, phase by phase:

* **Survey and the move to the chosen window** (observable): the probe pose and the windows' poses in the torso
  frame (the atlas plane is the task's population prior; the torso frame the registration every labeller here
  uses), the force, the step count on each window, and the learned score of each frame: the shipped segmenter on
  the B-mode image, its share of the atlas section round the atlas hilum in the episode's *estimated* registration
  (``controllers.perception.registration``), as ``controllers.scanners.search`` computes it with ``hilum=atlas``.
  No plane quality, no true plane: by default it never holds during the survey.
* ``hold_at="acceptable"`` (opt-in, issue 32): wherever the current view is acceptable by the task's own criterion
  (the simulator's plane quality under the labeller's ``hold`` rule, the Markov labeller's hold), the label is
  the hold, during the survey too; elsewhere the survey's label. The survey itself runs on unchanged underneath
  (its steps, dwell and scores advance as by default), so on a learner's states only the acceptable frames'
  labels differ from the default's; as an acting labeller it stops at the first acceptable view.
* **Convergence** (privileged, what makes it a labeller): from the chosen window, the Markov labeller's slide to
  the teacher target and its hold on the simulator's plane quality (its hold rule). The hold is also allowed on the move
  to the chosen window.

Tasks 1-4, and ``task5="truth"``, are the Markov labeller's labels unchanged. Unlike it, this labeller has
memory (the survey's history): ``reset`` forgets it, and a change of the episode seed in the observation resets
it too (a DAgger labeller is not reset by the runner). The survey's scores are recorded in ``view_belief``.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np

from controllers.scanners import keys as K
from controllers.scanners.base import normal_force, probe_pose
from controllers.scanners.labeller import MarkovLabeller
from twin.spec import CONTACT_FORCE_N, DEFAULT_FORCE_SETPOINT_N, ULTRASOUND, pose_log

TASK5_RULES = ("survey", "truth")  # survey: the window survey first; truth: the Markov labeller's labels
HOLD_AT = ("chosen", "acceptable")  # chosen: holds from the move to the chosen window on; acceptable: wherever ok
SURVEY_TASK = 5
DWELL_STEPS = 15  # frames scored on each window (1 s at 15 Hz)
ARRIVE_M = 0.003  # lateral error to a window (probe frame, depth left out) counted as arrived [m]
ARRIVE_RAD = math.radians(2.0)  # and its angular error [rad]
MOVE_STEPS = 150  # a window not reached in 10 s (an arm limit, a slide the skin blocks) is scored where it is


class SurveyLabeller(MarkovLabeller):
    """The Markov labeller with task 5's window survey before the convergence (see the module docstring).

    Args:
        force_setpoint_n: the contact force to hold [N] (as ``MarkovLabeller``).
        task5: ``survey`` (default) or ``truth`` (the Markov labeller's task-5 labels).
        dwell_steps: frames scored on each window (15 Hz steps).
        hold_at: ``chosen`` (default: no hold before the survey has chosen its window) or ``acceptable`` (the hold
            wherever the view is acceptable, the survey's label elsewhere; module docstring).
        segmentation: the segmenter checkpoint folder (default the shipped one).
        **kwargs: the other ``MarkovLabeller`` options (speeds, ``hold``, ``target``, ``horizon``).
    """

    required_keys = (*MarkovLabeller.required_keys, ULTRASOUND, K.TASK_ID, K.SEED)

    def __init__(self, force_setpoint_n: float = DEFAULT_FORCE_SETPOINT_N, task5: str = "survey",
                 dwell_steps: int = DWELL_STEPS, segmentation: str | None = None, hold_at: str = HOLD_AT[0],
                 **kwargs: Any):
        if task5 not in TASK5_RULES:
            raise ValueError(f"task5 must be one of {', '.join(TASK5_RULES)}, got {task5!r}")
        if hold_at not in HOLD_AT:
            raise ValueError(f"hold_at must be one of {', '.join(HOLD_AT)}, got {hold_at!r}")
        if int(dwell_steps) < 1:
            raise ValueError(f"dwell_steps must be >= 1, got {dwell_steps}")
        markov = [p for p in inspect.signature(MarkovLabeller).parameters if p != "force_setpoint_n"]
        unknown = sorted(set(kwargs) - set(markov))
        if unknown:  # the registry cannot check **kwargs against a signature: name the valid options here
            raise ValueError(f"unknown option(s) {', '.join(unknown)}; valid: force_setpoint_n, task5, dwell_steps, "
                             f"segmentation, hold_at, {', '.join(markov)}")
        super().__init__(force_setpoint_n, **kwargs)
        self.task5, self.dwell_steps, self.hold_at = task5, int(dwell_steps), hold_at
        self._segmentation, self._image_quality = segmentation, None
        self.reset()

    def reset(self) -> None:
        """Forget the survey: the windows, their scores, the choice."""
        self.seed: int | None = None
        self.windows: list[np.ndarray] | None = None  # T_torso_probe of each window, in survey order
        self.index = 0  # the window being visited
        self.arrived, self.move_steps = False, 0
        self.dwell: list[float] = []  # this window's frame scores so far
        self.scores: list[float] = []  # each visited window's mean score
        self.chosen: int | None = None  # the best window's index once the survey ends
        self.converging = False  # at the chosen window: the privileged convergence

    # ------------------------------------------------------------------ observable pieces
    def survey_windows(self, obs: dict[str, Any]) -> list[np.ndarray]:
        """The atlas window, then ``controllers.scanners.survey.survey_windows`` (T_torso_probe each)."""
        from controllers.scanners.survey import survey_windows

        atlas = np.asarray(obs[K.ATLAS_PLANE], float)
        return [atlas, *survey_windows(SURVEY_TASK, atlas)]

    def view_score(self, obs: dict[str, Any]) -> float:
        """The learned score of this frame: segmented B-mode, share of the atlas section round the atlas hilum
        in the estimated registration (``search.PlaneSearchScanner.quality`` with ``perception=learned`` and
        ``hilum=atlas``, whose score is the share alone)."""
        from controllers.perception.registration import estimated_registration

        if self._image_quality is None:
            from controllers.perception.segmenter import ImageQuality, Segmenter

            self._image_quality = ImageQuality(Segmenter(self._segmentation))
        atlas = np.asarray(obs[K.ATLAS_PLANE], float)
        T_est = estimated_registration(obs[K.T_BASE_TORSO], int(obs[K.SEED]), atlas[:3, 3])
        classes = self._image_quality.segmenter.segment(obs[ULTRASOUND])
        return float(self._image_quality.share(classes, SURVEY_TASK, atlas, np.linalg.inv(T_est) @ probe_pose(obs)))

    def best_window(self) -> int:
        """The index of the best window scored, in the order visited (``survey.better_window``)."""
        from controllers.scanners.survey import better_window

        best = 0
        for i, score in enumerate(self.scores[1:], start=1):
            if better_window(score, self.scores[best]):
                best = i
        return best

    def _survey_ends(self) -> bool:
        from controllers.scanners.survey import GOOD_WINDOW

        return self.index + 1 >= len(self.windows) or self.scores[-1] >= GOOD_WINDOW

    # ------------------------------------------------------------------ the survey
    def _at(self, T_now: np.ndarray, T_goal: np.ndarray) -> bool:
        xi = pose_log(np.linalg.inv(T_now) @ T_goal)
        return float(np.linalg.norm(xi[:2])) < ARRIVE_M and float(np.linalg.norm(xi[3:])) < ARRIVE_RAD

    def _survey_step(self, obs: dict[str, Any], T_now: np.ndarray, force: float) -> np.ndarray:
        """One on-skin step of the survey: slide to the current window, then dwell scoring its frames."""
        T_window = np.asarray(obs[K.T_BASE_TORSO], float) @ self.windows[self.index]
        self.move_steps += 1
        if not self.arrived:
            self.arrived = self._at(T_now, T_window) or self.move_steps > MOVE_STEPS
        if not self.arrived:
            return self._contact_chunk(T_now, T_window, force, hold=False)
        self.dwell.append(self.view_score(obs))
        if len(self.dwell) >= self.dwell_steps:
            self.scores.append(float(np.mean(self.dwell)))
            if self._survey_ends():
                self.chosen = self.best_window()
            else:
                self.index += 1
            self.arrived, self.move_steps, self.dwell = False, 0, []
        return self._contact_chunk(T_now, T_window, force, hold=True)

    def label(self, obs: dict[str, Any]) -> np.ndarray:
        """The chunk (H, 6): the Markov labeller's, except on task 5 with ``task5="survey"`` (module docstring)."""
        if self.task5 == "truth" or int(obs[K.TASK_ID]) != SURVEY_TASK:
            return super().label(obs)
        if obs.get(K.SEED) is not None and int(obs[K.SEED]) != self.seed:
            self.reset()
            self.seed = int(obs[K.SEED])
        T_now, force = probe_pose(obs), normal_force(obs)
        if self.windows is None:
            self.windows = self.survey_windows(obs)
        window = self.windows[self.chosen if self.chosen is not None else self.index]
        T_window = np.asarray(obs[K.T_BASE_TORSO], float) @ window
        if force < CONTACT_FORCE_N:  # off the skin: land on the window being visited (first: the atlas's)
            return self._free_chunk(T_now, T_window)
        if self.chosen is None:
            chunk = self._survey_step(obs, T_now, force)  # the survey advances whatever the label
            if self.hold_at == "acceptable" and self._acceptable(obs):
                return self._contact_chunk(T_now, T_now, force, hold=True)
            return chunk
        hold = self._acceptable(obs)
        if not self.converging:
            self.converging = self._at(T_now, T_window)
            if not self.converging:
                return self._contact_chunk(T_now, T_window, force, hold)
        return self._contact_chunk(T_now, self.goal(obs), force, hold)

    def view_belief(self) -> dict[str, float] | None:
        """The survey's state for the runner's belief log: window index, windows scored, best score, chosen."""
        if self.task5 == "truth" or self.windows is None:
            return None
        return {"survey_window": float(self.index), "survey_scored": float(len(self.scores)),
                "survey_best": float(max(self.scores)) if self.scores else -1.0,
                "survey_chosen": float(-1 if self.chosen is None else self.chosen)}
