"""scripts/task5_hold_figures.py classifies a hand-made trace's acceptable runs by what ended them (the sweep, the
search with the probe moving or at rest) and measures the pose at a fixed goal; scripts/task5_hold_table.py pairs an
option's lines with the default's."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture
def figures(monkeypatch, load_script):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # its sibling task5_hold_trace (and that one's result_lines)
    yield load_script("task5_hold_figures")
    for name in ("task5_hold_trace", "result_lines", "task5_validation_pair"):
        sys.modules.pop(name, None)


def _trace(n: int = 80) -> dict:
    """Steps 0-9 a sweep (phase 3) with an acceptable run 2-7; then the search (phase 4): an acceptable run 20-29 that
    ends with the probe moving to a new goal (goal 2 from step 26), and one 40-49 at rest at goal 3 that the breath
    ends (offset 9 mm at step 50); the angle at goal 3 wobbles by 0.2 deg."""
    z = np.zeros(n)
    tr = {k: z.copy() for k in ("visible", "angle_rad", "offset_m", "ok", "in_band", "phase", "goal", "dev_rot_deg",
                                "dev_lat_mm", "goal_angle_deg", "fx", "fy", "fz", "tx", "ty", "tz")}
    tr["in_band"][:] = 1.0
    tr["visible"][:] = 0.9
    tr["phase"][:10], tr["phase"][10:] = 3, 4
    tr["goal"][:10], tr["goal"][10:26], tr["goal"][26:40], tr["goal"][40:] = np.nan, 1, 2, 3
    tr["dev_rot_deg"][:10] = tr["dev_lat_mm"][:10] = np.nan
    tr["dev_rot_deg"][26:36] = 3.0  # transit to goal 2
    for a, b in ((2, 8), (20, 30), (40, 50)):
        tr["ok"][a:b] = 1.0
    tr["visible"][8] = 0.5
    tr["visible"][30] = 0.5
    tr["offset_m"][50] = 0.009
    tr["angle_rad"][40:] = np.radians(5.0 + 0.2 * (np.arange(n - 40) % 2))
    return tr


def test_the_runs_are_classified_by_what_ended_them(figures):
    runs = figures.broken_runs(_trace())
    assert runs == [("sweep", 6, 0), ("search: probe moving -> visible", 10, 4),
                    ("search: probe at rest at one goal -> offset", 10, 0)]


def test_the_pose_at_a_fixed_goal(figures):
    still = {round(s["steps"]): s for s in figures.still_stretches(_trace())}
    assert set(still) == {16, 4, 40}  # goal 1 (16 steps), goal 2 after its transit (4), goal 3 (40)
    assert still[40]["angle_spread"] == pytest.approx(0.2)
    assert still[16]["angle_spread"] == 0.0 and not still[40]["dwell"]


def test_the_table_pairs_an_option_with_its_default(tmp_path, monkeypatch, load_script):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    table = load_script("task5_hold_table")
    lines = [{"arm": "admittance?perception=learned", "episode": e, "success": s, "steps": k}
             for e, s, k in (("a", True, 100), ("b", True, 200), ("c", False, None))]
    option = [{**r, "arm": r["arm"] + "&pause=best"} for r in lines]
    option[1] = {**option[1], "success": False, "steps": None}
    option[2] = {**option[2], "success": True, "steps": 500}
    for name, rows in (("d.jsonl", lines), ("o.jsonl", option)):
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = table.table(table.outcomes(str(tmp_path / "d.jsonl"), "&pause=best"),
                       table.outcomes(str(tmp_path / "o.jsonl"), "&pause=best"))
    assert "| `admittance?perception=learned` | 3 | 2 | 2 | 1 / 1 | 1 | gained c; lost b |" in text
