"""The comparison report: typed statistics → tables, figures, the document and its provenance.

* :mod:`~scenarios.report.stats` — success (Wilson), timesteps, force in contact, safety, per group.
* :mod:`~scenarios.report.plots` — the paper's figures (Fig. 4, Fig. 6 …) as PNGs.
* :mod:`~scenarios.report.render` — the document model (sections, tables, images) → Markdown and HTML.
* :mod:`~scenarios.report.document` — :func:`write_report`: report.md, report.html, metrics.json.
* provenance (code version, machine, package versions): :mod:`scenarios.provenance`, shared with the sweep's records.
"""

from __future__ import annotations

from scenarios.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "write_report": "document",
    "ReportFiles": "document",
    "compute_metrics": "stats",
})  # lazy (PEP 562): importing the package imports none of its modules
