"""scripts/task5_failure_protocol.py keeps the two failure kinds, chooses pairs so that each meets every lying
position, and writes a protocol the scenario model accepts."""

import pytest

from scenarios.protocol.model import Scenario


@pytest.fixture
def builder(load_script):
    return load_script("task5_failure_protocol")


def _row(ok, acceptable):
    return {"standard_ok": str(ok), "acceptable": str(acceptable)}


def _screen(sid, body, stops=True, start_ok=False, over=3):
    return {"subject": sid, "body": body, "summary": {"stops": stops, "start_ok": start_ok, "over": over}}


def test_the_kinds_and_the_defects(builder):
    atlas = {(600, "slim", 5): _row(False, True), (601, "slim", 5): _row(False, False),
             (602, "slim", 5): _row(True, True), (603, "slim", 5): _row(True, True), (604, "normal", 5): _row(True, True)}
    screen = [_screen(602, "slim"), _screen(603, "slim", start_ok=True), _screen(604, "normal", over=0),
              _screen(601, "slim")]
    assert builder.select(atlas, screen) == {(600, "slim"): "standard", (602, "slim"): "over-count"}


def test_each_pair_meets_every_lying_position(builder):
    kept = {(s, "slim"): "over-count" for s in (600, 601, 602)} | {(s, "slim"): "standard" for s in (610, 611)}
    kept[(620, "obese")] = "standard"
    chosen = builder.choose(kept, per_body=3)  # 3 is a multiple of 3: one fewer
    assert sorted(chosen) == [(600, "slim"), (610, "slim"), (620, "obese")]
    chosen = builder.choose(kept, per_body=4)
    assert sorted(k for k in chosen if k[1] == "slim") == [(600, "slim"), (601, "slim"), (610, "slim"), (611, "slim")]
    scenario = Scenario.from_dict(builder.protocol(chosen, 12, 549000))
    plans = scenario.expand()
    assert len(plans) == 24
    for pair in chosen:
        lying = [p.lying_position for p in plans if (p.subject, p.body_type) == pair]
        assert sorted(set(lying)) == ["higher", "lower", "nominal"]
