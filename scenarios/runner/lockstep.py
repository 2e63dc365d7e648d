"""Episodes in lockstep: N episodes in one process, the policy asked once for all of them (one forward).

::

    slots 1..N, each a world, a fork of the policy and an episode (``episode_steps``, unchanged)
    every round: each running episode has stepped to its next policy call (its 500 Hz ticks, its observation)
                 → policy.infer_batch(all N forks, their observations) → each reply sent back to its episode
    an episode that ends frees its slot for the next one in the queue

Only policies that declare batch support take part (``twin.spec.supports_batch``: ``fork`` and ``infer_batch``);
any other policy, and every episode with an injected fault (a policy fault wraps the policy per episode), runs
alone, as ``run_episode`` runs it. The episodes do not share simulated time: each runs its own clock and asks for
chunks on its own schedule; they only meet at the policy.

Determinism. Every batch has N rows: a slot without an episode (the queue ran out) is given a copy of another
slot's observation and its reply is dropped. A VLA checkpoint's batched forward differs from its single forward
in the last bits (about 1e-9 of an action; the CPU's matrix kernels block by batch size), but a row's result does
not depend on the other rows or its position (``tests/vla/test_vla_batch.py``), so with one batch size an episode
is a function of its own seed and N: the same seed gives the same episode bit for bit whichever episodes share
its rounds and whichever slot it runs in, and ``lockstep=1`` is the single run. Between N and 1 the episodes are
equal to float tolerance only, which is why lockstep is opt-in (``forceu compare --lockstep N``).

Latency. One batched call answers every slot; its time (``CallTimer``: wall time less run-queue waits) is each
episode's policy latency, handed to the loop as a :class:`~scenarios.runner.latency.MeasuredReply` (the loop's own
timer would count the other slots' simulation).
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator, Sequence

from scenarios.runner.latency import CallTimer, MeasuredReply
from twin import spec
from twin.errors import ForceuError

if TYPE_CHECKING:  # the runner (PyBullet) is imported when episodes run, not for check_lockstep
    from scenarios.runner.episode import EpisodeResult, EpisodeSpec

LOCKSTEP_MAX = 64  # episodes per process; each slot holds a world (PyBullet scene, ~50 MB)
_SLOT_WORLDS: dict[tuple, Any] = {}


class LockstepError(ForceuError, ValueError):
    """A lockstep size that is not a whole number in 1..LOCKSTEP_MAX; the message names the value."""


def check_lockstep(value: Any) -> int:
    """The lockstep size as an int (a whole number in 1..``LOCKSTEP_MAX``, given as an int or its digits).

    Raises:
        LockstepError: 0, a negative number, a non-integer (2.5, "two", True) or more than ``LOCKSTEP_MAX``.
    """
    text = value.strip() if isinstance(value, str) else None
    if isinstance(value, bool) or not (isinstance(value, int) or (text and text.lstrip("-").isdigit())):
        raise LockstepError(f"lockstep {value!r}: give a whole number of episodes run together, 1.."
                            f"{LOCKSTEP_MAX} (1: one at a time)")
    n = int(value)
    if not 1 <= n <= LOCKSTEP_MAX:
        raise LockstepError(f"lockstep {n}: give a whole number of episodes run together, 1..{LOCKSTEP_MAX} "
                            "(1: one at a time)")
    return n


def slot_worlds(n: int, camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE) -> list[Any]:
    """This process's ``n`` worlds for lockstep slots: slot 0 is ``twin.world.process_world`` (what a single
    episode of the worker uses), the others built on first use and kept, as it is, for the next episodes."""
    from twin.world import ScannerWorld, process_world

    worlds = [process_world(camera_size)]
    pid = os.getpid()
    for slot in range(1, n):
        key = (pid, slot, tuple(int(v) for v in camera_size))
        world = _SLOT_WORLDS.get(key)
        if world is None or world.client is None:
            world = _SLOT_WORLDS[key] = ScannerWorld(camera_size)
        worlds.append(world)
    return worlds


@dataclass
class _Slot:
    member: Any  # the policy's fork that answers this slot's episodes
    world: Any
    steps: Any = None  # the running episode's generator (None: idle)
    index: int = -1  # its position in the caller's episode list
    obs: Any = None  # the observation it waits on a reply for


def iter_lockstep(policy: Any, episodes: Sequence[EpisodeSpec], controller: str = "position", lockstep: int = 4,
                  *, worlds: Sequence[Any] | None = None, **kwargs: Any) -> Iterator[tuple[int, Any]]:
    """Run ``episodes`` with up to ``lockstep`` in lockstep; yield ``(index, EpisodeResult or the exception it
    raised)`` as each one ends (``index`` into ``episodes``).

    Args:
        policy: any Policy; without batch support (or with ``lockstep=1``) the episodes run one at a time.
        episodes: the EpisodeSpecs. controller: as ``run_episode``'s (a name: each slot builds its own).
        worlds: one world per slot (default :func:`slot_worlds`).
        **kwargs: keyword arguments of ``episode_steps`` (controller_kwargs, safety, smoothing, camera_size, us_size).

    Raises:
        LockstepError: a bad ``lockstep``.
    """
    n = check_lockstep(lockstep)
    alone = [i for i, e in enumerate(episodes) if n == 1 or e.fault is not None or not spec.supports_batch(policy)]
    together = deque(sorted(set(range(len(episodes))) - set(alone)))
    # n slots even for fewer episodes: every batch has n rows, so an episode's bits do not depend on how many
    # others ran beside it (a sweep's last unit of an arm)
    if worlds is None:
        worlds = slot_worlds(n if together else 1, kwargs.get("camera_size", spec.DEFAULT_CAMERA_SIZE))
    if together and len(worlds) < n:
        raise LockstepError(f"lockstep {n} needs {n} worlds, got {len(worlds)}")
    for i in alone:
        yield i, _alone(policy, episodes[i], controller, worlds[0], kwargs)
    if not together:
        return
    warmup = getattr(type(policy), "warmup", None)
    if callable(warmup):
        policy.warmup(batch_size=n)
    slots = [_Slot(policy.fork(), world) for world in worlds[:n]]
    for slot in slots:
        yield from _start(slot, together, episodes, controller, kwargs)
    timer = CallTimer()
    while any(s.steps is not None for s in slots):
        pad = next(s.obs for s in slots if s.steps is not None)
        timer.start()
        try:
            replies = policy.infer_batch([s.member for s in slots], [s.obs if s.steps else pad for s in slots])
            if len(replies) != n:
                raise spec.SpecError(f"infer_batch returned {len(replies)} replies for {n} observations")
        except Exception as exc:  # noqa: BLE001 - the batch's failure is each of its episodes' failure
            for slot in slots:
                if slot.steps is not None:
                    slot.steps.close()
                    slot.steps = None
                    yield slot.index, exc
            for slot in slots:
                yield from _start(slot, together, episodes, controller, kwargs)
            continue
        latency, queued = timer.stop()
        for slot, reply in zip(slots, replies):
            if slot.steps is not None:
                yield from _advance(slot, MeasuredReply(reply, latency, queued), together, episodes, controller,
                                    kwargs)


def run_lockstep(policy: Any, episodes: Sequence[EpisodeSpec], controller: str = "position", lockstep: int = 4,
                 **kwargs: Any) -> list[EpisodeResult]:
    """The EpisodeResults of ``episodes`` in their order, run as :func:`iter_lockstep` runs them.

    Raises:
        The first exception an episode raised (after every episode has run); LockstepError: a bad ``lockstep``.
    """
    results: list[Any] = [None] * len(episodes)
    for index, outcome in iter_lockstep(policy, episodes, controller, lockstep, **kwargs):
        results[index] = outcome
    for outcome in results:
        if isinstance(outcome, BaseException):
            raise outcome
    return results


def _alone(policy: Any, episode: EpisodeSpec, controller: str, world: Any, kwargs: dict) -> Any:
    from scenarios.runner.episode import run_episode

    try:
        return run_episode(policy, episode, controller=controller, world=world, **kwargs)
    except Exception as exc:  # noqa: BLE001 - reported with the episode's index, as a batched one's is
        return exc


def _start(slot: _Slot, queue: deque, episodes, controller, kwargs) -> Iterator[tuple[int, Any]]:
    """Give an idle slot the next queued episode and run it to its first policy call (or its end, and so on)."""
    from scenarios.runner.episode import episode_steps

    while slot.steps is None and queue:
        slot.index = queue.popleft()
        slot.steps = episode_steps(slot.member, episodes[slot.index], controller, world=slot.world, **kwargs)
        yield from _advance(slot, None, queue, episodes, controller, kwargs)


def _advance(slot: _Slot, reply: Any, queue: deque, episodes, controller, kwargs) -> Iterator[tuple[int, Any]]:
    """Send ``reply`` (None: start) to the slot's episode; on its end yield its result and start the next."""
    try:
        slot.obs = next(slot.steps) if reply is None else slot.steps.send(reply)
        return
    except StopIteration as stop:
        outcome = stop.value
    except Exception as exc:  # noqa: BLE001 - this episode's failure, not its neighbours'
        outcome = exc
    slot.steps, slot.obs = None, None
    yield slot.index, outcome
    yield from _start(slot, queue, episodes, controller, kwargs)
