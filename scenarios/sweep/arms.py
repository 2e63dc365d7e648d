"""The columns of a comparison: an :class:`Arm` is a policy name on a low-level controller, with the labels and
record-folder names reports and sweeps give it (split from ``scenarios.sweep.engine``, which re-exports them)."""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

from controllers import CONTROLLERS as _CONTROLLER_TABLE
from scenarios.policies.registry import default_controller
from twin.spec import UnknownNameError

CONTROLLERS = tuple(_CONTROLLER_TABLE)  # the names of controllers.CONTROLLERS, in its order

def natural_controller(policy: str) -> str:
    """The low-level controller a policy runs on unless overridden (``registry.default_controller``: the policy's
    own, the checkpoint's for ``vla:PATH``, else position)."""
    return default_controller(policy)


@dataclass(frozen=True)
class Arm:
    """One column of the comparison: a policy name on a low-level controller."""

    policy: str
    controller: str

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise UnknownNameError("controller", self.controller, CONTROLLERS)

    @property
    def label(self) -> str:
        """Name in reports: the policy (``vla:`` checkpoints by folder name), plus the controller if not its own."""
        name = self.policy
        if name.startswith("vla:"):
            name = "vla:" + name[4:].rstrip("/").rsplit("/", 1)[-1]
        return name if self.controller == natural_controller(self.policy) else f"{name} [{self.controller}]"

    @property
    def slug(self) -> str:
        """Folder name of the arm's records: readable, unique per (policy, controller), filesystem-safe."""
        raw = f"{self.policy}--{self.controller}"
        safe = re.sub(r"[^A-Za-z0-9._-]+", "_", raw).strip("._")[:60]
        return safe if safe == raw else f"{safe}-{zlib.crc32(raw.encode()):08x}"

    def to_dict(self) -> dict[str, str]:
        return {"policy": self.policy, "controller": self.controller, "label": self.label, "slug": self.slug}


def _policy_path_label(policy: str, depth: int) -> str:
    """``vla:`` checkpoints by their last ``depth`` folder names; other policies by their whole name."""
    if not policy.startswith("vla:"):
        return policy
    parts = [p for p in policy[4:].rstrip("/").split("/") if p not in ("", ".")]
    return "vla:" + "/".join(parts[-depth:])


def arm_labels(arms: list[Arm]) -> list[str]:
    """Report labels of ``arms``, unique among them: each arm's :attr:`Arm.label` when no other arm shares it;
    arms that share one (two checkpoints in folders of the same name, ``vla:a/forceu-vla`` and
    ``vla:b/forceu-vla``) are told apart by as many parent folders as it takes, then by their whole policy name
    and controller, then by their record folder (slug)."""
    labels = [a.label for a in arms]
    suffix = [label[len(_policy_path_label(a.policy, 1)):] for a, label in zip(arms, labels)]  # " [ctrl]" or ""
    depth = 1
    while True:
        clashing = [i for i, label in enumerate(labels) if labels.count(label) > 1]
        deeper = [i for i in clashing if _policy_path_label(arms[i].policy, depth + 1)
                  != _policy_path_label(arms[i].policy, depth)]
        if not deeper:
            break
        depth += 1
        for i in clashing:
            labels[i] = _policy_path_label(arms[i].policy, depth) + suffix[i]
    for i in [i for i, label in enumerate(labels) if labels.count(label) > 1]:
        labels[i] = f"{arms[i].policy} [{arms[i].controller}]"
    return [label if labels.count(label) == 1 else arm.slug for label, arm in zip(labels, arms)]
