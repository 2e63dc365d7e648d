"""Reading a recording back with rerun's own reader (``rerun.chunk.RrdReader``): which entities it holds and how
many rows each has on each time line; the values of a scalar entity. ``forceu view FILE.rrd --summary`` prints it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios.recording.errors import RecordingError


@dataclass
class EntitySummary:
    """One entity of a recording: its rows (temporal), whether it has static data, and its components."""

    rows: int = 0
    static: bool = False
    components: set[str] = field(default_factory=set)


def _store(path: str | Path):
    import rerun as rr

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording (give a .rrd file written by forceu run --rerun, "
                             "forceu compare --rerun or forceu dataset view)")
    try:
        return rr.chunk.RrdReader(path).stream().collect()
    except (ValueError, OSError, RuntimeError) as exc:
        raise RecordingError(f"{path}: cannot be read as a rerun recording ({exc})") from None


def summarize(path: str | Path) -> dict[str, EntitySummary]:
    """{entity path (no leading ``/``): EntitySummary} of the recording at ``path`` (its first recording store).

    Raises:
        RecordingError: a missing file or one rerun cannot read.
    """
    out: dict[str, EntitySummary] = {}
    for chunk in _store(path).stream():
        entry = out.setdefault(chunk.entity_path.lstrip("/"), EntitySummary())
        if chunk.is_static:
            entry.static = True
        else:
            entry.rows += chunk.num_rows
        names = chunk.to_record_batch().schema.names
        entry.components.update(n for n in names if ":" in n)
    return out


def timeline_values(path: str | Path, entity: str, component: str, timeline: str) -> tuple[np.ndarray, list]:
    """(time line values sorted, component values in that order) of an entity's temporal rows.

    ``timeline`` is ``step`` (integers) or ``sim_time`` (seconds); the values are Python lists per row.
    """
    times, values = [], []
    for chunk in _store(path).stream():
        if chunk.entity_path.lstrip("/") != entity.lstrip("/") or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        column = batch.column(batch.schema.get_field_index(timeline))
        t = column.to_numpy(zero_copy_only=False)
        if t.dtype.kind == "m":  # durations: to seconds
            t = t.astype("timedelta64[ns]").astype(np.int64) / 1e9
        times.append(np.asarray(t))
        values += batch.column(batch.schema.get_field_index(component)).to_pylist()
    if not times:
        return np.zeros(0), []
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], [values[i] for i in order]
