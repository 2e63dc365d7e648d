"""The classical scanner on the QP admittance controller (``forceu run --policy admittance``)."""

from __future__ import annotations

from controllers.scanners.search import PlaneSearchScanner


class AdmittanceScanner(PlaneSearchScanner):
    """Atlas prior + image-based plane search (controllers.scanners.search), the force held by the QP
    admittance controller at the chunk's force targets.

    Args: see :class:`PlaneSearchScanner`.
    """

    controller = "admittance"
