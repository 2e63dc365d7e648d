"""Up-front checks of command-line values shared by the verbs: each raises :class:`twin.errors.UsageError` naming
the flag, the value and what is valid, before any episode, collection or training starts (so no work is spent
and nothing recorded is lost).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from twin.errors import UsageError
from twin.spec import POLICY_HZ

# one episode's time limit [s]: at least one 15 Hz policy step, at most the protocols' limit (run, collect, dagger)
DURATION_RANGE_S = (1.0 / POLICY_HZ, 3600.0)
SUBJECT_IDS = "0-9 training pool, >= 10 held out"


def check_number(flag: str, value: float | int | None, lo: float | None = None, hi: float | None = None,
                 unit: str = "") -> None:
    """Refuse a value that is not finite or lies outside ``[lo, hi]`` (None: that side unbounded; None value: ok)."""
    if value is None:
        return
    unit = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        valid = f"a number in [{lo:.4g}, {hi:.4g}]{unit}"
    elif lo is not None:
        valid = f"a number >= {lo:.4g}{unit}"
    else:
        valid = f"a number <= {hi:.4g}{unit}"
    if not math.isfinite(float(value)) or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise UsageError(f"{flag} {value:g}: must be {valid}")


def check_int(flag: str, value: int | None, lo: int | None = None, hi: int | None = None, what: str = "") -> None:
    """Refuse an integer outside ``[lo, hi]`` (None: that side unbounded; None value: ok); ``what`` says what the
    value counts, e.g. ``"attempts per plan entry"``."""
    if value is None:
        return
    if (lo is None or value >= lo) and (hi is None or value <= hi):
        return
    valid = f"{lo}-{hi}" if lo is not None and hi is not None else (f">= {lo}" if lo is not None else f"<= {hi}")
    raise UsageError(f"{flag} {value}: must be an integer {valid}" + (f" ({what})" if what else ""))


def check_duration(flag: str, value: float | None) -> None:
    """Refuse an episode time limit that is not finite or lies outside ``DURATION_RANGE_S``."""
    check_number(flag, value, *DURATION_RANGE_S, "s")


def check_subject(flag: str, value: int | None) -> None:
    """Refuse a negative subject id (the twin's subjects are 0, 1, 2, ...)."""
    check_int(flag, value, 0, what=SUBJECT_IDS)


def check_size(flag: str, size: tuple[int, int] | list[int] | None, lo: int, hi: int) -> None:
    """Refuse an image size (height, width) whose sides are not ``lo``-``hi`` pixels, before any memory is spent."""
    if size is None:
        return
    if not all(lo <= int(n) <= hi for n in size):
        raise UsageError(f"{flag} {' '.join(str(n) for n in size)}: each side must be {lo}-{hi} px")


def check_output_dir(flag: str, path: str | os.PathLike | None, create: bool = True) -> None:
    """Refuse an output folder that cannot be written: an existing file, a path under a file, or a folder where
    a file cannot be created. With ``create`` the folder is made now (an empty folder is harmless)."""
    if path is None:
        return
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{flag} {str(folder)!r} is an existing file; {flag} names a folder (a new one, or one "
                         "this command wrote)")
    parent = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise UsageError(f"{flag} {str(folder)!r} cannot be created: {str(parent)!r} is a file, not a folder")
    try:
        if create:
            folder.mkdir(parents=True, exist_ok=True)
        probe = folder if create else parent
        if probe is not None:
            fd = os.open(probe / f".forceu-write-test-{os.getpid()}", os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
            os.close(fd)
            os.unlink(probe / f".forceu-write-test-{os.getpid()}")
    except OSError as exc:
        raise UsageError(f"{flag} {str(folder)!r} is not writable: {exc.strerror or exc}") from None


def check_output_file(flag: str, path: str | os.PathLike | None) -> None:
    """Refuse an output file whose folder cannot be written or that is an existing folder."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir():
        raise UsageError(f"{flag} {str(target)!r} is a folder; {flag} names a file")
    blocker = next((p for p in target.parents if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise UsageError(f"{flag} {str(target)!r} cannot be created: {str(blocker)!r} is a file, not a folder")
    check_output_dir(flag, target.parent if str(target.parent) else ".", create=False)
