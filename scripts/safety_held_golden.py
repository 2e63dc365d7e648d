"""The golden episodes the held-force governor changes, with and without it: where and how much the limit acts.

Runs tests/scenarios/test_golden_episodes.py's ``admittance`` (task 3, obese subject 103, deep breathing) and
``plugin`` (PressAlongProbeZ at 2 mm per step) cases twice, with the supervisor's default limits and with the
governor off (``SafetyLimits(held=None)``), and prints the F/T probe-axis force's peak, mean and time in the 3-8 N
band, the true force's peak, success and the supervisor's interventions. docs/control.md quotes it.

Usage: python scripts/safety_held_golden.py [--cases admittance,plugin]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def run_case(name: str, governor: bool) -> dict:
    """One golden case's figures, the governor on or off."""
    from controllers.safety import SafetyLimits
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "scenarios"))
    from test_golden_episodes import CASES

    policy_name, controller, fields, _, _ = CASES[name]
    policy = make_policy(policy_name)
    result = run_episode(policy, EpisodeSpec(**fields), controller=controller or default_controller(policy),
                         safety=SafetyLimits() if governor else SafetyLimits(held=None))
    m = result.metrics
    return {"ft_axis_peak_n": round(m["force_peak_n"], 2), "true_peak_n": round(m["contact_force_peak_n"], 2),
            "force_mean_n": round(m["force_mean_n"], 2), "in_band": round(m["force_in_band_frac"], 3),
            "success": bool(result.success), "interventions": m["interventions"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="admittance,plugin")
    args = parser.parse_args()
    for name in args.cases.split(","):
        for governor in (False, True):
            print(name, "governor" if governor else "no governor", run_case(name, governor), flush=True)


if __name__ == "__main__":
    main()
