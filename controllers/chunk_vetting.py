"""The safety supervisor's vetting of chunks and latencies, before a chunk is used (``controllers.safety``):
non-finite or out-of-range increments and force targets (``action_rejected``), a policy answer later than the
deadline (``deadline``); the runner then holds."""

from __future__ import annotations

import numpy as np


class ChunkVetting:
    """Mixed into the supervisor: reads ``self.limits`` (``SafetyLimits``) and counts with ``self.count_event``."""

    def check_chunk(self, actions: np.ndarray, force_targets: np.ndarray | None = None) -> str | None:
        """Return None if a chunk is acceptable, else the reason (and count ``action_rejected``)."""
        a = np.asarray(actions, dtype=float)
        reason = None
        if a.ndim != 2 or a.shape[1] != 6 or not np.all(np.isfinite(a)):
            reason = "non-finite or malformed increments"
        elif np.max(np.linalg.norm(a[:, :3], axis=1)) > self.limits.max_step_m:
            reason = f"a translation step exceeds {self.limits.max_step_m} m"
        elif np.max(np.linalg.norm(a[:, 3:], axis=1)) > self.limits.max_step_rad:
            reason = f"a rotation step exceeds {self.limits.max_step_rad} rad"
        elif force_targets is not None:
            f = np.asarray(force_targets, dtype=float)
            if not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(f > self.limits.max_force_target_n):
                reason = f"force targets outside [0, {self.limits.max_force_target_n}] N"
        if reason is not None:
            self.count_event("action_rejected")
        return reason

    def check_latency(self, latency_s: float) -> bool:
        """True if a policy answer came within the deadline; else count ``deadline`` and return False."""
        if latency_s > self.limits.deadline_s:
            self.count_event("deadline")
            return False
        return True
