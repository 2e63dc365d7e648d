"""Collection refuses a plan entry whose labeller target view fails the task's criterion (a twin defect)."""

import numpy as np

from scenarios.dataset.sources import refuse_defect
from scenarios.protocol.collection import PlanEntry
from twin.views import success_set

def test_an_entry_whose_teacher_view_passes_is_collected():
    assert refuse_defect(PlanEntry(2, 5, 0, 0, "nominal")) is None

def test_an_entry_whose_teacher_view_fails_is_refused_for_good(monkeypatch):
    failing = success_set.View(np.eye(4), 0.41, 0.0, 0.0, False, -0.47)
    monkeypatch.setattr(success_set, "teacher_view", lambda subject, task: failing)
    episode = refuse_defect(PlanEntry(2, 5, 0, 0, "nominal"))
    assert episode is not None and not episode.frames and not episode.kept and not episode.retry
    assert episode.metrics["stop_reason"] == "teacher_target_not_acceptable"
    assert "0.41" in episode.metrics["error"]
