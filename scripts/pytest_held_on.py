"""A pytest plug-in that turns the held-force governor on by default, to see which tests a default flip would fail
(docs/control.md, "The held-force governor"); never loaded by the suite itself. Since the governor is on by
default (issue 35) it changes nothing; kept for runs against older commits:

    PYTHONPATH=scripts python -m pytest -p pytest_held_on tests/controllers/test_controllers_force.py -k held_out

Limits built with an explicit ``held=None`` stay off, as they would after a flip.
"""

import dataclasses

import controllers.safety as safety
from controllers.held_force import HeldForceLimits

_names = [f.name for f in dataclasses.fields(safety.SafetyLimits)]
_defaults = list(safety.SafetyLimits.__init__.__defaults__)  # every field has one, in field order
_defaults[_names.index("held") - (len(_names) - len(_defaults))] = HeldForceLimits()
safety.SafetyLimits.__init__.__defaults__ = tuple(_defaults)
assert safety.SafetyLimits().held == HeldForceLimits()
