"""The recording package's user-facing error."""

from __future__ import annotations

from twin.errors import ForceuError


class RecordingError(ForceuError, ValueError):
    """A recording, dataset episode or viewer request that cannot be served; the message says why and what is valid."""
