"""What the safety supervisor assumes of the tissue, and what follows from it (``controllers.safety`` steps 1 and 3):
the fastest approach a protective stop can still absorb, and the force change the probe's own motion can explain.

The supervisor never sees the skin: only the F/T reading, the joint states and its own command. It bounds the
tissue instead — the stiffest and most damped contact any subject presents (docs/design.md, "Tissue and contact":
1.0–2.6 N/mm near 5 N, stiffening with depth; twin/contact.py's law with the largest parameters of its body types):

    k̄(F) = B̄ (Ā + F)            stiffness at the elastic force F [N/m] (the exponential law F = A (exp(B δ) − 1))
    F_true = F_el (1 + c δ̇)     Hunt–Crossley damping, c ≤ c̄ [s/m]: a probe entering at δ̇ presses harder

**Stoppable speed.** A probe entering the tissue at v while the F/T reads F: the reading is up to one 100 Hz sample
and one tick old, and a stop needs a few ticks to reverse the arm; over that reaction time τ the probe goes v τ
deeper, where the stiffest law's elastic force is (Ā + F) exp(B̄ v τ) − Ā, and while the probe still enters, the
damping multiplies it by (1 + c̄ v). The stoppable speed v̄(F) is the v at which that reaches ``force_limit_n``:

    ((Ā + F) exp(B̄ v τ) − Ā)(1 + c̄ v) = F_lim       (the root; 0 from F_lim on)

With the defaults (τ 20 ms, F_lim 20 N): 139 mm/s at 0 N, 117 at 1 N, 62 at 5 N, 43 at 7.5 N. (Growing the force
by the stiffness k̄(F) v τ alone, linearly, let a 175 mm/s touch reach 25.7 N on the slim law: over 3.5 mm the
stiffening is no detail.)

**Own force change.** Between two F/T samples the probe's own motion changes the force by at most
k̄(F)·(1 + c̄ v)·Δδ + c̄·F·Δv (its advance Δδ and its change of speed Δv into the tissue); a rise beyond that is the
body pushing (a cough), which no stop can prevent but a retract can meet early.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import check_gain


@dataclass(frozen=True)
class TissueBound:
    """The stiffest, most damped tissue the supervisor plans for, and its reaction time.

    Attributes:
        scale_n: Ā of the stiffness bound k̄(F) = B̄ (Ā + F) [N] (twin/contact.py: 4.5–4.7 N for slim and normal).
        rate_per_m: B̄ [1/m] (twin/contact.py: 195–270 /m; 270 gives the upper 2.6 N/mm at 5 N of docs/design.md).
        damping_s_per_m: c̄, the Hunt–Crossley damping [s/m] (twin/contact.py: 15–20 s/m).
        reaction_s: τ, from the tissue's force to the arm's reversal: a 100 Hz sample (10 ms) and a tick of
            reading lag (2 ms), the arm coming to a standstill (2–4 ms measured on position control), rounded up.
        force_limit_n: F_lim, the largest true force a stop at the stoppable speed may leave (5 N under the 25 N
            hard limit: the reading also lags through the tool's inertia while the arm brakes).
    """

    scale_n: float = 4.7
    rate_per_m: float = 270.0
    damping_s_per_m: float = 20.0
    reaction_s: float = 0.02
    force_limit_n: float = 20.0

    def __post_init__(self):
        check_gain("scale_n", self.scale_n, 0.0)
        check_gain("rate_per_m", self.rate_per_m, 1.0)
        check_gain("damping_s_per_m", self.damping_s_per_m, 0.0)
        check_gain("reaction_s", self.reaction_s, 1e-4, 1.0)
        check_gain("force_limit_n", self.force_limit_n, 0.5, 300.0)

    def stiffness_n_per_m(self, force_n: float) -> float:
        """k̄(F) [N/m]: the stiffest tissue's stiffness where it pushes back with ``force_n``."""
        return self.rate_per_m * (self.scale_n + max(force_n, 0.0))

    def force_after_n(self, force_n: float, speed_m_s: float) -> float:
        """The most the tissue can press [N] once a probe entering at ``speed_m_s`` while the F/T read ``force_n``
        has gone on for the reaction time: ((Ā + F) exp(B̄ v τ) − Ā)(1 + c̄ v)."""
        f, v = max(force_n, 0.0), max(speed_m_s, 0.0)
        return ((self.scale_n + f) * math.exp(self.rate_per_m * v * self.reaction_s) - self.scale_n) \
            * (1.0 + self.damping_s_per_m * v)

    def stoppable_speed_m_s(self, force_n: float) -> float:
        """v̄(F) [m/s]: the fastest entry into the tissue that a stop absorbs below ``force_limit_n`` (see the
        module docstring; 0 from the limit on). Newton's method on the convex, rising ``force_after_n`` from the
        linearised root, which lies above the root: every step stays above it and a fixed six steps reach it to
        rounding (a fixed count keeps the 500 Hz tick's cost and result the same every time)."""
        f = max(force_n, 0.0)
        room = self.force_limit_n - f
        if room <= 0.0:
            return 0.0
        a, c = self.stiffness_n_per_m(f) * self.reaction_s, self.damping_s_per_m
        b = a + f * c
        # the positive root of the linearised a c v² + b v − room = 0, in the form without cancellation
        v = 2.0 * room / (b + math.sqrt(b * b + 4.0 * a * c * room))
        k = self.rate_per_m * self.reaction_s
        for _ in range(6):
            grown = (self.scale_n + f) * math.exp(k * v)
            excess = (grown - self.scale_n) * (1.0 + c * v) - self.force_limit_n
            v -= excess / (k * grown * (1.0 + c * v) + (grown - self.scale_n) * c)
        return max(v, 0.0)

    def own_force_change_n(self, force_n: float, advance_m: float, speed_m_s: float, speed_change_m_s: float) -> float:
        """The most the force can rise through the probe's own motion [N]: ``advance_m`` into the tissue since the
        last sample, at up to ``speed_m_s``, its speed into the tissue having grown by ``speed_change_m_s``
        (retreats explain no rise: clamped at zero)."""
        f = max(force_n, 0.0)
        elastic = self.stiffness_n_per_m(f) * (1.0 + self.damping_s_per_m * max(speed_m_s, 0.0)) * max(advance_m, 0.0)
        return elastic + self.damping_s_per_m * f * max(speed_change_m_s, 0.0)
