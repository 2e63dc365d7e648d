"""What the learned task scanner believed about its last frame (``view_belief``, a part of
``search.PlaneSearchScanner``, moved here to keep search.py within its length): the runner records it per step
(``scenarios.runner.belief``)."""

from __future__ import annotations

import math

BELIEF_PHASES = ("approach", "contact", "settle", "sweep", "search", "dwell", "slides")  # view_belief's scanner_phase


class ViewBelief:
    """``view_belief`` of ``search.PlaneSearchScanner`` (it reads the scanner's ``_image_quality``, ``_view``, ``best``,
    ``surveyed``, ``phase`` and ``hilum``)."""

    def view_belief(self) -> dict[str, float] | None:
        """What the learned scanner believed about the frame of its last call (None for the oracle's, whose score is
        the recorded ``visible_frac``): the runner records it per step beside the oracle's view terms
        (``scenarios.runner.belief``). ``scanner_score`` is what the search maximises (NaN where that call scored no
        frame: approach, contact, a transit between windows), ``scanner_share`` its share of the atlas's section,
        ``scanner_hilum_distance_m`` the located hilum's distance from the imaging plane (NaN without one, or in
        a mode outside ``PLANE_TERM_HILUMS``), ``scanner_best`` the compass search's best score (-1 before it has one),
        ``scanner_survey_best`` the survey's best window's best-bin score, ``scanner_phase`` the index in
        ``BELIEF_PHASES`` and ``scanner_hilum_points`` the hilum pixels located so far."""
        if self._image_quality is None:
            return None
        score, share, distance = self._view or (math.nan, math.nan, math.nan)
        return {"scanner_score": score, "scanner_share": share, "scanner_hilum_distance_m": distance,
                "scanner_best": float(self.best), "scanner_survey_best": float(self.surveyed[0]),
                "scanner_phase": float(BELIEF_PHASES.index(self.phase)),
                "scanner_hilum_points": float(self.hilum.n_points if self.hilum is not None else 0)}
