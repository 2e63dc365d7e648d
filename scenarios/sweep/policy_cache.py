"""A sweep worker's VLA checkpoints, built once per process and reset for every episode (issue 33).

Building a ``vla:`` policy — reading the checkpoint, rebuilding the model, tracing the prefix and the action expert
and running the traces until TorchScript has optimised them (``VLAPolicy.warmup``) — cost about 0.45 s of an
episode's wall time in the main job (the records' ``wall_s`` less the episode's own, 13-14 s per VLA arm of 30
episodes at ``b1b6f0f``), and a pool worker built it again for every episode. A worker now keeps what it built and
hands the same :class:`vla.policy.VLAPolicy` to its next episode of that checkpoint; the runner's
``policy.reset()`` at the episode's start (``scenarios.runner.episode``) restarts its noise generator, its
ensembling and its B-mode history, which is all the state an episode gives it (the weights and the traces do not
change in inference). So an episode's record is the one a freshly built policy gives, bit for bit
(``tests/scenarios/sweep/test_sweep_policy_cache.py``; the quick protocol's VLA records at ``b1b6f0f``).

What is kept: plain ``vla:PATH`` policies (with their query arguments), keyed by the name, the constructor arguments
and the checkpoint folder's files as they are on disk (path, size, modification time): a checkpoint re-written in
place, or a run folder whose latest checkpoint moves on, is built again. ``vla:PATH?retry=S`` (a wrapper with an
episode's stall state), plug-ins, remote and classical policies are built for every episode as before (their
building is cheap, or their state is theirs to reset). At most :data:`MAX_POLICIES` per process.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from typing import Any

from scenarios.policies import registry
from scenarios.policies.registry import RETRY_OPTIONS, PolicyName, checkpoint_folder

MAX_POLICIES = 8  # checkpoints kept per process (the main job has four VLA arms; each model is ~10 MB with traces)
_KEPT: OrderedDict[tuple, Any] = OrderedDict()
_FILES = ("config.json", "model.safetensors", "stats.json")


def checkpoint_stamp(path: str) -> tuple:
    """The checkpoint folder a ``vla:`` path names and its files' (name, size, mtime_ns): what a kept policy was
    built from (``registry.checkpoint_folder``: the folder, or a run folder's latest checkpoint)."""
    folder = checkpoint_folder(path)
    stamp = []
    for name in _FILES:
        try:
            st = (folder / name).stat()
        except OSError:
            continue
        stamp.append((name, st.st_size, st.st_mtime_ns))
    return (str(folder.resolve()), tuple(stamp))


def _key(name: PolicyName, kwargs: dict[str, Any]) -> tuple | None:
    """The cache key of a plain ``vla:`` policy, None for everything built per episode."""
    merged = {**name.kwargs, **kwargs}
    if name.form != "vla" or any(k in merged for k in RETRY_OPTIONS):
        return None
    try:
        args = json.dumps(merged, sort_keys=True)
    except (TypeError, ValueError):  # arguments that are not plain data: build per episode
        return None
    return (name.target, args, checkpoint_stamp(name.checkpoint))


def episode_policy(name: PolicyName, kwargs: dict[str, Any]) -> tuple[Any, bool]:
    """(the policy for an episode of ``name`` built with ``kwargs``, whether it is kept for the next episodes).

    A kept policy is this process's: the caller must not close it, and the episode runner resets it.

    Raises:
        As ``scenarios.policies.registry.make_policy``.
    """
    key = _key(name, kwargs)
    if key is None:
        return registry.make_policy(name, **kwargs), False
    policy = _KEPT.get(key)
    if policy is not None:
        _KEPT.move_to_end(key)
        return policy, True
    policy = registry.make_policy(name, **kwargs)
    from vla.policy import VLAPolicy  # loaded by make_policy already

    if type(policy) is not VLAPolicy:  # a wrapper (not expected for a plain name): its state is the episode's
        return policy, False
    _KEPT[key] = policy
    while len(_KEPT) > MAX_POLICIES:
        _KEPT.popitem(last=False)
    return policy, True


def forget() -> None:
    """Drop every kept policy (tests; a process that wants its memory back)."""
    _KEPT.clear()
