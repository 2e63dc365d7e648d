"""Errors raised at the dataset's boundaries: files, episode sources (and, from scenarios.protocol.collection, plans)."""

from __future__ import annotations

from scenarios.protocol.collection import PlanError  # noqa: F401 (the plan's error, raised there)
from twin.errors import ForceuError


class DatasetError(ForceuError, RuntimeError):
    """A dataset directory or file that cannot be written or read as asked; the message names the path."""


class FrameError(DatasetError):
    """A recorded frame that does not have the keys, shapes or dtypes of the dataset's features."""


class SourceError(DatasetError):
    """An episode source name that cannot be resolved; lists the valid ones."""
