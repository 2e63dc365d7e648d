"""The view input (``VLAConfig.view_input``): six numbers a policy computes from its own B-mode frames, per chunk.

The label fit (docs/vla.md, "Giving the policy the view") found the hold decision told from the learned view score
about as well as from the privileged pose (task-5 hold AUC 0.82-0.88 against 0.55 for the atlas pose). A model
with ``view_input`` reads, beside the 12-D state, :data:`VIEW_INPUTS`:

* ``score``: the learned view score of the frame (the shipped segmenter's share of the task's target section
  within the ROI round the located target, ÷ the atlas subject's section; task 5 less the located hilum's
  distance from the imaging plane / :data:`PLANE_SCALE_M`, ``controllers.scanners.hilum_modes.learned_score``
  with ``hilum=plane``); 0 off the skin;
* ``score_below_best``: the best score of the episode so far less this one (>= 0);
* ``located`` (0/1) and ``located_{x,y,z}_mm``: the located target (task 5 the hilum of
  ``controllers.perception.hilum.HilumEstimate``, tasks 1-4 the mean of the target pixels seen within
  ``SEARCH_RADIUS_M`` of the atlas landmark) in the probe frame [mm], the atlas landmark where none is located.

They are ``vla.view_features``' columns of the same names, computed causally: :class:`ViewInputTracker` is fed one
frame per chunk request (every ``replan_steps`` steps of an episode, from its first), and a frame's numbers use it
and the frames fed before it only. In training data (:func:`episode_view_inputs`) the frames fed are the episode's
0th, ``stride``-th, 2·``stride``-th …, and a frame between takes the numbers of the last frame fed before it, so an
item at a step where the policy is asked has exactly the numbers the policy computes there.

Where the frame is: the probe pose from the state (position and rotation vector at 6:12) in the *estimated* torso
frame (``controllers.perception.registration.estimated_registration`` from the episode seed, about the atlas
plane's skin point), as the learned classical scanners compute it; the atlas plane is the task's for the body type.
So a view-input policy reads four privileged keys (:data:`CONTEXT_KEYS`: the registration, the atlas plane, the
task and the seed that draws the registration's error) and declares the privileges ``registration_estimate`` and
``atlas`` (``controllers.scanners.privileges``), those of ``hybrid?perception=learned``; it never reads the truth.

Only pieces of ``controllers.perception`` that are the same at the shipped record's commit (33c1bb0) are used, so
that this module runs on that tree unchanged (docs/results/view-input/).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from twin import spec
from twin.errors import ForceuError

VIEW_INPUTS = ("score", "score_below_best", "located", "located_x_mm", "located_y_mm", "located_z_mm")
PLANE_SCALE_M = 0.03  # controllers.scanners.hilum_modes.PLANE_SCALE_M (a test keeps them equal)
MIN_TARGET_POINTS = 200  # tasks 1-4: fewer target pixels seen than this, no located target (the atlas landmark)
_PRIVILEGED = spec.PRIVILEGED_PREFIX
# controllers.scanners.keys' names (vla does not import the scanners): registration, atlas plane, task, seed
CONTEXT_KEYS = (_PRIVILEGED + "T_base_torso", _PRIVILEGED + "atlas_plane", _PRIVILEGED + "task_id",
                _PRIVILEGED + "seed")
PRIVILEGES = ("registration_estimate", "atlas")


class ViewInputError(spec.SpecError):
    """A view-input checkpoint asked with an observation that lacks what its view numbers are computed from."""


class MissingViewFeatures(ForceuError, KeyError):
    """A batch for a view-input model without its ``view`` numbers."""


def in_probe_mm(T_torso_probe: np.ndarray, point: np.ndarray) -> np.ndarray:
    """A torso-frame point [m] in the probe frame [mm]."""
    T = np.asarray(T_torso_probe, float)
    return 1e3 * ((np.asarray(point, float) - T[:3, 3]) @ T[:3, :3])


def plane_distance(T_torso_probe: np.ndarray, point: np.ndarray) -> float:
    """Distance [m] of a torso-frame point from the imaging plane (normal: the probe's y axis);
    ``controllers.perception.hilum.plane_distance`` (a test keeps them equal)."""
    T = np.asarray(T_torso_probe, float)
    return abs(float(T[:3, 1] @ (np.asarray(point, float) - T[:3, 3])))


def view_score(share: float, distance_m: float) -> float:
    """The learned task-5 score (``hilum_modes.learned_score``, ``hilum=plane``): the share less the distance /
    :data:`PLANE_SCALE_M`; the share alone where the distance is NaN (no hilum; tasks 1-4)."""
    return share if np.isnan(distance_m) else share - distance_m / PLANE_SCALE_M


class TargetEstimate:
    """Tasks 1-4's located target: the running mean of the segmented target-section pixels' torso-frame points
    within ``SEARCH_RADIUS_M`` of the atlas landmark (the analogue of task 5's hilum, for structures without one).

    Args:
        atlas_point: the atlas landmark (torso frame) [m].
        min_points: fewer pixels than this: no estimate.
    """

    def __init__(self, atlas_point: np.ndarray, min_points: int = MIN_TARGET_POINTS):
        self.atlas_point = np.asarray(atlas_point, float)
        self.min_points, self.n_points, self._sum = int(min_points), 0, np.zeros(3)

    def add(self, points: np.ndarray) -> int:
        """Add one frame's target points (N, 3) [m, torso frame]; returns how many counted."""
        from controllers.perception.hilum import SEARCH_RADIUS_M

        pts = np.asarray(points, float).reshape(-1, 3)
        pts = pts[np.linalg.norm(pts - self.atlas_point, axis=1) <= SEARCH_RADIUS_M]
        self._sum += pts.sum(0)
        self.n_points += len(pts)
        return len(pts)

    def point(self) -> np.ndarray | None:
        """The mean point [m], or None with fewer than ``min_points``."""
        return self._sum / self.n_points if self.n_points >= self.min_points else None


class LocatedView:
    """What the view input and ``vla.view_features.ViewTracker`` share, per episode: the target located from the
    frames so far (task 5: ``HilumEstimate``; tasks 1-4: :class:`TargetEstimate`) and each frame's share round it.

    Args:
        quality: a ``controllers.perception.segmenter.ImageQuality`` (its ``share``).
        task_id: 1-5.
        T_atlas: the atlas plane's T_torso_probe (one of ``twin.views.atlas_planes(task_id)``).
        image_shape: (H, W) of the class images.
    """

    def __init__(self, quality, task_id: int, T_atlas: np.ndarray, image_shape: tuple[int, int]):
        from controllers.perception.classes import task_classes
        from controllers.perception.hilum import HilumEstimate
        from controllers.perception.segmenter import atlas_for
        from twin.probe import DEFAULT_PROBE
        from twin.ultrasound.geometry import ImageGeometry
        from twin.views.planes import target_labels

        self.quality, self.task_id, self.T_atlas = quality, int(task_id), np.asarray(T_atlas, float)
        plane, self.atlas_subject = atlas_for(self.task_id, self.T_atlas)
        self.atlas_point = np.asarray(plane.target_point, float)
        self.classes = np.array(task_classes(target_labels(self.task_id)))
        self.geometry = ImageGeometry(DEFAULT_PROBE, tuple(image_shape))
        self.estimate = HilumEstimate(self.atlas_point) if self.task_id == 5 else TargetEstimate(self.atlas_point)

    def located(self) -> np.ndarray | None:
        """The located target (torso frame, estimated registration) [m], or None."""
        return self.estimate.point()

    def share_and_distance(self, classes: np.ndarray, T: np.ndarray, rows: np.ndarray | None = None,
                           cols: np.ndarray | None = None) -> tuple[float, float]:
        """Add a segmented frame (its class image, the probe pose in the estimated torso frame) to the located
        target, then (its share round the located target, task 5: the located hilum's distance from the plane [m],
        else NaN). ``rows``, ``cols``: the frame's target pixels where the caller has them (tasks 1-4)."""
        from controllers.perception.hilum import pixel_points

        if self.task_id == 5:
            self.estimate.add(classes, T)
        else:
            if rows is None:
                rows, cols = np.nonzero(np.isin(classes, self.classes))
            if len(rows):
                self.estimate.add(pixel_points(self.geometry, rows[::4], cols[::4], T))  # every 4th: cost
        centre = self.located()
        share = float(self.quality.share(classes, self.task_id, self.T_atlas, T, centre))
        distance = plane_distance(T, centre) if (centre is not None and self.task_id == 5) else float("nan")
        return share, distance


class ViewInputTracker(LocatedView):
    """:data:`VIEW_INPUTS` of one episode's frames, fed in order (causal: a frame's numbers use it and the frames
    fed before it); the arguments of :class:`LocatedView`."""

    def __init__(self, quality, task_id: int, T_atlas: np.ndarray, image_shape: tuple[int, int]):
        super().__init__(quality, task_id, T_atlas, image_shape)
        self.best_score = -np.inf

    def step(self, classes: np.ndarray | None, T_torso_probe: np.ndarray) -> np.ndarray:
        """The :data:`VIEW_INPUTS` (float32) after the next frame: its class image (None: off the skin, not
        segmented) and the probe pose in the estimated torso frame."""
        T = np.asarray(T_torso_probe, float)
        score = 0.0
        if classes is not None:
            score = view_score(*self.share_and_distance(classes, T))
            self.best_score = max(self.best_score, score)
        centre = self.located()
        located = in_probe_mm(T, self.atlas_point if centre is None else centre)
        best = self.best_score if np.isfinite(self.best_score) else 0.0
        return np.array([score, best - score, float(centre is not None), *located], np.float32)


def probe_pose(state: np.ndarray) -> np.ndarray:
    """T_base_probe (4, 4) of a 12-D state (probe position [m] and rotation vector at 6:12, ``twin.spec``)."""
    s = np.asarray(state, float)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = spec.pose_exp(np.r_[0.0, 0.0, 0.0, s[9:12]])[:3, :3], s[6:9]
    return T


def on_skin(force: np.ndarray) -> bool:
    """Whether a frame is segmented: the probe-axis push ``-Fz`` at least ``twin.spec.CONTACT_FORCE_N`` (as
    ``scripts/dagger_view_fit.py``); off the skin the B-mode is blank."""
    return bool(-float(np.asarray(force, float)[2]) >= spec.CONTACT_FORCE_N)


class EpisodeView:
    """The view input of one episode as a policy computes it: the segmenter, the tracker, the estimated
    registration, fed one observation per chunk request (``VLAPolicy``; :meth:`reset` between episodes).

    Args:
        perception: (segment, quality) of the shipped segmenter (:func:`shipped_perception` when None).
    """

    def __init__(self, perception: tuple | None = None):
        self._perception = perception
        self.reset()

    def reset(self) -> None:
        """Forget the episode (its tracker and registration)."""
        self.tracker, self.inv_torso, self.frames = None, None, 0

    @staticmethod
    def context(obs: dict[str, Any]) -> tuple[int, np.ndarray, np.ndarray, int]:
        """(task id, T_atlas, T_base_torso, episode seed) of an observation with :data:`CONTEXT_KEYS` (the
        registration is estimated from the last two once an episode, by :meth:`update`).

        Raises:
            ViewInputError: naming the keys it lacks (the runner gives them to a policy with ``privileged``).
        """
        missing = [k for k in CONTEXT_KEYS if k not in obs]
        if missing:
            raise ViewInputError(
                f"this checkpoint has view_input=True: it computes {', '.join(VIEW_INPUTS)} from its B-mode frames in "
                f"the estimated registration, and the observation lacks {', '.join(missing)} (of "
                f"{', '.join(CONTEXT_KEYS)}; the episode runner gives them to a policy with privileged=True, "
                f"which VLAPolicy declares for such a checkpoint, privileges {', '.join(PRIVILEGES)})")
        return (int(obs[CONTEXT_KEYS[2]]), np.asarray(obs[CONTEXT_KEYS[1]], float),
                np.asarray(obs[CONTEXT_KEYS[0]], float), int(obs[CONTEXT_KEYS[3]]))

    def update(self, obs: dict[str, Any], context: tuple | None = None) -> np.ndarray:
        """Feed one observation (B-mode, state, force and :data:`CONTEXT_KEYS`, or their :meth:`context` given
        apart); returns its (6,) float32 numbers. The episode's first sets its task, atlas plane and estimated
        registration (``controllers.perception.registration.estimated_registration``)."""
        task_id, T_atlas, T_base_torso, seed = context or self.context(obs)
        if self._perception is None:
            self._perception = shipped_perception()
        segment, quality = self._perception
        bmode = np.asarray(obs[spec.ULTRASOUND])
        if self.tracker is None:
            from controllers.perception.registration import estimated_registration

            self.tracker = ViewInputTracker(quality, task_id, T_atlas, bmode.shape)
            self.inv_torso = np.linalg.inv(estimated_registration(T_base_torso, seed, T_atlas[:3, 3]))
        self.frames += 1
        classes = segment(bmode) if on_skin(obs[spec.FORCE]) else None
        return self.tracker.step(classes, self.inv_torso @ probe_pose(obs[spec.STATE]))


_SHIPPED: list = []  # the shipped segmenter, loaded once per process (forks and episodes share it: it is stateless)


def shipped_perception() -> tuple:
    """(segment, quality) of the shipped segmenter (``checkpoints/segmentation``), loaded once."""
    if not _SHIPPED:
        from controllers.perception.segmenter import ImageQuality, Segmenter

        segmenter = Segmenter()
        _SHIPPED.append((segmenter.segment, ImageQuality(segmenter)))
    return _SHIPPED[0]


def episode_view_inputs(segment, quality, bmodes: Sequence, T_base_probe: np.ndarray, skin: np.ndarray,
                        task_id: int, T_atlas: np.ndarray, T_base_torso_est: np.ndarray, stride: int) -> np.ndarray:
    """:data:`VIEW_INPUTS` of one episode's frames, in order: the tracker is fed frames 0, ``stride``, 2·``stride``
    … (the chunk requests of a policy re-planning every ``stride`` steps) and every frame takes the numbers after
    the last frame fed at or before it (causal).

    Args:
        segment: class image of a B-mode frame (``Segmenter.segment``); quality: an ``ImageQuality``.
        bmodes: the frames' B-mode images (H, W) uint8 (indexable; only the fed ones are read).
        T_base_probe: (n, 4, 4) probe poses; skin: (n,) bool, frames segmented (else off the skin).
        task_id, T_atlas: the task and its atlas plane; T_base_torso_est: the estimated registration.
        stride: frames between two chunk requests (``replan_steps``), >= 1.

    Returns:
        (n, 6) float32.
    """
    n = len(T_base_probe)
    out = np.zeros((n, len(VIEW_INPUTS)), np.float32)
    if n == 0:
        return out
    inv_torso = np.linalg.inv(np.asarray(T_base_torso_est, float))
    tracker = None
    for i in range(0, n, int(stride)):
        image = np.asarray(bmodes[i])
        if tracker is None:
            tracker = ViewInputTracker(quality, task_id, T_atlas, image.shape)
        out[i:i + int(stride)] = tracker.step(segment(image) if skin[i] else None, inv_torso @ T_base_probe[i])
    return out


def view_stats(features: np.ndarray, counted: np.ndarray | None = None) -> dict[str, list[float]]:
    """``{"mean", "std"}`` of (n, 6) numbers over the rows ``counted`` (all by default): the checkpoint's ``view``
    normalisation statistics (``vla.normalize``)."""
    x = np.asarray(features, np.float64)
    if counted is not None:
        x = x[np.asarray(counted, bool)]
    if not len(x) or not np.isfinite(x).all():
        raise ValueError(f"view statistics need finite rows, got {len(x)} rows"
                         f"{'' if np.isfinite(x).all() else ' with NaN or inf'}")
    return {"mean": [float(v) for v in x.mean(0)], "std": [float(v) for v in x.std(0)]}
