"""The classical scanners' standard-plane search: from the atlas prior, guided by the image-based plane quality.

The scanner knows the population atlas plane of the task (``atlas_plane``), not the subject's own plane. It
lands there, sweeps the imaging plane through the region like a sonographer does (an elevation slide over
±``sweep_m``, out and back, recording the quality frame by frame) and moves to where the quality was best
(the mean over ``SWEEP_BIN_M`` bins of both passes, which averages out part of the breathing). Then it
maximises the image-based quality ``visible_frac`` (the visible share of the target's expected section in the
segmented frame) over five probe-frame parameters around the atlas pose:

    T_torso_goal = T_atlas · Trans(sx, sy, 0) · Rz(yaw) · Rx(fan) · Ry(rock)

sy (elevation slide), fan (tilt about the array) and yaw (rotation about the beam) move the imaging plane;
sx (slide along the array) and rock (in-plane tilt) move the view within it. The optimiser is a compass
(pattern) search: for each parameter in turn it tries a step one way, then the other, keeps an improving move
(and tries again further), and halves the step after both sides fail; a candidate's score is the mean quality
over ``measure_steps`` frames after the probe has reached it and ``settle_steps`` frames have passed (the
image and the force settle). When every step is at its minimum the scanner dwells on the best pose; if the
quality then falls below ``regress_frac`` of the best for a while (the patient moved) it searches again.
The probe-axis depth is left to the force loop throughout. Task 5 surveys the acoustic windows round the kidney
when the atlas's is shadowed, and its search keeps the plane's tilt (controllers/scanners/survey.py).

Perception (``perception=``): the oracle scanners (``hybrid``, ``admittance``) read the simulator's plane quality
and the exact registration; the realistic ones (``hybrid?perception=learned``) compute the quality from a learned
segmentation of the B-mode frame and work in a registration with a per-episode error (docs/control.md,
"Realistic perception").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.scanners import keys as K
from controllers.scanners.base import ScannerPhases, increments_towards, normal_force, probe_pose
from controllers.scanners.belief import BELIEF_PHASES, ViewBelief  # noqa: F401
from controllers.scanners.breath_hold import DEFAULT_HOLD, BreathHold, check_hold
from controllers.scanners.hilum_modes import (DEFAULT_LEARNED_HILUM, HILUM_BAND_M, HILUMS,  # noqa: F401
                                             PIN_SCALE_M, PLANE_SCALE_M, PLANE_TERM_HILUMS, learned_score)
from controllers.scanners.pause import SearchPause, check_pause
from controllers.scanners.slides import SlideCheck
from controllers.scanners.sweeps import MAX_OFFSET, SWEEP_BIN_M, SweepSurvey, goal_pose  # noqa: F401
from controllers.scanners.survey import (SURVEY_LIMITS, check_good_window, check_share, check_window_gain,
                                         default_good_window, default_share, default_window_gain, survey_windows)
from controllers.scanners.tilt import check_tilt
from twin.spec import DEFAULT_FORCE_SETPOINT_N, FORCE, STATE, ULTRASOUND
from twin.tasks import Tolerance

PARAMS = ("sy", "fan", "yaw", "sx", "rock")
INITIAL_STEP = np.array([0.003, np.radians(5.0), np.radians(6.0), 0.008, np.radians(5.0)])
# a converged oracle search whose best view scores under the tasks' visible share (RETRY_BELOW, the success rule's
# own) widens its steps again, at most MAX_RETRIES times (docs/control.md, "A search that converges short of the task")
MAX_RETRIES, RETRY_STEP_SCALE, RETRY_BELOW = 2, 2.0, Tolerance.visible_frac
MIN_STEP = np.array([0.001, np.radians(1.25), np.radians(1.5), 0.002, np.radians(1.25)])
PERCEPTIONS = ("oracle", "learned")  # oracle: the simulator's plane quality; learned: segmentation of the B-mode
REGISTRATIONS = ("exact", "estimated")  # estimated: with the per-episode error of controllers.perception.registration
# what the learned-perception scanner reads: no label image, no true plane, no truth-derived quality
# (T_BASE_TORSO only through the registration error model, SEED only to draw that error)
LEARNED_KEYS = (STATE, FORCE, ULTRASOUND, K.T_BASE_TORSO, K.ATLAS_PLANE, K.TASK_ID, K.SEED)
# learned, task 5: where the share's ROI is centred once the hilum is located: round it ("hilum", the oracle's only
# value and the learned scanner's opt-out) or round it plus the atlas's target point less the hilum the same locator
# finds on the atlas's own sweep ("calibrated": controllers.perception.roi_calibration); the plane term keeps the
# located hilum either way. "calibrated" is the learned default since 2026-12-25: on the fresh failure-type validation
# set (scripts/task5_failure_validation.json) hybrid solved 33/36 against 30/36 (3 gained, none lost), on the
# stratified validation layout's first 40 task-5 episodes hybrid 39/40 against 37/40 and admittance 38/40 against 36/40
# (2 gained each, none lost); docs/results/failure-type-task5/
ROIS = ("hilum", "calibrated")
DEFAULT_LEARNED_ROI = "calibrated"


class PlaneSearchScanner(SweepSurvey, SearchPause, ViewBelief, ScannerPhases):
    """Approach → contact → sweep → compass search of the plane quality → dwell (see the module docstring).

    Args:
        force_setpoint_n: the contact force the chunks ask for, 2-10 N (``base.SETPOINT_RANGE_N``).
        search_speed_m_s, search_speed_rad_s: probe speeds while searching.
        settle_steps_search, measure_steps: frames waited and averaged per candidate.
        regress_frac: dwell → search again when the quality stays below this share of the best.
        sweep_m: half-range of the elevation sweep [m] (0: no sweep).
        perception: ``oracle`` (the simulator's plane quality: label image, the subject's own landmark) or
            ``learned`` (``visible_frac`` from the learned B-mode segmentation, the atlas landmark and the
            estimated registration: controllers.perception.segmenter; never reads the label image or the truth).
        registration: ``exact`` or ``estimated`` (the torso frame with the per-episode error of
            controllers.perception.registration); default ``exact`` for oracle, ``estimated`` for learned.
        segmentation: checkpoint folder of the segmentation (default: the shipped checkpoints/segmentation).
        hilum: learned perception, task 5: where the quality's ROI is centred, ``atlas`` (the atlas landmark; the
            oracle's only one and the learned scanner's opt-out), ``located`` (the hilum located in the survey's
            frames, controllers.perception.hilum) or ``plane`` (located, the score less that hilum's distance from
            the imaging plane / ``PLANE_SCALE_M``; the learned scanner's default, ``DEFAULT_LEARNED_HILUM``) or ``band``
            (``plane`` with the distance counted beyond ``HILUM_BAND_M`` only; an experiment) or ``side`` (``plane``
            to the better of two points ``hilum.SIDE_SLIDE_M`` either side of the located hilum; an experiment) or
            ``slides`` (``plane``, then a breath each at the settled plane and 6 mm either side, the best kept:
            controllers.scanners.slides; an experiment) or ``pin`` (``plane`` with the distance over ``PIN_SCALE_M``;
            an experiment); with
            either, the survey goes on past a window that looks good while no hilum is located (``_survey_ends``)
            and, none located after it, sweeps the chosen window over ±``WIDE_SWEEP_M``; docs/control.md "Task 5
            with learned perception".
        hold: the dwell, ``still`` (at the search's plane; the default) or ``breath`` (the plane moved with the
            breath, its phase and rate fitted to the segmented kidney's shift in the image, the kidney's excursion a
            prior: controllers.scanners.breath_hold; an experiment, docs/results/task5-breath/).
        window_gain: task 5's survey: how much better a later window's best bin must score to replace an earlier
            one (default ``survey.default_window_gain``: ``MIN_GAIN`` = 0.05 for the oracle, 0 for
            ``perception=learned``, which takes the best-scoring window; docs/results/task5-learned-diagnosis/).
        good_window: task 5's survey: the best-bin score that ends it (default ``survey.default_good_window``:
            ``GOOD_WINDOW`` = 0.75 for the oracle, ``LEARNED_GOOD_WINDOW`` for ``perception=learned``).
        share: learned perception, task 5: the share the survey scores its windows and bins by, ``atlas`` (the search's
            own score, over the atlas subject's section) or ``own`` (over the subject's own section, estimated from the
            segmented kidney's depth: controllers.perception.own_section; ``good_window`` then defaults to
            ``GOOD_WINDOW``) or ``own_stop`` (windows and bins ranked by the atlas share, the survey ending where the
            window it would choose shows ``good_window`` of the own section); default ``survey.default_share``. The
            compass search and the dwell score as before.
        roi: learned perception, task 5: the share's ROI centre once the hilum is located, ``hilum`` (the located
            hilum; the oracle's, and the learned scanner's opt-out) or ``calibrated`` (shifted by the locator's offset
            on the atlas, ``ROIS``; the learned default, ``DEFAULT_LEARNED_ROI``).
        tilt: learned perception, task 5: ``off`` (the default) or an experiment of controllers.scanners.tilt
            (``TILTS``: the chosen window turned, or the search bounded, by the kidney axis's tilt its sweeps show).
        pause: learned perception, task 5: ``off`` (the default) or ``best`` (a new best view scoring at least the
            rule's share held for the success hold before the search steps on: controllers.scanners.pause).

    ``privileges`` names what the scanner observes beyond the public observation (controllers.scanners.privileges).
    """

    controller = "hybrid"

    def __init__(self, force_setpoint_n: float = DEFAULT_FORCE_SETPOINT_N, search_speed_m_s: float = 0.015,
                 search_speed_rad_s: float = 0.25, settle_steps_search: int = 2, measure_steps: int = 3,
                 regress_frac: float = 0.6, approach_speed_m_s: float = 0.04, sweep_m: float = 0.02,
                 perception: str = "oracle", registration: str | None = None, segmentation: str | None = None,
                 hilum: str | None = None, hold: str = DEFAULT_HOLD, window_gain: float | None = None,
                 good_window: float | None = None, share: str | None = None, roi: str | None = None,
                 tilt: str | None = None, pause: str | None = None):
        if not 0.0 <= sweep_m <= MAX_OFFSET[0]:
            raise ValueError(f"sweep_m must lie in [0, {MAX_OFFSET[0]}] m, got {sweep_m}")
        hilum = hilum or (DEFAULT_LEARNED_HILUM if perception == "learned" else "atlas")
        if hilum not in HILUMS or (hilum != "atlas" and perception != "learned"):
            learned_only = [h for h in HILUMS if h != "atlas"]
            raise ValueError(f"hilum must be one of {', '.join(HILUMS)} ({', '.join(learned_only[:-1])} and "
                             f"{learned_only[-1]} with perception=learned only), got {hilum!r} with "
                             f"perception={perception!r}")
        self.hilum_mode = hilum
        self.breath = BreathHold() if check_hold(hold) == "breath" else None
        self.window_gain = check_window_gain(default_window_gain(perception) if window_gain is None else window_gain)
        self.share = check_share(default_share(perception) if share is None else share, perception)
        self.good_window = check_good_window(default_good_window(perception, self.share) if good_window is None
                                             else good_window)
        roi = roi or (DEFAULT_LEARNED_ROI if perception == "learned" else "hilum")
        if roi not in ROIS or (roi != "hilum" and perception != "learned"):
            raise ValueError(f"roi must be one of {', '.join(ROIS)} (calibrated with perception=learned only), got "
                             f"{roi!r} with perception={perception!r}")
        self.roi = roi
        self.tilt = check_tilt(tilt, perception)
        self.pause = check_pause(pause, perception)
        self._configure_perception(perception, registration, segmentation)
        self.sweep_m = float(sweep_m)
        self.search_speed, self.search_rad = float(search_speed_m_s), float(search_speed_rad_s)
        self.settle_search, self.measure_steps = int(settle_steps_search), int(measure_steps)
        self.regress_frac = float(regress_frac)
        self.retry_below = RETRY_BELOW if perception == "oracle" else None  # the learned score: another scale
        super().__init__(force_setpoint_n, approach_speed_m_s=approach_speed_m_s)

    def _configure_perception(self, perception: str, registration: str | None, segmentation: str | None) -> None:
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {', '.join(PERCEPTIONS)}, got {perception!r}")
        registration = registration or ("exact" if perception == "oracle" else "estimated")
        if registration not in REGISTRATIONS:
            raise ValueError(f"registration must be one of {', '.join(REGISTRATIONS)}, got {registration!r}")
        if segmentation is not None and perception != "learned":
            raise ValueError("segmentation (a checkpoint folder) applies to perception=learned only")
        self.perception, self.registration = perception, registration
        self._image_quality = None
        if perception == "learned":
            from controllers.perception.segmenter import ImageQuality, Segmenter

            self._image_quality = ImageQuality(Segmenter(segmentation))
            self.required_keys = LEARNED_KEYS
        self.privileges = (("segmentation", "plane_quality") if perception == "oracle" else ()) + \
            (("registration",) if registration == "exact" else ("registration_estimate",)) + ("atlas",)

    def torso_frame(self, obs: dict[str, Any]) -> np.ndarray:
        """T_base_torso: exact, or the registration's estimate (controllers.perception.registration)."""
        T = np.asarray(obs[K.T_BASE_TORSO], float)
        if self.registration == "exact":
            return T
        if self._registration_error is None:
            from controllers.perception.registration import registration_error

            site = np.asarray(obs[K.ATLAS_PLANE], float)[:3, 3]
            self._registration_error = registration_error(int(obs[K.SEED]), scan_site=site)
        return T @ self._registration_error

    def quality(self, obs: dict[str, Any]) -> float:
        """The image-based plane quality the search maximises: the oracle's ``visible_frac`` (label image,
        subject's own landmark) or the learned segmentation's (controllers.perception.segmenter), its ROI round
        the hilum the sweeps located where it has one (task 5, controllers.perception.hilum)."""
        self.frame = None
        if self._image_quality is None:
            return float(obs[K.PLANE_QUALITY]["visible_frac"])
        T_torso_probe = np.linalg.inv(self.torso_frame(obs)) @ probe_pose(obs)
        classes = self._image_quality.segmenter.segment(obs[ULTRASOUND])
        self.frame = (classes, T_torso_probe)  # a sweep keeps it: the hilum's pixels, a rescore
        self._task_atlas = (int(obs[K.TASK_ID]), np.asarray(obs[K.ATLAS_PLANE], float))
        share, distance = self._learned_terms(classes, T_torso_probe)
        score = learned_score(share, distance, self.hilum_mode)
        self._view = (score, share, distance)
        return score

    def _learned_share(self, classes: np.ndarray, T_torso_probe: np.ndarray) -> float:
        """The learned share of a segmented frame: round the located hilum (``plane``: less its distance from the
        imaging plane / ``PLANE_SCALE_M``) once the sweeps have located one, else round the atlas hilum."""
        return learned_score(*self._learned_terms(classes, T_torso_probe), self.hilum_mode)

    def _learned_terms(self, classes: np.ndarray, T_torso_probe: np.ndarray, own: bool = False) -> tuple[float, float]:
        """(share, the located hilum's distance [m] from the imaging plane) of a segmented frame; the distance is
        NaN unless a mode of ``PLANE_TERM_HILUMS`` has located the hilum (the score is then the share alone);
        ``side``: the terms of the better-scoring of its two points (``hilum.side_points``). ``own``: the share of the
        subject's own section (``own_section.own_share``) instead of the atlas's."""
        if own:
            from controllers.perception.own_section import own_share as share_of
        else:
            share_of = self._image_quality.share
        centre = self.hilum.point() if self.hilum is not None else None
        if centre is not None and self.slide_shift_m:  # hilum=slides: the point moved with the plane it kept
            normal = self._task_atlas[1][:3, 1]
            centre = centre + self.slide_shift_m * normal / np.linalg.norm(normal)
        if centre is None or self.hilum_mode not in PLANE_TERM_HILUMS:
            return float(share_of(classes, *self._task_atlas, T_torso_probe, self._roi_centre(centre))), math.nan
        from controllers.perception.hilum import plane_distance, side_points

        points = side_points(centre, self._task_atlas[1][:3, 1]) if self.hilum_mode == "side" else (centre,)
        terms = [(float(share_of(classes, *self._task_atlas, T_torso_probe, self._roi_centre(p))),
                  plane_distance(T_torso_probe, p)) for p in points]
        return max(terms, key=lambda t: learned_score(*t, self.hilum_mode))  # ties: the first

    def _roi_centre(self, point: np.ndarray | None) -> np.ndarray | None:
        """The share's ROI centre for a located hilum: the point itself, or (``roi=calibrated``) shifted by the
        locator's offset on the atlas (``roi_calibration.atlas_offset``); None (no hilum: the atlas landmark) stays."""
        if point is None or self.roi != "calibrated":
            return point
        from controllers.perception.roi_calibration import atlas_offset

        return point + atlas_offset(*self._task_atlas, self._image_quality.segmenter)

    def reset(self) -> None:
        """Start over: approach, then a fresh search."""
        super().reset()
        self._registration_error = None
        self._view: tuple[float, float, float] | None = None  # the last call's (score, share, hilum distance [m])
        self.hilum = None  # learned perception, task 5: the hilum located in the sweeps' frames (HilumEstimate)
        self.frame = None  # learned perception: the last (class image, estimated T_torso_probe) scored
        self.swept: list[tuple] = []  # the survey's windows swept so far: (base, samples, frames)
        self.base: np.ndarray | None = None  # T_torso_probe the search parameters are about (None: the atlas)
        self.windows: list[np.ndarray] = []  # task 5: the windows still to survey (controllers.scanners.survey)
        self.surveying = False
        self.limits = MAX_OFFSET  # the search's bounds (task 5: survey.SURVEY_LIMITS)
        self.surveyed: tuple[float, float, np.ndarray | None] = (-1.0, 0.0, None)  # best (quality, offset, window)
        self.transit = False  # moving to the next window: its sweep records nothing yet
        self.widening = False  # sweeping the chosen window over ±WIDE_SWEEP_M: the survey saw no hilum
        self.target_steps = 0  # steps spent on the survey's current move
        self.slide_shift_m = 0.0  # hilum=slides: the plane-term point's shift along the atlas normal [m]
        self.slide_check: SlideCheck | None = None  # hilum=slides: the check in progress
        self.slides_done = False  # the check runs once an episode
        self.tilt_estimate, self.tilt_bound = math.nan, None  # tilt=: the fan tilt [rad]; bound: (low, high)
        self.turn_fallback: tuple | None = None  # tilt=try: (the window as it was, its offset) while the turn is tried
        if self.breath is not None:
            self.breath.clear()
        self._restart_search()
        self.evaluations = 0

    def _restart_search(self) -> None:
        self.p = np.zeros(5)  # accepted parameters
        self.step = INITIAL_STEP.copy()
        self.best = -1.0
        self.axis, self.sign, self.tried_other = 0, 1.0, False
        self.candidate = self.p.copy()
        self.scores: list[float] = []
        self.wait = 0
        self.paused = None  # pause=best: (the next candidate, steps to wait) while a best view is held
        self.low_steps = 0
        self.retries = 0
        self.sweep_targets = [-self.sweep_m, self.sweep_m] if self.sweep_m > 0 else []
        self.sweep_samples: list[tuple[float, float]] = []  # (elevation offset from the atlas [m], quality)
        self.sweep_frames: list = []  # learned perception: each sample's frame (a rescore with the hilum)

    # ------------------------------------------------------------------ the compass search
    def _next_candidate(self) -> None:
        """Choose the next candidate after the current one was scored."""
        score = float(np.mean(self.scores))
        self.evaluations += 1
        improved = self.best < 0.0 or score > self.best + 0.01
        if self.best < 0.0:  # the starting pose
            if self._turn_rejected(score):  # tilt=try: the turned window's view is worse: back (sweeps.py)
                return
            self.best = score
        elif improved:
            self.best, self.p = score, self.candidate.copy()
            self.tried_other = True  # an improvement: keep this direction, do not flip
        elif not self.tried_other:
            self.sign, self.tried_other = -self.sign, True
        else:
            self.step[self.axis] *= 0.5
            self.axis, self.sign, self.tried_other = (self.axis + 1) % 5, 1.0, False
        if np.all(self.step < MIN_STEP) and self.retry_below is not None and self.best < self.retry_below \
                and self.retries < MAX_RETRIES:  # converged on a view that fails the task: widen and go on
            self.retries += 1
            self.step = RETRY_STEP_SCALE * INITIAL_STEP
            self.axis, self.sign, self.tried_other = 0, 1.0, False
        if np.all(self.step < MIN_STEP):
            self.candidate = self.p.copy()
            if self.hilum_mode == "slides" and not self.slides_done and self.hilum is not None \
                    and self.hilum.point() is not None:
                self.slide_check, self.slides_done = SlideCheck(self.p.copy(), self.slide_shift_m), True
                self.goto("slides")
                return
            self.goto("dwell")
            return
        while self.step[self.axis] < MIN_STEP[self.axis]:
            self.axis = (self.axis + 1) % 5
        c = self.p.copy()
        low, high = self.tilt_bound or (-self.limits, self.limits)  # tilt=bound: controllers.scanners.tilt
        c[self.axis] = np.clip(c[self.axis] + self.sign * self.step[self.axis], low[self.axis], high[self.axis])
        self.candidate = c
        self.scores, self.wait = [], 0
        if improved:  # pause=best: the new best held first (controllers.scanners.pause)
            self._pause_at_best(score)

    def base_pose(self, obs: dict[str, Any]) -> np.ndarray:
        """T_torso_probe the search parameters are about: the atlas plane, or the window the survey chose."""
        return self.base if self.base is not None else np.asarray(obs[K.ATLAS_PLANE], float)

    def _search_chunk(self, obs: dict[str, Any]) -> dict[str, Any]:
        T_now = probe_pose(obs)
        if self.phase == "slides":
            self.candidate = self.slide_check.candidate(self.limits[0])
            self.slide_shift_m = self.slide_check.base_shift_m + self.slide_check.shifts_m[0]
        T_goal = self.torso_frame(obs) @ goal_pose(self.base_pose(obs), self.candidate)
        if self.breath is not None and self.phase == "dwell":  # hold=breath: the dwell's plane follows the breath
            T_goal = T_goal.copy()
            T_goal[:3, 3] += self.breath.offset(T_now, self.torso_frame(obs))
        actions, lin, ang = increments_towards(T_now, T_goal, self.horizon, self.search_speed, self.search_rad,
                                               lateral=True)
        quality = self.quality(obs)
        at_goal = lin < 0.0015 and ang < 0.02  # the probe is at the goal (the candidate)
        if self.breath is not None:  # its samples: the image with the probe at a goal (search, slides, dwell)
            sample = self.breath.sample(obs, self.frame, np.linalg.inv(self.torso_frame(obs)) @ T_now) \
                if at_goal else None
            self.breath.record(sample, at_goal, (self.phase == "dwell", tuple(self.candidate), id(self.base)))
        if self.phase == "search" and self._pausing(at_goal):
            pass
        elif self.phase == "search" and at_goal:
            self.wait += 1
            if self.wait > self.settle_search:
                self.scores.append(quality)
            if len(self.scores) >= self.measure_steps:
                self._next_candidate()
        elif self.phase == "slides":
            if self.slide_check.record(quality, lin < 0.0015 and ang < 0.02, self.settle_search):
                self._slides_done()
        elif self.phase == "dwell":
            self.low_steps = self.low_steps + 1 if quality < self.regress_frac * self.best else 0
            if self.low_steps > 15:
                self._restart_search()
                self.goto("search")
        return self.keeper.apply(actions, normal_force(obs))

    def _slides_done(self) -> None:
        """Keep the plane the slide check scored best (``SlideCheck.choice``) and dwell there."""
        shift, mean = self.slide_check.choice()
        self.p = self.slide_check.candidate(self.limits[0], shift)
        self.slide_shift_m = self.slide_check.base_shift_m + shift
        self.candidate, self.best = self.p.copy(), mean
        self.goto("dwell")

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The next chunk: approach, contact, sweep, search or dwell."""
        self._view = None  # this call's (score, share, hilum distance), set where it scores the frame
        if self.breath is not None:
            self.breath.tick()
        chunk = self.approach_and_contact(obs) if self.phase in ("approach", "contact", "settle") else None
        if chunk is not None:
            return chunk
        if self.phase == "settle":
            self.windows = survey_windows(int(obs[K.TASK_ID]), np.asarray(obs[K.ATLAS_PLANE], float)) \
                if self.sweep_targets else []
            self.surveying = bool(self.windows)  # task 5: the atlas window's sweep is the survey's first
            if self.surveying and self.hilum_mode != "atlas":  # the learned scanner locates the hilum
                from controllers.perception.hilum import HilumEstimate
                from controllers.perception.segmenter import atlas_for

                plane, _ = atlas_for(int(obs[K.TASK_ID]), np.asarray(obs[K.ATLAS_PLANE], float))
                self.hilum = HilumEstimate(plane.target_point)
            if self.surveying:  # and the search keeps the plane's tilt (survey.SURVEY_LIMITS)
                self.limits = np.minimum(MAX_OFFSET, SURVEY_LIMITS)
            self.goto("sweep" if self.sweep_targets else "search")
        self.steps_in_phase += 1
        if self.phase == "sweep":
            return self._sweep_chunk(obs)
        return self._search_chunk(obs)
