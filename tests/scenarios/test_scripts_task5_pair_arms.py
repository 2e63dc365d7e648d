"""scripts/task5_pair_arms.py pairs each arm of a sweep with the base arm of its own scanner, episode by episode."""

import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture
def pair_arms(monkeypatch, load_script):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # its sibling task5_pair_records
    yield load_script("task5_pair_arms")
    sys.modules.pop("task5_pair_records", None)


def _rec(arm, ep, success, steps, seed=1):
    plan = {"subject": 560, "body_type": "slim", "seed": seed, "start_direction": 0, "lying_position": "nominal",
            "breathing": "normal", "task": 5}
    return {"arm": arm, "episode_id": ep, "success": success, "metrics": {"timesteps": steps}, "plan": plan}


def test_the_base_is_the_same_query_on_the_arms_scanner(pair_arms):
    base = "hybrid?perception=learned"
    assert pair_arms.base_of("admittance?perception=learned&share=own", base) == "admittance?perception=learned"
    assert pair_arms.base_of("hybrid?perception=learned&share=own", base) == base


def test_discordant_episodes_and_plans(pair_arms):
    base, arm = "hybrid?perception=learned", "hybrid?perception=learned&share=own"
    recs = {(r["arm"], r["episode_id"]): r for r in [
        _rec(base, "t5-slim-000", True, 100), _rec(arm, "t5-slim-000", True, 100),
        _rec(base, "t5-slim-001", False, None), _rec(arm, "t5-slim-001", True, 700),
        _rec(base, "t5-slim-002", True, 90), _rec(arm, "t5-slim-002", False, None)]}
    line = pair_arms.pair(recs, arm, base)
    assert (line["base_successes"], line["successes"], line["same_step"]) == (2, 2, 1)
    assert line["base_only"] == ["t5-slim-002"] and line["arm_only"] == ["t5-slim-001"]
    assert line["mcnemar_p"] == 1.0 and line["successes_by_pair"] == {"560-slim": 2}
    recs[(arm, "t5-slim-000")] = _rec(arm, "t5-slim-000", True, 100, seed=2)
    with pytest.raises(SystemExit, match="plans differ"):
        pair_arms.pair(recs, arm, base)
