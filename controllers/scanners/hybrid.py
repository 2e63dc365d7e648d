"""The classical scanner on the hybrid force/position controller (``forceu run --policy hybrid``)."""

from __future__ import annotations

from controllers.scanners.search import PlaneSearchScanner


class HybridScanner(PlaneSearchScanner):
    """Atlas prior + image-based plane search (controllers.scanners.search), the force held by the hybrid
    force/position controller (Raibert–Craig) at the chunk's force targets.

    Args: see :class:`PlaneSearchScanner`.
    """

    controller = "hybrid"
