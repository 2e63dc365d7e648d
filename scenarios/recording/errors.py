"""The recording package's user-facing error."""

from __future__ import annotations

from twin.errors import ForceuError


class RecordingError(ForceuError, ValueError):
    """A recording, dataset episode or viewer request that cannot be served; the message says why and what is valid."""


def check_rrd_path(path, flag: str = "--rerun") -> None:
    """Refuse an output recording path before anything runs: not ``.rrd``, a folder, or in a folder that cannot
    be created or written.

    Raises:
        RecordingError: the path and what is wrong with it.
    """
    import os
    from pathlib import Path

    path = Path(path)
    if path.suffix != ".rrd" or path.is_dir():
        raise RecordingError(f"{flag} {path}: give a file name ending in .rrd")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise RecordingError(f"{flag} {path}: {parent} is not a folder this user can write into")
