"""The scenario catalogue: declarative comparison protocols and their expansion into episodes.

Built-ins (each a function whose docstring has the sections Task, Randomizations, Success; defaults in the
JSON file of the same name): ``paper`` (the paper's protocol), ``quick`` (the default main job), ``robustness``
(lying positions, deep breathing, a patient shift), ``faults`` (sensor, policy and patient faults), ``population``
(45 held-out subjects, one trial per task each).
``get_scenario("quick", trials_per_body_type=1)`` rebuilds a
scenario from its name and arguments; ``resolve_scenario`` also accepts the path of a JSON file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from scenarios.protocol.faults import faults
from scenarios.protocol.model import (
    BREATHING_MODES,
    Condition,
    EpisodePlan,
    Scenario,
    ScenarioError,
    load_scenario_file,
)
from scenarios.protocol.paper import paper
from scenarios.protocol.population import population
from scenarios.protocol.quick import quick
from scenarios.protocol.robustness import robustness
from twin.spec import UnknownNameError

SCENARIOS: dict[str, Callable[..., Scenario]] = {"quick": quick, "paper": paper, "robustness": robustness,
                                                 "faults": faults, "population": population}


def available_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return list(SCENARIOS)


def get_scenario(name: str, /, **overrides: Any) -> Scenario:
    """A built-in scenario by name, with some fields replaced.

    Raises:
        UnknownNameError: not a built-in name (lists them and the closest).
        ScenarioError: an invalid override.
    """
    if name not in SCENARIOS:
        raise UnknownNameError("scenario", name, available_scenarios())
    return SCENARIOS[name](**overrides)


def held_out_subject_ids() -> set[int]:
    """Every subject id a built-in evaluation protocol scans (never to be trained on)."""
    return {i for make in SCENARIOS.values() for ids in make().subjects.values() for i in ids}


def resolve_scenario(name_or_path: str, /, **overrides: Any) -> Scenario:
    """A built-in scenario name or the path of a scenario JSON file (``*.json``), with fields replaced."""
    if name_or_path.endswith(".json") or Path(name_or_path).exists():  # a folder: load_scenario_file says so
        scenario = load_scenario_file(name_or_path)
        return scenario.replace(**overrides) if overrides else scenario
    return get_scenario(name_or_path, **overrides)


__all__ = ["BREATHING_MODES", "Condition", "EpisodePlan", "SCENARIOS", "Scenario", "ScenarioError",
           "available_scenarios", "faults", "get_scenario", "held_out_subject_ids", "load_scenario_file", "paper",
           "population", "quick", "resolve_scenario", "robustness"]
