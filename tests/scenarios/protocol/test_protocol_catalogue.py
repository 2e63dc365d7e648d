"""The scenario catalogue: protocol sizes, balance, serialisation, and errors on malformed files."""

import json
from collections import Counter

import pytest

from scenarios.protocol import SCENARIOS, Scenario, ScenarioError, get_scenario, load_scenario_file, resolve_scenario
from scenarios.protocol.builtin import HERE
from twin.spec import BODY_TYPES, LYING_POSITIONS, START_DIRECTIONS, UnknownNameError


def test_paper_protocol_is_45_trials_per_task_15_per_bmi_class_on_held_out_subjects():
    plans = get_scenario("paper").expand()
    assert len(plans) == 5 * 45
    for task in range(1, 6):
        mine = [p for p in plans if p.task == task]
        assert Counter(p.body_type for p in mine) == {b: 15 for b in BODY_TYPES}
        assert set(p.start_direction for p in mine) == set(START_DIRECTIONS)
        for body in BODY_TYPES:  # each lying position 5 times per class
            assert Counter(p.lying_position for p in mine if p.body_type == body) == {k: 5 for k in LYING_POSITIONS}
    assert all(p.subject not in range(10) for p in plans)
    assert len({p.seed for p in plans}) == len(plans) and len({p.episode_id for p in plans}) == len(plans)


def test_quick_has_30_episodes_and_robustness_covers_every_disturbance_per_task():
    quick = get_scenario("quick").expand()
    assert len(quick) == 30 and len({(p.task, p.start_direction) for p in quick}) == 30
    robust = get_scenario("robustness").expand()
    for task in range(1, 6):
        count = Counter(p.condition for p in robust if p.task == task)
        assert count == {"lying_higher": 3, "lying_lower": 3, "deep_breathing": 3, "patient_shift": 3}
    shifted = [p for p in robust if p.condition == "patient_shift"]
    assert all(p.patient_shift_m == pytest.approx(0.03) for p in shifted)
    assert {p.breathing for p in robust if p.condition == "deep_breathing"} == {"deep"}


def test_expansion_is_deterministic_and_seeds_follow_the_formula():
    a, b = get_scenario("quick").expand(), get_scenario("quick").expand()
    assert a == b
    body_index = {b: i for i, b in enumerate(BODY_TYPES)}
    assert all(p.seed == 10_000 * p.task + 1_000 * body_index[p.body_type] + p.trial for p in a)
    shifted = get_scenario("quick", base_seed=7).expand()
    assert [p.seed - 7 for p in shifted] == [p.seed for p in a]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_builtins_round_trip_and_match_their_json_file(name, tmp_path):
    scenario = get_scenario(name)
    assert json.loads((HERE / f"{name}.json").read_text()) == scenario.to_dict()
    assert Scenario.from_dict(json.loads(json.dumps(scenario.to_dict()))) == scenario
    scenario.save(tmp_path / "s.json")
    assert resolve_scenario(str(tmp_path / "s.json")) == scenario
    rebuilt = get_scenario(name, trials_per_body_type=1, tasks=[2])
    assert len(rebuilt.expand()) == len(rebuilt.body_types) and rebuilt.tasks == (2,)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_builtin_docstrings_have_task_randomizations_success(name):
    doc = SCENARIOS[name].__doc__
    for section in ("Task:", "Randomizations:", "Success:"):
        assert section in doc, f"{name} docstring lacks {section}"


def _write(tmp_path, **changes):
    data = get_scenario("quick").to_dict()
    for key, value in changes.items():
        if value is KeyError:
            data.pop(key)
        else:
            data[key] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("changes, field, valid", [
    ({"conditions": [{"name": "x", "lying_position": "sideways"}]}, "conditions[0].lying_position",
     "nominal, higher, lower"),
    ({"conditions": [{"name": "x", "breathing": "panting"}]}, "conditions[0].breathing", "none, normal, deep"),
    ({"subjects": {"heavy": [101]}}, "subjects.heavy", "slim, normal, obese"),
    ({"subjects": {"slim": [3]}}, "subjects.slim", "outside 0-9, 20-99"),
    ({"subjects": {"slim": [25]}}, "subjects.slim", "outside 0-9, 20-99"),
    ({"tasks": [1, 7]}, "tasks", "[1, 2, 3, 4, 5]"),
    ({"trials_per_body_type": 0}, "trials_per_body_type", "1-999"),
    ({"trial_count": 3}, "trial_count", "trials_per_body_type"),
    ({"tasks": KeyError}, "tasks", "required fields"),
    ({"start_directions": [0, 9]}, "start_directions", "[0, 1, 2, 3, 4, 5, 6, 7]"),
    ({"conditions": [{"name": "x", "patient_shift_m": 0.5}]}, "conditions[0].patient_shift_m", "[-0.1, 0.1]"),
    ({"max_duration_s": "long"}, "max_duration_s", "null"),
    ({"held_force": "on"}, "held_force", "true (the held-force governor on) or false"),
    ({"held_force": 1}, "held_force", "null (the runner's default)"),
])
def test_a_malformed_scenario_file_names_the_field_and_the_valid_values(tmp_path, changes, field, valid):
    path = _write(tmp_path, **changes)
    with pytest.raises(ScenarioError) as info:
        load_scenario_file(path)
    assert info.value.field == field
    message = str(info.value)
    assert str(path) in message and repr(field) in message and valid in message


def test_unreadable_files_and_unknown_names(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario_file(path)
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario_file(tmp_path / "missing.json")
    with pytest.raises(UnknownNameError, match="Did you mean 'paper'"):
        get_scenario("papr")


def test_plans_become_runner_specs():
    episode = pytest.importorskip("scenarios.runner.episode")
    plan = get_scenario("robustness").expand()[3]
    spec = plan.to_episode_spec()
    assert isinstance(spec, episode.EpisodeSpec)
    assert (spec.task, spec.subject, spec.seed, spec.body_type, spec.lying_position, spec.start_direction,
            spec.breathing, spec.patient_shift_m, spec.max_duration_s) == (
        plan.task, plan.subject, plan.seed, plan.body_type, plan.lying_position, plan.start_direction,
        plan.breathing, plan.patient_shift_m, plan.max_duration_s)


def test_the_held_force_switch_reaches_every_plan_and_its_runner_spec():
    # unset, the protocol's JSON and its plans' are what they were before the switch existed (sweeps resume)
    quick = get_scenario("quick")
    assert "held_force" not in quick.to_dict() and "held_force" not in quick.expand()[0].to_dict()
    assert quick.expand()[0].to_episode_spec().held_force is None
    for value in (True, False):
        on = quick.replace(held_force=value)
        assert Scenario.from_dict(on.to_dict()) == on and on.to_dict()["held_force"] is value
        plans = on.expand()
        assert {p.held_force for p in plans} == {value} and plans[0].to_dict()["held_force"] is value
        assert plans[0].to_episode_spec().held_force is value
