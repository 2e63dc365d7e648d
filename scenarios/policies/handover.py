"""Hand-over: the learner scans until a time, then the privileged labeller takes over (a DAgger diagnostic).

DAgger (``forceu dagger``) labels the states a learner drifts into with the Markov labeller's chunk there; the labels
only help if the labeller, acting from such a state, gets back to an acceptable held view. :class:`HandOver` tests
that in closed loop: it passes every reply of the learner through, unchanged and seeded as the learner seeds itself,
until the episode has run ``at_s`` seconds (``clock="time"``) or spent ``at_s`` seconds in contact
(``clock="contact"``, counted as ``scenarios.policies.retry`` counts it), then plays the labeller's chunks, cut to the
labeller's own re-planning interval (one step for ``expert``: as when it demonstrates). ``at_s=0`` is the labeller
from the start.

It is privileged (the labeller reads the true plane); the learner inside still sees the public observation only
(``VLAPolicy.infer`` drops privileged keys). A diagnostic, not an arm: it is not in the policy registry.
``trace`` holds one line per call (time, who acted, force, plane quality, distance to the labeller's goal) and
``handover`` the probe's state when the labeller took over (``scripts/handover_probe.py`` writes both).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scenarios.policies.base import PolicyWrapper, executed_steps, in_contact
from twin.spec import CONTACT_FORCE_N, FORCE, POLICY_HZ, PRIVILEGED_PREFIX, Policy, policy_attr, pose_log

CLOCKS = ("time", "contact")  # what at_s counts: episode time, or time in contact
PLANE_QUALITY = PRIVILEGED_PREFIX + "plane_quality"  # controllers.scanners.keys.PLANE_QUALITY


class HandOver(PolicyWrapper):
    """The learner until ``at_s`` seconds (of episode time or of contact), the labeller after.

    Args:
        learner: the policy that starts the episode (a ``VLAPolicy``); its controller and re-planning interval
            are the episode's.
        labeller: the privileged policy that takes over (``expert``: ``controllers.scanners.labeller``).
        at_s: when it hands over [s]; 0: the labeller from the first call.
        clock: ``time`` (episode time) or ``contact`` (time with the probe-axis force above 0.8 N).

    Attributes:
        handover: None before the hand-over, then the probe's state at it (``step`` and ``t_s``, ``force_n``, the plane
            quality's ``visible_frac``, ``offset_err_m``, ``angle_err_rad``, ``ok``, and ``goal_mm``/``goal_deg``,
            the distance to the labeller's goal pose, where it has one).
        trace: one dict per call of this episode (the same fields plus ``actor``).
    """

    privileged = True

    def __init__(self, learner: Policy, labeller: Policy, at_s: float, clock: str = "time"):
        super().__init__(learner)
        if not callable(getattr(labeller, "infer", None)) or not callable(getattr(labeller, "reset", None)):
            raise TypeError(f"{type(labeller).__name__} is not a Policy: it needs infer(obs) -> dict and reset()")
        if isinstance(at_s, bool) or not isinstance(at_s, (int, float)) or not math.isfinite(at_s) or at_s < 0:
            raise ValueError(f"hand-over at_s={at_s!r}: give a time >= 0 in seconds (0: the labeller from the start)")
        if clock not in CLOCKS:
            raise ValueError(f"hand-over clock {clock!r}: choose one of {', '.join(CLOCKS)}")
        self.labeller, self.at_s, self.clock = labeller, float(at_s), clock
        self._due_steps = int(round(self.at_s * POLICY_HZ))
        self.reset()

    @property
    def required_keys(self) -> None:
        """Every key: the learner reads the images, the labeller the privileged truth."""
        return None

    def reset(self) -> None:
        """A new episode: both policies reset, the clocks at zero, no hand-over yet."""
        self.inner.reset()
        self.labeller.reset()
        self.handover, self.trace = None, []
        self._elapsed_steps = self._contact_steps = self._last_steps = 0

    @property
    def handed_over(self) -> bool:
        """Whether the labeller has taken over in this episode."""
        return self.handover is not None

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The learner's reply until the hand-over, then the labeller's, cut to its re-planning interval."""
        self._elapsed_steps += self._last_steps  # the last reply's executed steps
        if in_contact(obs):
            self._contact_steps += self._last_steps  # ... ended in contact (the retry wrapper's count)
        clock = self._elapsed_steps if self.clock == "time" else self._contact_steps
        line = self._probe_state(obs)
        if self.handover is None and clock >= self._due_steps:
            self.handover = dict(line)
        if self.handover is None:
            reply = self.inner.infer(obs)
            steps = len(np.asarray(reply["actions"]))
            self.trace.append({**line, "actor": "learner"})
        else:
            reply = self._labeller_reply(obs)
            steps = len(reply["actions"])
            self.trace.append({**line, "actor": "labeller"})
        self._last_steps = executed_steps(self.inner, steps)
        return reply

    def _labeller_reply(self, obs: dict[str, Any]) -> dict[str, Any]:
        reply = dict(self.labeller.infer(obs))
        own = policy_attr(self.labeller, "replan_steps")
        if own:  # the labeller re-plans as often as it does on its own (the episode's interval is the learner's)
            for key in ("actions", "force_targets"):
                if key in reply:
                    reply[key] = np.asarray(reply[key])[:int(own)]
        return reply

    def _probe_state(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Time, force, plane quality and the distance to the labeller's goal of this observation."""
        line: dict[str, Any] = {"step": self._elapsed_steps, "t_s": round(self._elapsed_steps / POLICY_HZ, 4),
                                "force_n": round(-float(np.asarray(obs[FORCE])[2]), 3)}
        quality = obs.get(PLANE_QUALITY)
        if isinstance(quality, dict):
            line.update({k: (bool(quality[k]) if k == "ok" else round(float(quality[k]), 5))
                         for k in ("visible_frac", "offset_err_m", "angle_err_rad", "ok") if k in quality})
        goal = getattr(self.labeller, "goal", None)
        if callable(goal):
            try:
                from controllers.scanners.base import probe_pose

                error = pose_log(np.linalg.inv(goal(obs)) @ probe_pose(obs))
            except KeyError:  # an observation without the privileged keys (a scripted test)
                return line
            line["goal_mm"] = round(float(np.linalg.norm(error[:3])) * 1e3, 2)
            line["goal_lateral_mm"] = round(float(np.linalg.norm(error[:2])) * 1e3, 2)
            line["goal_deg"] = round(math.degrees(float(np.linalg.norm(error[3:]))), 2)
        return line


def after_handover(trace: list[dict[str, Any]]) -> dict[str, Any]:
    """What the labeller did once it took over, from a :class:`HandOver` trace: its calls, the share of them in
    contact, how often it left the skin (contact then none), the first time its view was acceptable [s], and the
    nearest and last lateral distance to its goal [mm] (None where the trace lacks them)."""
    own = [line for line in trace if line["actor"] == "labeller"]
    contact = [line["force_n"] > CONTACT_FORCE_N for line in own]
    lateral = [line["goal_lateral_mm"] for line in own if "goal_lateral_mm" in line]
    first_ok = next((line["t_s"] for line in own if line.get("ok")), None)
    return {"labeller_calls": len(own), "contact_share": round(sum(contact) / len(own), 3) if own else None,
            "lift_offs": sum(1 for a, b in zip(contact, contact[1:]) if a and not b), "first_ok_s": first_ok,
            "nearest_lateral_mm": min(lateral) if lateral else None,
            "last_lateral_mm": lateral[-1] if lateral else None}


def before_handover(trace: list[dict[str, Any]]) -> dict[str, Any]:
    """What the learner did before the hand-over, from a :class:`HandOver` trace: the share of its calls that saw an
    acceptable view, the longest run of them [s] (from its first call to the next call without one) and the first
    time it had one [s] (None where it never had one, or never acted)."""
    own = [line for line in trace if line["actor"] == "learner"]
    longest, run_start = 0.0, None
    for k, line in enumerate(trace):
        if line["actor"] != "learner":
            break
        if line.get("ok") and run_start is None:
            run_start = line["step"]
        nxt = trace[k + 1] if k + 1 < len(trace) else None
        if run_start is not None and (nxt is None or not nxt.get("ok") or nxt["actor"] != "learner"):
            end = nxt["step"] if nxt is not None else line["step"]
            longest, run_start = max(longest, (end - run_start) / POLICY_HZ), None
    return {"ok_share": sum(bool(line.get("ok")) for line in own) / len(own) if own else None,
            "longest_ok_s": longest, "first_ok_s": next((line["t_s"] for line in own if line.get("ok")), None)}
