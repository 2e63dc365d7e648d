"""The project's small I/O helpers, used everywhere instead of local copies.

* :func:`load_attr` resolves a ``module:attr`` name (policies, episode functions, episode sources, bench sections).
* :func:`json_safe` turns NumPy values and nested containers into plain JSON types (non-finite floats become
  ``null``, so every file written is valid JSON).
* :func:`atomic_write_bytes` / :func:`atomic_write_text` / :func:`atomic_write_json` write through a temporary
  file in the same folder, ``fsync`` it and ``os.replace`` it into place, so a kill at any moment leaves either the
  old file or the whole new one.
* :func:`read_json_lines` reads an append-only JSON-lines file that a killed run may have cut mid-line.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from twin.errors import ForceuError


def load_attr(target: str, what: str | None = None, error: type[Exception] = ForceuError) -> Any:
    """The object ``module:attr`` names (``attr`` may be dotted, e.g. ``pkg.mod:Class.factory``).

    Args:
        what: how the message names the target (default ``'module:attr'`` itself), e.g. ``"policy 'm:P'"``.

    Raises:
        error (a ForceuError by default): the text is not ``module:attr``, the module does not import, or it
            lacks the attribute; the message names ``what``, the module and its public names.
    """
    what = what or repr(str(target))
    module_name, sep, attr = str(target).partition(":")
    if not sep or not module_name or not attr:
        raise error(f"{what} is not of the form module:attr (e.g. scenarios.policies.examples:HoldStill)")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise error(f"{what} needs module {module_name!r}, which cannot be imported: "
                    f"{type(exc).__name__}: {exc}") from exc
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            public = sorted(n for n in dir(module) if not n.startswith("_"))
            raise error(f"{what}: module {module_name!r} has no attribute {attr!r}; it defines "
                        f"{', '.join(public) or 'nothing public'}")
        obj = getattr(obj, part)
    return obj


def json_safe(value: Any) -> Any:
    """Plain JSON types: NumPy scalars and arrays as numbers and lists, tuples as lists, keys as strings,
    non-finite floats as None; any other object as its ``str``."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # NumPy arrays and scalars, without importing NumPy
        return json_safe(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)


def atomic_write_bytes(path: str | Path, payload: bytes, tmp: str | Path | None = None) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    Args:
        tmp: the temporary file's path (default: a unique ``.NAME.*.tmp`` beside ``path``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if tmp is None:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        handle = os.fdopen(fd, "wb")
    else:
        handle = open(tmp, "wb")
    try:
        with handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str, tmp: str | Path | None = None) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"), tmp)


def atomic_write_json(path: str | Path, data: Any, indent: int | None = None, compact: bool = False) -> None:
    """Write ``json_safe(data)`` atomically (``indent`` for people; ``compact`` for records), ending in a newline
    unless compact."""
    if compact:
        text = json.dumps(json_safe(data), separators=(",", ":"), allow_nan=False)
    else:
        text = json.dumps(json_safe(data), indent=indent, ensure_ascii=False, allow_nan=False) + "\n"
    atomic_write_text(path, text)


def read_json_lines(path: str | Path) -> list:
    """The rows of an append-only JSON-lines file (a resumable run's results): [] for a missing file; a line cut by
    a kill (not valid JSON) is skipped."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows
