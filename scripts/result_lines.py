"""A script's results as JSON lines that a killed run resumes: the rows already in the file, the keys of the units
they finished, and one line appended (and closed, so it is on disk) per unit as it finishes.

    lines = ResultLines(args.out, key=lambda r: (r["policy"], r["task"], r["subject"]), resume=args.resume)
    for unit in units:
        if unit in lines.done:
            continue
        lines.append(run(unit))
    print(summary(lines.rows))

Imported by the scripts beside it (``python scripts/NAME.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable
from pathlib import Path


class ResultLines:
    """A JSON-lines results file, one row (a JSON object) per finished unit.

    Args:
        path: the file; created by the first append when absent.
        key: a row's unit, as compared with the units a run plans (e.g. ``(policy, task, subject)``).
        resume: keep the rows already in ``path`` and skip their units; False starts ``path`` empty now.

    Attributes:
        rows: the rows read at the start, then every row appended, in order.
        done: the keys of the rows read at the start (not of those appended since, so a plan that names a unit twice
            runs it twice, as it asks).
    """

    def __init__(self, path: Path, key: Callable[[dict], Hashable], resume: bool = True):
        self.path = Path(path)
        if resume and self.path.exists():
            self.rows = [json.loads(line) for line in self.path.read_text().splitlines() if line.strip()]
        else:
            self.rows = []
            if not resume:
                self.path.write_text("")  # a fresh run: the old file's rows must not mix with this run's
        self.done = {key(row) for row in self.rows}

    def append(self, row: dict) -> None:
        """Write ``row`` as one line at the end of the file (closed at once: a kill later keeps it)."""
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        self.rows.append(row)
