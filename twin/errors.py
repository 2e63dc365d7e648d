"""The root of forceu-twin's user-facing errors.

Every error that a user's input can cause (a malformed scenario or config file, an unknown name, a corrupt
checkpoint or dataset, a bad network message, an unreachable start pose) derives from :class:`ForceuError` and
from the built-in exception it refines (``ValueError``, ``KeyError``, ``RuntimeError`` …), so existing ``except``
clauses keep working. ``forceu`` prints a ForceuError as ``forceu VERB: error: …`` and exits with status 2, in one
place (``scenarios.cli.main``); any other exception is a bug and keeps its traceback.
"""

import difflib


class ForceuError(Exception):
    """A problem with the user's input or files, explained by its message (which names the valid options)."""


class UsageError(ForceuError, ValueError):
    """A command-line value that is not valid (the message names the flag, the value and the valid values)."""


class UnknownNameError(ForceuError, KeyError):
    """A name (task, policy, preset, scenario) that is not one of the valid ones; lists them and the closest."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...]):
        close = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        super().__init__(f"unknown {kind} {name!r}.{hint} Valid: {', '.join(map(str, valid))}")
        self.kind, self.name, self.valid = kind, name, list(valid)

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]
