"""The prefix and the action expert's denoising step through TorchScript traces: the same kernels without eager
dispatch.

A chunk costs one prefix and ``num_steps`` (10) Euler steps of :meth:`vla.model.VLAModel.velocity`. Each step is
about 550 small tensor operations on (1, 10, 128) tensors, so on the CPU its time is Python and dispatcher overhead,
not arithmetic: 1.16 ms a step eager, 0.70 ms traced (``forceu-vla``, one thread, median of 40; measured with
``python -m vla.bench`` beside the eager path, see docs/vla.md). The trace records the same ATen calls, and on the CPU
TorchScript fuses nothing by default, so the traced step returns the eager one's result bit for bit
(``tests/vla/test_vla_traced.py``; the VLA golden episode). The prefix (image and B-mode encoders, the trunk,
FUSFM / SAMM or the force MoE: everything of ``encode_prefix`` but the prompt's word lookup, which stays in Python) is
traced the same way, the prompt entering as its word ids; being mostly arithmetic (convolutions, attention over
the prefix tokens), it gains less: about ×1.09 on the whole chunk over tracing the steps alone.

A trace is specialised to its inputs' shapes and to which optional prefix parts exist (pi0's state token, the
fused force/ultrasound features), so one is kept per layout, built at its first use (about 0.2 s). It shares the
model's parameters: weights changed afterwards (training) are the ones a later call uses. Inference only: the
trace runs under ``torch.no_grad`` / ``inference_mode`` and records no autograd graph.

A trace is not done with at its first run: TorchScript's profiling executor runs a new graph
``torch._C._jit_get_num_profiled_runs()`` times (1) recording its tensors' types, and optimises it at the next run
(30-130 ms of CPU for the checkpoints' prefixes: docs/control.md, "The safety supervisor"), which then
returns the same values as the profiling run. :data:`READY_RUNS` is that count, and :meth:`_Traces.cold` names
the layouts that have not had it yet (``VLAPolicy.warmup`` runs each trace that often, so none is left).
"""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torch import nn

from vla.model import PrefixCache

# runs after which a trace's graph is optimised and every later run is the same work (profiled runs, then the one
# that optimises); 2 in torch 2.13, read from torch so that a changed default is followed
READY_RUNS = int(getattr(torch._C, "_jit_get_num_profiled_runs", lambda: 1)()) + 1


class _Step(nn.Module):
    """``model.velocity`` with the prefix cache flattened into tensors (what a trace can take)."""

    def __init__(self, model: nn.Module, has_state: bool, has_fused: bool, n_layers: int, has_view: bool = False):
        super().__init__()
        self.model, self.has_state, self.has_fused, self.n_layers = model, has_state, has_fused, n_layers
        self.has_view = has_view

    def forward(self, x: torch.Tensor, time_cond: torch.Tensor, mask: torch.Tensor, *rest: torch.Tensor
                ) -> torch.Tensor:
        rest = list(rest)
        state = rest.pop(0) if self.has_state else None
        fused = rest.pop(0) if self.has_fused else None
        view = rest.pop(0) if self.has_view else None
        kv = [(rest[2 * i], rest[2 * i + 1]) for i in range(self.n_layers)]
        return self.model.velocity(PrefixCache(kv=kv, mask=mask, state_token=state, fused=fused, alpha=None,
                                               view=view), x, None, time_cond=time_cond)


class _Traces:
    """One trace per input layout, built at first use; the eager function when tracing fails."""

    what = "a part of the model"

    def __init__(self, model: nn.Module):
        self.model = model
        self._traces: dict[Any, Any] = {}
        self._runs: dict[Any, int] = {}  # runs of each trace so far (cold below READY_RUNS)
        self.failed: str | None = None  # why tracing was given up (then every call runs eagerly)

    def cold(self) -> list[Any]:
        """The layouts whose trace has run fewer than :data:`READY_RUNS` times: its next run still does one-time
        work (TorchScript's profiling or graph optimisation), so it is slower than later ones."""
        return [key for key in self._traces if self._runs.get(key, 0) < READY_RUNS]

    def _run(self, key: Any, tensors: list[torch.Tensor], module, eager):
        """The trace of ``key`` (``module()`` traced on ``tensors`` at the first call) applied to ``tensors``;
        ``eager()`` after a failure."""
        if self.failed is not None:
            return eager()
        fn = self._traces.get(key)
        if fn is None:
            try:
                with torch.no_grad(), warnings.catch_warnings(record=True) as caught:
                    # torch 2.13 marks TorchScript deprecated in favour of torch.compile / torch.export; neither
                    # serves here (export's module ran a step in 2.5 ms against eager 1.4; compile is not
                    # bit-identical and compiles for minutes). Should a later torch drop it, the eager path runs.
                    warnings.simplefilter("always")
                    fn = torch.jit.trace(module().eval(), tuple(tensors), check_trace=False)
                # a TracerWarning means a branch or a Python number taken from the example's values was frozen
                # into the trace (the built-in modules raise none; a Hugging Face backbone might): such a trace
                # could be wrong for other inputs, so it is not used
                frozen = [str(w.message) for w in caught if issubclass(w.category, torch.jit.TracerWarning)]
                if frozen:
                    raise RuntimeError(f"the trace froze a value-dependent step ({frozen[0][:200]})")
                for w in caught:  # anything else is the caller's to see, TorchScript's deprecation excepted
                    if not issubclass(w.category, DeprecationWarning):
                        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            except Exception as exc:  # noqa: BLE001 - any tracing failure: the eager path gives the same result
                self.failed = f"{type(exc).__name__}: {exc}"
                warnings.warn(f"{self.what} could not be traced ({self.failed}); running it eagerly",
                              RuntimeWarning, stacklevel=3)
                return eager()
            self._traces[key] = fn
        self._runs[key] = self._runs.get(key, 0) + 1
        return fn(*tensors)


def _layout(tensors: list[torch.Tensor]) -> tuple:
    return tuple((tuple(t.shape), t.dtype, t.device) for t in tensors)


MAX_TIME_CONDITIONS = 64  # kept time conditions (10 steps a chunk for each batch size in use)


class TracedVelocity(_Traces):
    """Callable like ``model.velocity(cache, x_t, time)``, through one trace per input layout.

    The step's time terms (``model.time_condition``: pi0.5's adaRMS modulations from the time MLP, pi0's time
    embedding) depend on the flow time alone, and a chunk's ``num_steps`` times are the same in every chunk, so they
    are computed once per (times, dtype), eagerly — the same ATen calls the trace would make, so the same bits —,
    and enter the trace as a tensor. Kept while the time layers' weights are unchanged (their ``_version``
    counters: an optimiser step or ``load_state_dict`` computes them afresh).

    Args:
        model: a :class:`vla.model.VLAModel` in eval mode.
    """

    what = "the action expert"

    def __init__(self, model: nn.Module):
        super().__init__(model)
        self._conditions: dict[Any, torch.Tensor] = {}
        self._time_params = [p for name in ("time_mlp_in", "time_mlp_out", "adarms")
                             if getattr(model, name, None) is not None for p in getattr(model, name).parameters()]

    def time_condition(self, time: torch.Tensor, x_t: torch.Tensor) -> torch.Tensor:
        """``model.time_condition(time, dtype)`` of the action tokens' dtype, kept per (times, dtype, weights)."""
        dtype = torch.promote_types(x_t.dtype, self.model.action_pos.dtype)
        key = (tuple(time.tolist()), dtype, time.device, tuple(p._version for p in self._time_params))
        cond = self._conditions.get(key)
        if cond is None:
            if len(self._conditions) >= MAX_TIME_CONDITIONS:
                self._conditions.clear()
            with torch.no_grad():
                cond = self._conditions[key] = self.model.time_condition(time, dtype)
        return cond

    def _inputs(self, cache: PrefixCache, x_t: torch.Tensor, time: torch.Tensor) -> tuple[tuple, list[torch.Tensor]]:
        tensors = [x_t, self.time_condition(time, x_t), cache.mask]
        tensors += [t for t in (cache.state_token, cache.fused, cache.view) if t is not None]
        tensors += [t for pair in cache.kv for t in pair]
        key = (cache.state_token is not None, cache.fused is not None, len(cache.kv), _layout(tensors))
        if cache.view is not None:  # a view_input model's layout (older layouts keep their keys)
            key += (True,)
        return key, tensors

    def __call__(self, cache: PrefixCache, x_t: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        key, tensors = self._inputs(cache, x_t, time)
        return self._run(key, tensors, lambda: _Step(self.model, key[0], key[1], key[2], len(key) > 4),
                         lambda: self.model.velocity(cache, x_t, time))


# the batch's tensors a prefix can read, in the order a trace takes them (cached tokens replace the images when a
# batch has them, as in training)
PREFIX_KEYS = ("wrist_image", "side_image", "ultrasound", "ultrasound_prev", "camera_tokens", "us_tokens",
               "us_tokens_prev", "state", "force", "view")


class _Prefix(nn.Module):
    """``model.encode_prefix`` on tensors only, its cache flattened: mask, [state token], [fused], [alpha], [view],
    kv."""

    def __init__(self, model: nn.Module, keys: tuple[str, ...]):
        super().__init__()
        self.model, self.keys = model, keys

    def forward(self, ids: torch.Tensor, words_mask: torch.Tensor, *tensors: torch.Tensor) -> tuple:
        cache = self.model.encode_prefix(dict(zip(self.keys, tensors)), words=(ids, words_mask))
        out = [cache.mask] + [t for t in (cache.state_token, cache.fused, cache.alpha, cache.view) if t is not None]
        return tuple(out + [t for pair in cache.kv for t in pair])


class TracedPrefix(_Traces):
    """Callable like ``model.encode_prefix(batch)``, through one trace per input layout.

    The prompt is looked up in Python (``tokenizer.encode_words``) and enters the trace as word ids, so any
    instruction runs on the same trace.

    Args:
        model: a :class:`vla.model.VLAModel` in eval mode.
    """

    what = "the prefix"

    def __call__(self, batch: dict[str, Any]) -> PrefixCache:
        model, cfg = self.model, self.model.config
        device = batch["state"].device
        ids, words_mask = model.tokenizer.encode_words(batch["prompt"])
        keys = tuple(k for k in PREFIX_KEYS if k in batch)
        tensors = [ids.to(device), words_mask.to(device)] + [batch[k] for k in keys]
        out = list(self._run((keys, _layout(tensors)), tensors, lambda: _Prefix(model, keys),
                             lambda: _Prefix(model, keys)(*tensors)))
        mask = out.pop(0)
        state_token = out.pop(0) if cfg.base == "pi0" else None
        fused = out.pop(0) if (cfg.ultrasound == "fusfm" or cfg.force_moe) else None
        alpha = out.pop(0) if cfg.ultrasound == "fusfm" else None
        view = out.pop(0) if cfg.view_input else None
        return PrefixCache(kv=[(out[2 * i], out[2 * i + 1]) for i in range(len(out) // 2)], mask=mask,
                           state_token=state_token, fused=fused, alpha=alpha, view=view)
