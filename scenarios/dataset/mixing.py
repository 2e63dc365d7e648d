"""Who acts in a DAgger round's episode, when it is not the learner alone: the β-mixture and DART's noise.

* :class:`LabellerMixture`: each chunk is the labeller's with probability β, else the learner's (Ross et al.,
  AISTATS 2011, the mixture policy of their early rounds), so an early round still visits states near the
  labeller's path while the learner's own drift is sampled.
* :class:`NoisyActions`: the labeller acts, Gaussian noise is added to every executed step (DART, Laskey et al.,
  CoRL 2017): the states are those of a perturbed expert, the recorded labels stay clean (the runner's labeller
  labels every frame). The probe-axis increment is left alone: on the skin it is the force loop, and noise there
  is a force spike, not a drift.

Both draw from a generator seeded by the episode's seed and reset with the episode, so an episode replays
exactly. They are privileged (the labeller needs the true plane); the learner inside sees the public observation
only (``VLAPolicy.infer`` drops every privileged key).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scenarios.dataset.errors import SourceError
from twin.spec import policy_attr


def check_share(value: float, what: str) -> float:
    """A probability in [0, 1] as a float.

    Raises:
        SourceError: a value outside [0, 1].
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise SourceError(f"{what}={value!r}: give the labeller's share of the chunks, a number in [0, 1]")
    return float(value)


class LabellerMixture:
    """Play the labeller's chunk with probability ``beta``, else the learner's (both see the same observation).

    Attributes:
        labeller_chunks, learner_chunks: how many chunks each played in this episode.
    """

    privileged = True

    def __init__(self, learner: Any, labeller: Any, beta: float, seed: int):
        self.learner, self.labeller = learner, labeller
        self.beta, self.seed = check_share(beta, "beta"), int(seed)
        self.reset()

    @property
    def controller(self) -> str | None:
        """The learner's controller (the episode is the learner's)."""
        return policy_attr(self.learner, "controller")

    @property
    def replan_steps(self) -> int | None:
        """The learner's re-planning interval."""
        return policy_attr(self.learner, "replan_steps")

    def reset(self) -> None:
        """Reset both policies and the coin."""
        self._rng = np.random.default_rng([self.seed, 0xBE7A])
        self.labeller_chunks = self.learner_chunks = 0
        self.learner.reset()
        self.labeller.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """One chunk of the labeller (probability beta) or of the learner."""
        if self._rng.random() < self.beta:
            self.labeller_chunks += 1
            return self.labeller.infer(obs)
        self.learner_chunks += 1
        return self.learner.infer(obs)


class NoisyActions:
    """The labeller's chunks with i.i.d. Gaussian noise on every step's lateral and angular increments.

    Args:
        labeller: the acting labeller.
        sigma_mm: standard deviation of the noise on dx and dy per 15 Hz step [mm].
        sigma_deg: standard deviation of the noise on each rotation component per step [degrees].
        seed: the episode's seed.
    """

    privileged = True

    def __init__(self, labeller: Any, sigma_mm: float, sigma_deg: float, seed: int):
        self.check(sigma_mm, sigma_deg)
        self.labeller, self.seed = labeller, int(seed)
        self.sigma = np.array([sigma_mm * 1e-3, sigma_mm * 1e-3, 0.0, *[math.radians(sigma_deg)] * 3])
        self.reset()

    @staticmethod
    def check(sigma_mm: float, sigma_deg: float) -> None:
        """Refuse negative or non-finite noise levels (SourceError)."""
        for name, value in (("sigma_mm", sigma_mm), ("sigma_deg", sigma_deg)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0:
                raise SourceError(f"DART {name}={value!r}: give a noise level >= 0 per step (e.g. sigma_mm=1, "
                                  "sigma_deg=0.5)")

    @property
    def controller(self) -> str | None:
        """The labeller's controller."""
        return policy_attr(self.labeller, "controller")

    @property
    def replan_steps(self) -> int | None:
        """The labeller's re-planning interval."""
        return policy_attr(self.labeller, "replan_steps")

    def reset(self) -> None:
        """Reset the labeller and the noise."""
        self._rng = np.random.default_rng([self.seed, 0xDA27])
        self.labeller.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The labeller's chunk plus the noise."""
        reply = dict(self.labeller.infer(obs))
        actions = np.asarray(reply["actions"], np.float64)
        reply["actions"] = (actions + self._rng.normal(size=actions.shape) * self.sigma).astype(np.float32)
        return reply
