"""Loading the built-in scenarios: their default arguments live in the JSON file named after each."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from scenarios.protocol.model import Scenario, load_scenario_file

HERE = Path(__file__).resolve().parent


def builtin(name: str, /, **overrides: Any) -> Scenario:
    """The built-in scenario ``name`` (its ``<name>.json``) with some fields replaced.

    Raises:
        ScenarioError: an override names an unknown field or gives an invalid value.
    """
    scenario = load_scenario_file(HERE / f"{name}.json")
    return scenario.replace(**overrides) if overrides else scenario
