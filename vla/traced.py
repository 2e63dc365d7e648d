"""The action expert's denoising step through a TorchScript trace: the same kernels without eager dispatch.

A chunk costs one prefix and ``num_steps`` (10) Euler steps of :meth:`vla.model.VLAModel.velocity`. Each step is
about 550 small tensor operations on (1, 10, 128) tensors, so on the CPU its time is Python and dispatcher overhead,
not arithmetic: 1.16 ms a step eager, 0.70 ms traced (``forceu-vla``, one thread, median of 40; measured with
``python -m vla.bench`` beside the eager path, see docs/vla.md). The trace records the same ATen calls, and on the CPU
TorchScript fuses nothing by default, so the traced step returns the eager one's result bit for bit
(``tests/vla/test_vla_traced.py``; the VLA golden episode).

A trace is specialised to its inputs' shapes and to which optional prefix parts exist (pi0's state token, the
fused force/ultrasound features), so one is kept per layout, built at its first use (about 0.2 s). It shares the
model's parameters: weights changed afterwards (training) are the ones a later call uses. Inference only: the
trace runs under ``torch.no_grad`` / ``inference_mode`` and records no autograd graph.
"""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torch import nn

from vla.model import PrefixCache


class _Step(nn.Module):
    """``model.velocity`` with the prefix cache flattened into tensors (what a trace can take)."""

    def __init__(self, model: nn.Module, has_state: bool, has_fused: bool, n_layers: int):
        super().__init__()
        self.model, self.has_state, self.has_fused, self.n_layers = model, has_state, has_fused, n_layers

    def forward(self, x: torch.Tensor, time: torch.Tensor, mask: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        rest = list(rest)
        state = rest.pop(0) if self.has_state else None
        fused = rest.pop(0) if self.has_fused else None
        kv = [(rest[2 * i], rest[2 * i + 1]) for i in range(self.n_layers)]
        return self.model.velocity(PrefixCache(kv=kv, mask=mask, state_token=state, fused=fused, alpha=None),
                                   x, time)


class TracedVelocity:
    """Callable like ``model.velocity(cache, x_t, time)``, through one trace per input layout.

    Args:
        model: a :class:`vla.model.VLAModel` in eval mode.
    """

    def __init__(self, model: nn.Module):
        self.model = model
        self._traces: dict[Any, Any] = {}
        self.failed: str | None = None  # why tracing was given up (then every call runs eagerly)

    @staticmethod
    def _inputs(cache: PrefixCache, x_t: torch.Tensor, time: torch.Tensor) -> tuple[tuple, list[torch.Tensor]]:
        tensors = [x_t, time, cache.mask]
        tensors += [t for t in (cache.state_token, cache.fused) if t is not None]
        tensors += [t for pair in cache.kv for t in pair]
        key = (cache.state_token is not None, cache.fused is not None, len(cache.kv),
               tuple((tuple(t.shape), t.dtype, t.device) for t in tensors))
        return key, tensors

    def __call__(self, cache: PrefixCache, x_t: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        if self.failed is not None:
            return self.model.velocity(cache, x_t, time)
        key, tensors = self._inputs(cache, x_t, time)
        fn = self._traces.get(key)
        if fn is None:
            step = _Step(self.model, key[0], key[1], key[2])
            try:
                with torch.no_grad(), warnings.catch_warnings():
                    # torch 2.13 marks TorchScript deprecated in favour of torch.compile / torch.export; neither
                    # serves here (export's module ran a step in 2.5 ms against eager 1.4; compile is not
                    # bit-identical and compiles for minutes). Should a later torch drop it, the eager path runs.
                    warnings.simplefilter("ignore", DeprecationWarning)
                    fn = torch.jit.trace(step, tuple(tensors), check_trace=False)
            except Exception as exc:  # noqa: BLE001 - any tracing failure: the eager path gives the same result
                self.failed = f"{type(exc).__name__}: {exc}"
                warnings.warn(f"the action expert could not be traced ({self.failed}); running it eagerly",
                              RuntimeWarning, stacklevel=2)
                return self.model.velocity(cache, x_t, time)
            self._traces[key] = fn
        return fn(*tensors)
