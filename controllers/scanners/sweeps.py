"""The scanners' elevation sweeps and task 5's acoustic-window survey (a part of ``search.PlaneSearchScanner``).

A sweep slides the imaging plane in elevation to each end in turn (``sweep_targets``), recording the quality of each
frame with its offset from the window's base pose, and the search then starts from the 3 mm bin (``SWEEP_BIN_M``) of
offsets with the best mean quality. On task 5 the sweep is the survey's (controllers.scanners.survey): each window is
swept in turn until one shows ``good_window`` of the section, and the search goes on from the best window swept; the
learned scanner rescores each swept frame round the hilum located so far, or by the share of its own section
(``share=own``, controllers.perception.own_section). ``SweepSurvey`` is a mixin of ``search.PlaneSearchScanner``: it
reads the scanner's state (``quality``, ``torso_frame``, ``base_pose``, the hilum estimate and the survey's lists).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.scanners.base import increments_towards, local_pose, normal_force, probe_pose
from controllers.scanners.hilum_modes import learned_score
from controllers.scanners.survey import SURVEY_SWEEP_M, TARGET_STEPS, WIDE_SWEEP_M, better_window

SWEEP_BIN_M = 0.003
MAX_OFFSET = np.array([0.03, np.radians(25.0), np.radians(30.0), 0.04, np.radians(25.0)])


def goal_pose(T_atlas: np.ndarray, p: np.ndarray) -> np.ndarray:
    """T_torso_probe of search parameters p = (sy, fan, yaw, sx, rock) around the atlas pose."""
    return T_atlas @ local_pose(dx=p[3], dy=p[0], yaw=p[2], fan=p[1], rock=p[4])


class SweepSurvey:
    """The sweep phase and the task-5 survey of ``search.PlaneSearchScanner`` (the module docstring)."""

    def _sweep_chunk(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Slide in elevation to each sweep end in turn, recording (offset, quality); then pick the best offset."""
        T_now = probe_pose(obs)
        T_base_torso = self.torso_frame(obs)
        T_atlas = self.base_pose(obs)
        offset = float((np.linalg.inv(T_base_torso @ T_atlas) @ T_now)[1, 3])
        if not self.transit:
            self.sweep_samples.append((offset, self.quality(obs)))
            self.sweep_frames.append(self.frame)
            if self.hilum is not None:
                self.hilum.add(*self.frame)
        target = np.zeros(5)
        target[0] = 0.0 if self.transit else self.sweep_targets[0]
        T_goal = T_base_torso @ goal_pose(T_atlas, target)
        actions, lin, ang = increments_towards(T_now, T_goal, self.horizon, self.search_speed, self.search_rad,
                                               lateral=True)
        self.target_steps += 1
        gives_up = self.target_steps > TARGET_STEPS and (self.base is not None or self.widening)
        if (lin < 0.0015 and ang < 0.02) or gives_up:
            self.target_steps = 0
            if self.transit:
                self.transit = False
            else:
                self.sweep_targets.pop(0)
            if not self.sweep_targets:
                self._sweep_done()
        return self.keeper.apply(actions, normal_force(obs))

    def _sweep_done(self) -> None:
        """After a sweep: the next window of the survey, or the search from the best elevation (of the best
        window)."""
        offset, score = self._best_sweep_bin(self.sweep_samples, self.sweep_frames)
        if self.surveying:  # task 5: keep the best window so far, then sweep the next or go on from the best
            self.swept.append((self.base, self.sweep_samples, self.sweep_frames))
            self.surveyed = self._best_window()
            if self.windows and not self._survey_ends():
                self.base, self.transit = self.windows.pop(0), True
                self.sweep_targets, self.sweep_samples, self.sweep_frames = [-SURVEY_SWEEP_M, SURVEY_SWEEP_M], [], []
                return
            _, offset, self.base = self.surveyed
            self.surveying = False
            if self.hilum is not None and self.hilum.point() is None:  # no sweep showed the hilum: sweep wider
                self.widening, self.transit = True, True
                self.sweep_targets, self.sweep_samples, self.sweep_frames = [-WIDE_SWEEP_M, WIDE_SWEEP_M], [], []
                return
        if self.tilt == "depth" and self.swept:  # task 5, tilt=depth: the window turned to the kidney's axis
            offset = self._turn_window(offset)
        elif self.tilt in ("bound", "turn", "try") and self.swept:  # task 5: no step tilting the plane further
            offset = self._bound_tilt(offset)
        self.widening = False
        self.p = np.zeros(5)
        self.p[0] = offset
        self.candidate = self.p.copy()
        self.goto("search")

    def _turn_window(self, offset: float) -> float:
        """``tilt=depth``: the chosen window turned about its array axis by the sweep's tilt estimate (controllers.
        scanners.tilt; ``self.tilt_estimate`` keeps it) and the elevation offset the search starts from (0 where the
        window was turned: the turned window holds it)."""
        from controllers.scanners.tilt import corrected_window

        chosen = self.base
        if self.widening:
            frames, sweep_m = self.sweep_frames, WIDE_SWEEP_M
        else:
            index = next(i for i, entry in enumerate(self.swept) if entry[0] is chosen)
            frames, sweep_m = self.swept[index][2], (self.sweep_m if index == 0 else SURVEY_SWEEP_M)
        task_id, T_atlas = self._task_atlas
        T_window = T_atlas if chosen is None else chosen
        turned, self.tilt_estimate = corrected_window(task_id, T_window, T_atlas, offset, frames, sweep_m,
                                                      self._image_quality.segmenter)
        if turned is None:
            return offset
        self.base = turned
        return 0.0

    def _bound_tilt(self, offset: float) -> float:
        """``tilt=bound|turn|try``: the search's fan and yaw bounds from the survey's windows' tilt estimates
        (controllers.scanners.tilt; ``self.tilt_estimate`` keeps the fan part, ``self.tilt_bound`` the bounds), and for
        ``turn`` and ``try`` the chosen window turned by the estimate where it is large enough; the elevation offset
        the search starts from (0 where the window was turned: the turned window holds it)."""
        from controllers.scanners.tilt import bounded_limits, plane_tilt, turn_of, turned_window, window_tilts

        task_id, T_atlas = self._task_atlas
        tilts = window_tilts(task_id, T_atlas, self.swept, self.sweep_m, SURVEY_SWEEP_M, self._image_quality.segmenter)
        chosen = T_atlas if self.base is None else self.base
        fan, yaw = plane_tilt(chosen, tilts)
        self.tilt_estimate, self.tilt_bound = fan, bounded_limits(self.limits, fan, yaw)
        turn = turn_of(fan, yaw) if self.tilt in ("turn", "try") else None
        if turn is None:
            return offset
        frames = next(entry[2] for entry in self.swept if entry[0] is self.base)
        if self.tilt == "try":
            self.turn_fallback = (self.base, offset)
        self.base = turned_window(chosen, offset, [f for f in frames if f is not None], *turn)
        return 0.0

    def _turn_rejected(self, score: float) -> bool:
        """``tilt=try``, the turned window's first view scored ``score``: under ``tilt.TURN_KEEP`` of the survey's best
        bin, the window as it was back, the search from its best elevation without a bound (True); else the turn kept
        (False, as where nothing was turned)."""
        from controllers.scanners.tilt import TURN_KEEP

        if self.turn_fallback is None:
            return False
        (base, offset), self.turn_fallback = self.turn_fallback, None
        if score >= TURN_KEEP * self.surveyed[0]:
            return False
        self.base, self.tilt_bound = base, None
        self.p = np.zeros(5)
        self.p[0] = offset
        self.candidate, self.scores, self.wait = self.p.copy(), [], 0
        return True

    def _survey_ends(self) -> bool:
        """Whether the survey stops at the windows swept so far: the best shows ``good_window`` of the section and,
        where the learned scanner locates the hilum, the sweeps have located it. A thin estimate (under
        ``hilum.MIN_POINTS`` hilum pixels: no frame showed the vessels leaving the kidney, a rib shadowed the hilum
        or it lay beyond the sweep) leaves only the share round the atlas hilum, capped at 1 where the oracle saw a
        third of the section (validation subjects 11 and 15), so the next window is swept too. With every window
        swept and the estimate still thin, the chosen window is swept once more over ±``WIDE_SWEEP_M``
        (``_sweep_done``); where that shows no hilum either, the score stays the share round the atlas hilum
        (``_learned_share``: the score of ``hilum=atlas``)."""
        score = self._own_window_score() if self.share == "own_stop" else self.surveyed[0]
        if score < self.good_window:
            return False
        return self.hilum is None or self.hilum.point() is not None

    def _own_window_score(self) -> float:
        """``share=own_stop``: the best-bin score of the window the survey would choose (``surveyed``, ranked by the
        search's share), each frame scored by the share of the subject's own section."""
        _, samples, frames = next(entry for entry in self.swept if entry[0] is self.surveyed[2])
        return self._best_sweep_bin(samples, frames, own=True)[1]

    def _best_window(self) -> tuple[float, float, np.ndarray | None]:
        """(best-bin quality, its offset, base) of the best window swept, in the order swept (``better_window``);
        the learned scanner rescores each with the hilum located so far."""
        best: tuple[float, float, np.ndarray | None] = (-1.0, 0.0, None)
        for base, samples, frames in self.swept:
            offset, score = self._best_sweep_bin(samples, frames)
            if best[0] < 0.0 or better_window(score, best[0], self.window_gain):
                best = (score, offset, base)
        return best

    def _best_sweep_bin(self, samples: list, frames: list, own: bool | None = None) -> tuple[float, float]:
        """(centre, mean quality) of the bin of elevation offsets with the highest mean quality over a sweep
        (learned, task 5: each frame rescored round the hilum located so far)."""
        own = self.surveying and self.share == "own" if own is None else own
        if own:  # the survey's windows and bins by the share of the own section
            samples = [(y, learned_score(*self._learned_terms(c, T, own=True), self.hilum_mode))
                       for (y, _), (c, T) in zip(samples, frames)]
        elif self.hilum is not None and self.hilum.point() is not None:
            samples = [(y, self._learned_share(c, T)) for (y, _), (c, T) in zip(samples, frames)]
        y, q = np.array(samples).T
        bins = np.round(y / SWEEP_BIN_M).astype(int)
        means = {b: float(q[bins == b].mean()) for b in np.unique(bins)}
        best = max(means, key=lambda b: (means[b], -abs(b)))  # ties: the bin nearest the atlas
        return float(np.clip(best * SWEEP_BIN_M, -MAX_OFFSET[0], MAX_OFFSET[0])), means[best]
