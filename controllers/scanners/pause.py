"""Task 5's pause at a good view of the learned scanner (``pause=``): hold a new best view for the success hold before
the compass search steps on from it.

The success rule asks for the view held acceptable for ``hold_steps`` (1 s at 15 Hz, ``twin.tasks.SUCCESS_HOLD_S``),
but the compass search stays at a candidate only for its settle and measure frames (2 + 3 steps at the goal): an
improving candidate becomes the best and the search at once tries the next step from it. On the stratified validation
layout's first 40 task-5 episodes the acceptable runs that broke in the search broke with the probe moving to the next
candidate on 10 of 11 (admittance) and 21 of 22 (hybrid), none at a pose held still (the breath broke one each), and
at a fixed goal both controllers hold the plane's angle within 0.01° (median; at most 0.65° and 0.90°):
``scripts/task5_hold_trace.py``, docs/results/task5-hold/. So the view is lost to the search's next step, not to the
controller's hold. A sonographer who sees a good image holds the probe still before trying to better it.

``pause=best``: where the search's starting view or an improving candidate scores at least ``PAUSE_LEVEL`` (the
rule's visible share, which the learned share estimates), the probe stays there ``PAUSE_STEPS`` more steps at the goal
before the next candidate; nothing of the search's choice changes (the same scores compared, the same next candidate),
only when it goes on. Task 5 only (where the survey ran), learned perception only. ``off`` (the default) is the search
as before. Not adopted: on the stratified layout's first 40 task-5 episodes it gained none and lost one (admittance,
validation subject 168 as obese: the later frames at another phase of the breath, another path), failing the declared
rule's first condition (docs/results/task5-hold/).
"""

from __future__ import annotations

import numpy as np

from twin.tasks import TASKS, Tolerance

PAUSES = ("off", "best")
DEFAULT_PAUSE = "off"
PAUSE_LEVEL = Tolerance.visible_frac  # the success rule's share (0.6): the learned share is its estimate
PAUSE_STEPS = TASKS[5].hold_steps  # the success hold (15 steps): with the 5 of the measurement, 20 at the goal


def check_pause(pause: str | None, perception: str) -> str:
    """``pause`` (default ``DEFAULT_PAUSE``) if one of ``PAUSES`` (``best`` with ``perception="learned"`` only), else a
    ValueError naming them."""
    pause = DEFAULT_PAUSE if pause is None else pause
    if pause not in PAUSES or (pause != "off" and perception != "learned"):
        raise ValueError(f"pause must be one of {', '.join(PAUSES)} (best with perception=learned only), got "
                         f"{pause!r} with perception={perception!r}")
    return pause


class SearchPause:
    """The pause of ``search.PlaneSearchScanner`` (a mixin: it reads ``pause``, ``swept``, ``p`` and ``candidate``).

    ``paused`` is None or ``[the candidate the search chose next, the steps at the goal still to wait]``.
    """

    paused: list | None = None

    def _pause_at_best(self, score: float) -> None:
        """After the search took ``score``'s view as its best and chose the next candidate: with ``pause=best``, on
        task 5 (the survey swept a window), where ``score`` is at least ``PAUSE_LEVEL``, the goal stays at the best
        for ``PAUSE_STEPS`` steps first."""
        if self.pause != "best" or not self.swept or score < PAUSE_LEVEL:
            return
        self.paused = [self.candidate, PAUSE_STEPS]
        self.candidate = np.array(self.p, dtype=float)

    def _pausing(self, at_goal: bool) -> bool:
        """Whether this step is a pause's (the search scores nothing); a step at the goal counts, and after the last
        one the candidate chosen before the pause becomes the goal."""
        if self.paused is None:
            return False
        if at_goal:
            self.paused[1] -= 1
            if self.paused[1] <= 0:
                self.candidate, self.paused = self.paused[0], None
                self.scores, self.wait = [], 0
        return True
