"""An exponential moving average of a model's weights, kept beside the training weights.

After every optimiser step ``ema = decay · ema + (1 − decay) · weights``, starting from the weights at the start
of the run, the update of openpi (``ema_decay`` 0.99–0.999 in its training configs) and of Diffusion Policy. Every
floating-point entry of the state dict is averaged (frozen encoders stay as they are: their average is
themselves); integer buffers are copied. The averaged weights are what a checkpoint stores as
``model.safetensors``, so validation and inference use them; the training weights go beside them
(``vla.checkpoint.ONLINE``) so that a resumed run continues exactly.
"""

from __future__ import annotations

import math

import torch


def check_decay(decay: float | None) -> float | None:
    """``decay`` as a float, None for no averaging.

    Raises:
        ValueError: a decay outside the open interval (0, 1).
    """
    if decay is None:
        return None
    if isinstance(decay, bool) or not isinstance(decay, (int, float)) or not math.isfinite(decay) \
            or not 0.0 < decay < 1.0:
        raise ValueError(f"ema_decay={decay!r}: give a number in (0, 1), e.g. 0.999 (openpi uses 0.99-0.999), or "
                         "None for no weight averaging")
    return float(decay)


class WeightEMA:
    """The moving average of ``model``'s weights.

    Args:
        model: the model being trained.
        decay: the weight of the previous average in each update, in (0, 1).
        shadow: averaged weights to continue from (a resumed run's); default a copy of the model's weights now.
    """

    def __init__(self, model: torch.nn.Module, decay: float, shadow: dict[str, torch.Tensor] | None = None):
        self.decay = check_decay(decay)
        state = model.state_dict()
        source = state if shadow is None else shadow
        missing = sorted(set(state) - set(source))
        if missing:
            raise ValueError(f"the averaged weights lack {missing[:5]} of the model's keys")
        self.shadow = {k: source[k].detach().to(device=v.device, dtype=v.dtype).clone() for k, v in state.items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        """One update from the model's current weights (call after each optimiser step)."""
        for key, value in model.state_dict().items():
            average = self.shadow[key]
            if average.is_floating_point():
                average.mul_(self.decay).add_(value.detach(), alpha=1.0 - self.decay)
            else:
                average.copy_(value)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The averaged weights, keyed as the model's state dict."""
        return self.shadow
