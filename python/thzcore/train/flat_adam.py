"""torch's Adam over one flat buffer: the same arithmetic, a handful of tensor operations a step.

TD3's networks here are small (256 x 128): a step of ``torch.optim.Adam`` (single-tensor
path, torch's default on the CPU) costs about ten tensor operations per parameter tensor,
and with 12 tensors in the twin critics that dispatch overhead, not arithmetic, is most of
the optimizer's time (in a torch profile of SB3's gradient step on the paper env, Adam was
the largest single share, about 45 %). :class:`FlatAdam` keeps the parameters, their
gradients and Adam's two moments as views into one contiguous buffer each, so a step is the
same eight elementwise operations applied once to the whole buffer.

Same numbers: Adam is elementwise, and the step applies torch's own single-tensor
formulas in the same order, with the same Python-float scalars (``tests/test_flat_adam.py``
compares it bit for bit with ``torch.optim.Adam`` and the Algorithm 1 bench compares whole
training runs). Each tensor starts on a 64-byte boundary of the buffer, as torch's own
allocations do, and the padding between them stays zero (its gradient is zero, so its
moments and parameters never move).

Also: ``torch.optim.Optimizer`` wraps ``add_param_group``, ``zero_grad``, ``state_dict``,
``load_state_dict`` and ``Adam.step`` in guards for ``torch.compile`` whose first call
imports ``torch._dynamo`` and the inductor stack (2.5 s with cached bytecode, 4-7 s without,
on the development machine, for a run that never compiles). :class:`FlatAdam` uses the
unwrapped methods (``__wrapped__``, as ``functools.wraps`` records them) and its own step, so
nothing of the compiler is imported.

Outside what it supports (several parameter groups, ``amsgrad``, ``weight_decay``,
``maximize``, ``capturable``, ``differentiable``, a closure, or tensors that are not dense
float32 on the CPU) it refuses with a ValueError (at construction; a closure at the step)
rather than silently computing something else.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch
from torch.optim import optimizer as _optimizer

_ALIGN = 16
"""Float32 elements per 64 bytes: every tensor starts on a 64-byte boundary of the buffer."""


_SCALARS: dict[float, torch.Tensor] = {}


def scalar(value: float) -> torch.Tensor:
    """``value`` as a float32 0-dim tensor, made once per value.

    ``tensor.mul_(0.999)`` wraps the Python float in a float64 0-dim tensor and casts it to
    the tensor's float32 before the arithmetic: four dispatched operations (``to``,
    ``_to_copy``, ``empty_strided``, ``copy_``), about 4 us. The arithmetic then uses
    ``float32(value)``, which is what this tensor holds (the same round-to-nearest cast), so
    the results are the same bits (``tests/test_flat_adam.py``). The tensors are read-only
    by convention: nothing may write into them."""
    t = _SCALARS.get(value)
    if t is None:
        if len(_SCALARS) > 1024:  # a caller passing ever new values: no unbounded cache
            _SCALARS.clear()
        t = _SCALARS[value] = torch.tensor(value, dtype=torch.float32)
    return t


def optimizer_kwargs(device: str) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` that make the optimizers FlatAdam on the CPU (``device`` "cpu",
    or "auto" without CUDA, as SB3 resolves it); CUDA and MPS keep torch's Adam."""
    flat = not torch.cuda.is_available() if device == "auto" else torch.device(device).type == "cpu"
    return {"optimizer_class": FlatAdam} if flat else {}


def _unwrapped(method: Any) -> Any:
    return getattr(method, "__wrapped__", method)


class FlatAdam(torch.optim.Adam):
    """``torch.optim.Adam(params, lr, betas, eps)`` with parameters, gradients and moments in
    one flat buffer each (see the module docs); ``state_dict`` has torch's layout."""

    # the torch.compile guards of the base class import torch._dynamo on first call
    add_param_group = _unwrapped(torch.optim.Optimizer.add_param_group)

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        **unsupported: Any,
    ) -> None:
        given = {k: v for k, v in unsupported.items() if v not in (None, False, 0, 0.0)}
        if given:
            raise ValueError(f"FlatAdam supports lr, betas and eps only; got {', '.join(sorted(given))}")
        super().__init__(params, lr=lr, betas=betas, eps=eps, foreach=False)
        if len(self.param_groups) != 1:
            raise ValueError(f"FlatAdam takes one parameter group, got {len(self.param_groups)}")
        self._params: list[torch.Tensor] = list(self.param_groups[0]["params"])
        for p in self._params:
            if p.dtype != torch.float32 or p.device.type != "cpu" or p.is_sparse:
                raise ValueError(f"FlatAdam takes dense float32 CPU tensors, got {p.dtype} on {p.device}")
        self._offsets: list[int] = []
        total = 0
        for p in self._params:
            self._offsets.append(total)
            total += -(-p.numel() // _ALIGN) * _ALIGN
        self._flat = self._flatten(total, [p.detach() for p in self._params])
        for p, view in zip(self._params, self._views(self._flat), strict=True):
            p.data = view
        self._grad = torch.zeros(total)
        self._grad_views = self._views(self._grad)
        self._bind_grads()
        self._exp_avg = torch.zeros(total)
        self._exp_avg_sq = torch.zeros(total)
        self._denom = torch.zeros(total)  # scratch: no 300 kB allocation a step
        self._step = torch.tensor(0.0)
        self._bias_correction2_sqrt = torch.tensor(1.0)  # refilled every step (see update)

    # -- layout -----------------------------------------------------------------------------------

    def _views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        return [flat[o : o + p.numel()].view_as(p) for p, o in zip(self._params, self._offsets, strict=True)]

    def _flatten(self, total: int, tensors: list[torch.Tensor]) -> torch.Tensor:
        flat = torch.zeros(total)
        for view, t in zip(self._views(flat), tensors, strict=True):
            view.copy_(t)
        return flat

    def _bind_grads(self) -> None:
        for p, g in zip(self._params, self._grad_views, strict=True):
            p.grad = g

    def _bind_state(self) -> None:
        for p, m, v in zip(self._params, self._views(self._exp_avg), self._views(self._exp_avg_sq), strict=True):
            self.state[p] = {"step": self._step, "exp_avg": m, "exp_avg_sq": v}

    # -- the optimizer ----------------------------------------------------------------------------

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Zeroes the flat gradient (``set_to_none`` is accepted for the API: the gradients
        stay bound to the buffer, which autograd then accumulates into in place)."""
        self._grad.zero_()
        if any(p.grad is not g for p, g in zip(self._params, self._grad_views, strict=True)):
            self._bind_grads()

    def prepare_overwrite(self) -> None:
        """:meth:`zero_grad` for a caller that then writes every entry of every gradient
        (the written-out passes of :mod:`.mlp_passes`, with ``mm(out=)`` and ``sum(out=)``):
        the gradients are bound to the buffer again if one was replaced, and the zeroing of
        a buffer about to be overwritten is left out. The padding between the tensors is
        never written by anyone, so it stays zero."""
        if any(p.grad is not g for p, g in zip(self._params, self._grad_views, strict=True)):
            self._bind_grads()

    def step_hooks(self) -> bool:
        """Whether a step pre- or post-hook is registered (on this optimizer or globally):
        without one, :meth:`update` does what ``step()`` does, without torch's wrapper
        (a ``record_function`` for the profiler and the hook walks, about 20 us a call)."""
        return bool(
            self._optimizer_step_pre_hooks
            or self._optimizer_step_post_hooks
            or _optimizer._global_optimizer_pre_hooks
            or _optimizer._global_optimizer_post_hooks
        )

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> None:  # type: ignore[override]
        """One Adam step over the whole buffer, with torch's single-tensor formulas."""
        if closure is not None:
            raise ValueError("FlatAdam.step takes no closure")
        self.update()

    @torch.no_grad()
    def update(self) -> None:
        """The step's arithmetic (``step()`` without a closure, called without torch's
        profiling wrapper and hooks: see :meth:`step_hooks`)."""
        if any(p.grad is not g for p, g in zip(self._params, self._grad_views, strict=True)):
            # a gradient was replaced rather than accumulated into (set by hand, say)
            for p, g in zip(self._params, self._grad_views, strict=True):
                g.copy_(p.grad if p.grad is not None else torch.zeros_like(g))
            self._bind_grads()
        if not self.state or self.state[self._params[0]].get("exp_avg") is None:
            self._bind_state()
        group = self.param_groups[0]
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        self._step.add_(scalar(1.0))
        step = self._step.item()
        bias_correction1 = 1 - beta1**step
        bias_correction2 = 1 - beta2**step
        step_size = lr / bias_correction1
        bias_correction2_sqrt = bias_correction2**0.5
        self._exp_avg.lerp_(self._grad, 1 - beta1)
        # the Python floats that torch would wrap, then cast to float32 in four dispatched
        # operations each time, as float32 0-dim tensors (scalar(): the same cast, once)
        self._exp_avg_sq.mul_(scalar(beta2)).addcmul_(self._grad, self._grad, value=1 - beta2)
        self._bias_correction2_sqrt.fill_(bias_correction2_sqrt)
        denom = torch.sqrt(self._exp_avg_sq, out=self._denom).div_(self._bias_correction2_sqrt).add_(scalar(eps))
        self._flat.addcdiv_(self._exp_avg, denom, value=-step_size)

    def state_dict(self) -> dict[str, Any]:
        """torch's layout, each parameter with a step tensor of its own (as torch's Adam,
        which increments each one, expects)."""
        packed: dict[str, Any] = _unwrapped(torch.optim.Optimizer.state_dict)(self)
        for entry in packed["state"].values():
            entry["step"] = entry["step"].clone()
        return packed

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """torch's loading, then the loaded moments copied into the flat buffers."""
        _unwrapped(torch.optim.Optimizer.load_state_dict)(self, state_dict)
        self._params = list(self.param_groups[0]["params"])
        loaded = [self.state.get(p, {}) for p in self._params]
        if all("exp_avg" in s for s in loaded):
            self._exp_avg = self._flatten(self._exp_avg.numel(), [s["exp_avg"] for s in loaded])
            self._exp_avg_sq = self._flatten(self._exp_avg_sq.numel(), [s["exp_avg_sq"] for s in loaded])
            steps = {float(s["step"]) for s in loaded}
            if len(steps) != 1:
                raise ValueError(f"FlatAdam: the loaded parameters are at different steps {sorted(steps)}")
            self._step = torch.tensor(steps.pop())
            self._bind_state()
        elif any(loaded):
            raise ValueError("FlatAdam: the loaded state has moments for some parameters only")
