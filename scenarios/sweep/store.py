"""The files of a sweep: one JSON record per episode, written atomically, and the sweep's manifest.

Layout of an output directory::

    DIR/sweep.json                         manifest: scenario, episode function, arms, one entry per run
    DIR/episodes/<arm-slug>/<episode>.json one record per finished episode (the key is "<arm-slug>/<episode>")
    DIR/episodes/<arm-slug>/<episode>.error.json  an episode that raised (retried by the next resume)
    DIR/.sweep.lock                        flock held while a sweep runs

A record exists only once complete: it is written to a temporary file in the same folder and moved into place
with ``os.replace`` (atomic on POSIX), so a kill at any moment leaves either the whole record or none.
"""

from __future__ import annotations

import fcntl
import json
from pathlib import Path
from typing import Any

from twin.errors import ForceuError
from twin.io import atomic_write_json

MANIFEST = "sweep.json"
EPISODES_DIR = "episodes"
LOCK_FILE = ".sweep.lock"
ERROR_SUFFIX = ".error.json"
# what every record (and error record) holds, checked on reading: a hand-edited {"key": ...} is named, not a KeyError
RECORD_FIELDS = {"key": str, "arm": str, "episode_id": str, "plan": dict, "success": bool, "metrics": dict}
ERROR_FIELDS = {"key": str, "error": str}
MANIFEST_FORMAT = "forceu-sweep/1"
# episode functions of sweeps recorded before scenarios/ was regrouped, by their current names
LEGACY_EPISODE_FNS = {"scenarios.sweep_synthetic:synthetic_episode": "scenarios.sweep.synthetic:synthetic_episode"}


def canonical_episode_fn(name: str | None) -> str | None:
    """The current name of an episode function (older sweeps' manifests may hold a name from before a move)."""
    return LEGACY_EPISODE_FNS.get(name, name) if isinstance(name, str) else name


class SweepError(ForceuError, RuntimeError):
    """A sweep directory that cannot be used as asked (another protocol, busy, records without --resume)."""


class SweepStore:
    """Reads and writes the records of one output directory."""

    def __init__(self, out_dir: str | Path):
        self.root = Path(out_dir)
        self.episodes = self.root / EPISODES_DIR
        self._lock_handle = None

    # ------------------------------------------------------------------ locking
    def lock(self) -> None:
        """Take the directory's lock; raise SweepError when another sweep holds it."""
        self.root.mkdir(parents=True, exist_ok=True)
        handle = open(self.root / LOCK_FILE, "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise SweepError(f"another sweep is writing into {self.root}; wait for it or choose another --out") \
                from None
        self._lock_handle = handle

    def unlock(self) -> None:
        if self._lock_handle is not None:
            fcntl.flock(self._lock_handle, fcntl.LOCK_UN)
            self._lock_handle.close()
            self._lock_handle = None

    # ------------------------------------------------------------------ records
    def record_path(self, key: str) -> Path:
        return self.episodes / f"{key}.json"

    def error_path(self, key: str) -> Path:
        return self.episodes / f"{key}{ERROR_SUFFIX}"

    def done_keys(self) -> set[str]:
        """Keys of the finished episodes (temporary files of writes in progress are not records)."""
        if not self.episodes.is_dir():
            return set()
        return {f"{path.parent.name}/{path.stem}" for path in self.episodes.glob("*/*.json")
                if not path.name.endswith(ERROR_SUFFIX) and not path.name.startswith(".")}

    def remove_stale_temp_files(self) -> int:
        """Delete the temporary files of writes a killed sweep left; call only while holding the lock."""
        if self._lock_handle is None:
            raise SweepError("remove_stale_temp_files needs the directory's lock (another sweep may be writing)")
        stale = list(self.root.glob("**/.*.tmp"))
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def write_record(self, record: dict[str, Any]) -> None:
        atomic_write_json(self.record_path(record["key"]), record, compact=True)
        self.error_path(record["key"]).unlink(missing_ok=True)

    def write_error(self, error: dict[str, Any]) -> None:
        atomic_write_json(self.error_path(error["key"]), error, compact=True)

    @staticmethod
    def read_record(path: Path) -> dict[str, Any]:
        """One record (or error) file.

        Raises:
            SweepError: the file is not a JSON object (truncated or edited by hand); names the file and the fix.
        """
        try:
            record = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError, IsADirectoryError) as exc:
            raise SweepError(f"{path} is not a valid record ({exc}); this program writes records atomically, so "
                             "it was truncated or edited outside it: delete it and run forceu compare --resume "
                             "to run that episode again") from None
        fields = ERROR_FIELDS if path.name.endswith(ERROR_SUFFIX) else RECORD_FIELDS
        wrong = [k for k, kind in fields.items() if not isinstance(record, dict) or not isinstance(record.get(k), kind)]
        if wrong:
            raise SweepError(f"{path} is not a record (a JSON object with {', '.join(fields)}; "
                             f"{'it lacks' if isinstance(record, dict) else 'wrong'} {wrong}); delete it and run "
                             "forceu compare --resume to run that episode again")
        return record

    def load_records(self, arm_slugs: list[str] | None = None) -> list[dict[str, Any]]:
        """All finished records (of the given arms), sorted by key.

        Raises:
            SweepError: a record file is unreadable (named in the message).
        """
        out = []
        for key in sorted(self.done_keys()):
            if arm_slugs is None or key.split("/", 1)[0] in arm_slugs:
                out.append(self.read_record(self.record_path(key)))
        return out

    def load_errors(self) -> list[dict[str, Any]]:
        """The error records of episodes that raised, sorted by key (SweepError names an unreadable one)."""
        if not self.episodes.is_dir():
            return []
        return [self.read_record(p) for p in sorted(self.episodes.glob(f"*/*{ERROR_SUFFIX}"))]

    # ------------------------------------------------------------------ manifest
    def read_manifest(self) -> dict[str, Any] | None:
        path = self.root / MANIFEST
        if not path.exists():
            return None
        try:
            manifest = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError, IsADirectoryError) as exc:
            raise SweepError(f"{path} is not valid JSON ({exc}); it is not a sweep directory this version wrote") \
                from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("runs", []), list):
            what = "an object whose 'runs' is not a list" if isinstance(manifest, dict) else \
                f"a JSON {type(manifest).__name__}"
            raise SweepError(f"{path} holds {what}, not a sweep manifest (an object with 'scenario' and 'runs'); "
                             "it is not a sweep directory this version wrote")
        return manifest

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        atomic_write_json(self.root / MANIFEST, manifest, compact=True)

    def check_compatible(self, scenario: dict[str, Any], episode_fn: str, options: dict[str, Any],
                         resume: bool) -> dict[str, Any]:
        """Return the manifest to extend; refuse a directory of another protocol or with records when not resuming.

        Raises:
            SweepError: records exist and ``resume`` is false, or the directory holds another scenario or
                episode function (names the differing fields).
        """
        manifest = self.read_manifest()
        done = self.done_keys()
        fresh = {"format": MANIFEST_FORMAT, "scenario": scenario, "episode_fn": episode_fn,
                 "episode_options": options, "arms": [], "runs": []}
        if manifest is None:
            if done:
                raise SweepError(f"{self.root} holds episode records but no {MANIFEST}; choose another --out")
            return fresh
        if not done and not self.load_errors():
            return fresh  # nothing recorded yet (e.g. a run that failed to start): start over
        if not resume:
            raise SweepError(f"{self.root} already holds a sweep ({len(done)} episodes recorded); pass --resume to "
                             "continue it, or choose another --out")
        have = {"scenario": manifest.get("scenario"), "episode_fn": canonical_episode_fn(manifest.get("episode_fn")),
                "episode_options": manifest.get("episode_options", {})}
        want = {"scenario": scenario, "episode_fn": canonical_episode_fn(episode_fn), "episode_options": options}
        diff = [k for k in want if have[k] != want[k]]
        if diff:
            detail = "; ".join(f"{k}: recorded {have[k]!r}, asked {want[k]!r}" for k in diff
                               if k != "scenario")
            if "scenario" in diff:
                changed = sorted(k for k in set(scenario) | set(have["scenario"] or {})
                                 if (have["scenario"] or {}).get(k) != scenario.get(k))
                detail = f"scenario fields differ: {', '.join(changed)}" + (f"; {detail}" if detail else "")
            raise SweepError(f"{self.root} holds a sweep of another protocol ({detail}); resume with the same "
                             "protocol or choose another --out")
        return manifest
