"""Observable view features of recorded frames from the learned perception: the input the label fit says is missing.

The label-fit diagnosis (``vla/label_fit.py``, issue 32) found task 5's on-skin DAgger label a function of the
probe's pose in the labeller's goal frame (privileged) and not of its pose in the atlas frame. This module computes,
per frame and causally within an episode (only the episode's frames so far), what a deployed policy could compute
from its own observations with the project's learned perception (``controllers.perception``; the realistic
scanner's ``hybrid?perception=learned`` reads the same), in the *estimated* registration
(``controllers.perception.registration``, drawn from the episode seed):

* ``share``: the segmented target section within the task's ROI round the located target (else the atlas
  landmark) ÷ the atlas subject's section (``ImageQuality.share``); ``score``: what the learned scanner maximises
  (task 5: ``controllers.scanners.search.learned_score``, the share less the located hilum's distance from the
  imaging plane / 3 cm; tasks 1-4: the share);
* ``target_frac``, ``target_x_mm``, ``target_depth_mm``: this frame's segmented target pixels (all, ÷ the atlas
  section) and their centroid in the image plane (probe frame: x across, depth along the probe axis);
* the **located target**: task 5 the hilum of ``controllers.perception.hilum.HilumEstimate`` (vessel pixels at
  the kidney's contour, median over the frames so far), tasks 1-4 the mean of the target-section pixels seen so
  far within ``SEARCH_RADIUS_M`` of the atlas landmark; ``located`` (0/1) and its position in the probe frame
  (``located_{x,y,z}_mm``, the atlas landmark where none yet);
* the best view so far: ``best_score``, ``score_below_best`` and the best frame's probe position in the current
  probe frame (``best_{x,y,z}_mm``).

Beside them, task 5's **score history** (:class:`ScoreHistory`, :data:`HISTORY_FEATURES`): what the surveying
labeller (``controllers.survey_labeller``) remembers, as a policy could keep it from its own frames. Each on-skin
frame's approach angle about the atlas plane (the rotation about its y axis, in the estimated registration) falls
in one of the survey's window bins (:data:`HISTORY_BINS_DEG`: the atlas plane and its ±40° orbits,
``controllers.scanners.survey.WINDOW_TURNS_RAD``); per bin the mean of the survey's own score over the frames seen
in it (the segmented share round the atlas hilum, ``SurveyLabeller.view_score``), whether it was visited, the frames
of the current bin's visit, and the approach angle of the best-scored frame so far.

:func:`located_frame` is the atlas plane moved by (located target − atlas landmark): the observable stand-in for
the labeller's goal frame. Frames off the skin are not segmented (their B-mode is blank): their image terms are 0
and the history carries on.
"""

from __future__ import annotations

import numpy as np

from controllers.perception.hilum import pixel_points
from vla.view_input import MIN_TARGET_POINTS, LocatedView, TargetEstimate  # noqa: F401  (shared)
from vla.view_input import in_probe_mm as _in_probe

VIEW_FEATURES = ("share", "score", "target_frac", "target_x_mm", "target_depth_mm", "located", "located_x_mm",
                 "located_y_mm", "located_z_mm", "best_score", "score_below_best", "best_x_mm", "best_y_mm",
                 "best_z_mm")
HISTORY_BINS_DEG = (-40.0, 0.0, 40.0)  # the survey's windows about the atlas plane (survey.WINDOW_TURNS_RAD)
HISTORY_HALF_WIDTH_DEG = 15.0  # a frame within this of a bin's angle is on that window (between them: none)
HISTORY_FEATURES = ("hist_score_m40", "hist_score_0", "hist_score_p40", "hist_seen_m40", "hist_seen_0",
                    "hist_seen_p40", "hist_visit_frames", "hist_best_angle_deg")


def approach_angle_deg(T_atlas: np.ndarray, T_torso_probe: np.ndarray) -> float:
    """The probe's rotation about the atlas plane's y axis [deg] (task 5: its approach angle about the kidney's
    axis; the goal's is ``scripts/dagger_view_fit.window_angles``)."""
    from twin.spec import pose_log

    return float(np.degrees(pose_log(np.linalg.inv(np.asarray(T_atlas, float)) @ np.asarray(T_torso_probe, float))[4]))


class ScoreHistory:
    """Task 5's survey history of one episode, fed frame by frame (the module docstring; :data:`HISTORY_FEATURES`).

    Args:
        T_atlas: the atlas plane's T_torso_probe.
    """

    def __init__(self, T_atlas: np.ndarray):
        self.T_atlas = np.asarray(T_atlas, float)
        self.sums, self.counts = np.zeros(len(HISTORY_BINS_DEG)), np.zeros(len(HISTORY_BINS_DEG))
        self.current, self.visit = None, 0
        self.best_score, self.best_angle = -np.inf, 0.0

    def window(self, angle_deg: float) -> int | None:
        """The bin of an approach angle, or None between the bins."""
        gaps = np.abs(np.asarray(HISTORY_BINS_DEG) - angle_deg)
        return int(np.argmin(gaps)) if gaps.min() <= HISTORY_HALF_WIDTH_DEG else None

    def step(self, score: float | None, T_torso_probe: np.ndarray) -> np.ndarray:
        """The :data:`HISTORY_FEATURES` after one frame: its survey score (None: off the skin, nothing scored)
        and the probe pose in the estimated torso frame."""
        if score is not None:
            angle = approach_angle_deg(self.T_atlas, T_torso_probe)
            b = self.window(angle)
            self.visit = self.visit + 1 if (b is not None and b == self.current) else int(b is not None)
            self.current = b
            if b is not None:
                self.sums[b] += score
                self.counts[b] += 1
            if score > self.best_score:
                self.best_score, self.best_angle = float(score), angle
        means = np.divide(self.sums, self.counts, out=np.zeros_like(self.sums), where=self.counts > 0)
        return np.array([*means, *(self.counts > 0).astype(float), float(self.visit), self.best_angle])


def history_scales() -> np.ndarray:
    """Per :data:`HISTORY_FEATURES` the unit of a nearest-neighbour search (scores 0.1, the visit 5 frames, the
    best view's angle 10°)."""
    unit = {"hist_visit_frames": 5.0, "hist_best_angle_deg": 10.0}
    return np.array([unit.get(name, 0.1 if "score" in name else 1.0) for name in HISTORY_FEATURES])


class ViewTracker(LocatedView):
    """The view features of one episode's frames, fed in order (causal: a frame's features use it and the
    frames before it); the arguments of ``vla.view_input.LocatedView`` (``quality``'s segmenter is not run here).
    """

    def __init__(self, quality, task_id: int, T_atlas: np.ndarray, image_shape: tuple[int, int]):
        from twin.views.quality import expected_section_px

        super().__init__(quality, task_id, T_atlas, image_shape)
        self.expected_px = expected_section_px(self.atlas_subject, self.task_id, tuple(image_shape))
        self.best_score, self.best_position = -np.inf, None
        self.history = ScoreHistory(self.T_atlas)
        self.last_history = np.zeros(len(HISTORY_FEATURES))  # the history after the last step (task 5)

    def step(self, classes: np.ndarray | None, T_torso_probe: np.ndarray) -> np.ndarray:
        """The :data:`VIEW_FEATURES` of the next frame: its class image (None: not segmented, off the skin) and
        the probe pose in the estimated torso frame."""
        from controllers.scanners.search import learned_score

        T = np.asarray(T_torso_probe, float)
        share = score = frac = 0.0
        centroid = np.zeros(2)
        if classes is not None:
            rows, cols = np.nonzero(np.isin(classes, self.classes))
            if len(rows):
                local = _in_probe(T, pixel_points(self.geometry, rows, cols, T).mean(0))
                centroid = local[[0, 2]]
                frac = min(3.0, len(rows) / self.expected_px)
            share, distance = self.share_and_distance(classes, T, rows, cols)
            score = learned_score(share, distance)
            if score > self.best_score:
                self.best_score, self.best_position = score, T[:3, 3].copy()
        if self.task_id == 5:  # the survey's own score: the share round the atlas hilum (SurveyLabeller.view_score)
            survey = None if classes is None else float(self.quality.share(classes, 5, self.T_atlas, T))
            self.last_history = self.history.step(survey, T)
        centre = self.located()
        located = _in_probe(T, self.atlas_point if centre is None else centre)
        best = _in_probe(T, self.best_position) if self.best_position is not None else np.zeros(3)
        best_score = self.best_score if np.isfinite(self.best_score) else 0.0
        return np.array([share, score, frac, *centroid, float(centre is not None), *located, best_score,
                         best_score - score, *best])


def located_frame(T_base_torso_est: np.ndarray, T_atlas: np.ndarray, atlas_point: np.ndarray,
                  located: np.ndarray | None) -> np.ndarray:
    """T_base of the located frame: the atlas plane moved by (located − atlas landmark) in the estimated torso
    frame (the atlas frame itself where nothing is located)."""
    shift = np.eye(4)
    if located is not None:
        shift[:3, 3] = np.asarray(located, float) - np.asarray(atlas_point, float)
    return np.asarray(T_base_torso_est, float) @ shift @ np.asarray(T_atlas, float)


def view_scales() -> np.ndarray:
    """Per :data:`VIEW_FEATURES` the unit a nearest-neighbour search measures it in (shares in 0.1, positions in
    5 mm, as ``vla.label_fit.pose_features``'s translation)."""
    unit = {"share": 0.1, "score": 0.1, "target_frac": 0.1, "located": 1.0, "best_score": 0.1,
            "score_below_best": 0.1}
    return np.array([unit.get(name, 5.0) for name in VIEW_FEATURES])


def episode_features(segment, quality, bmodes, T_base_probe: np.ndarray, on_skin: np.ndarray, task_id: int,
                     T_atlas: np.ndarray, T_base_torso_est: np.ndarray, history: bool = False) -> tuple:
    """The view features and located-frame poses of one episode's frames, in order (``history``: and the score
    history, :data:`HISTORY_FEATURES`, zeros outside task 5).

    Args:
        segment: class image of a B-mode frame (``Segmenter.segment``).
        quality: an ``ImageQuality``.
        bmodes: the frames' B-mode images (H, W) uint8 in order (None for a frame left out: NaN rows).
        T_base_probe: (n, 4, 4) probe poses; on_skin: (n,) bool, frames segmented (else off the skin).
        task_id, T_atlas: the task and its atlas plane; T_base_torso_est: the estimated registration.

    Returns:
        (n, len(VIEW_FEATURES)) features and (n, 6) ``log(T_located⁻¹ T_base_probe)`` (:func:`located_frame`);
        with ``history`` also (n, len(HISTORY_FEATURES)) (NaN where the features are).
    """
    from twin.spec import pose_log

    inv_torso = np.linalg.inv(T_base_torso_est)
    features = np.full((len(T_base_probe), len(VIEW_FEATURES)), np.nan)
    poses = np.full((len(T_base_probe), 6), np.nan)
    past = np.full((len(T_base_probe), len(HISTORY_FEATURES)), np.nan)
    tracker = None
    for i, (image, T) in enumerate(zip(bmodes, T_base_probe)):
        if image is None:
            continue
        image = np.asarray(image)
        if tracker is None:
            tracker = ViewTracker(quality, task_id, T_atlas, image.shape)
        features[i] = tracker.step(segment(image) if on_skin[i] else None, inv_torso @ T)
        T_loc = located_frame(T_base_torso_est, T_atlas, tracker.atlas_point, tracker.located())
        poses[i] = pose_log(np.linalg.inv(T_loc) @ T)
        past[i] = tracker.last_history
    return (features, poses, past) if history else (features, poses)
