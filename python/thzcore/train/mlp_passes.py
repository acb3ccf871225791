"""The forward and backward passes of SB3's TD3 networks written out: the same aten
operations autograd runs, without the module calls and the autograd graph around them.

A gradient step of TD3 on the paper's networks (256 x 128, batch 32) is a few hundred
small tensor operations; in eager torch each costs a few microseconds of dispatch, and the
``nn.Module`` call machinery (hooks, ``Sequential``, ``extract_features``) and the autograd
engine (recording the graph, then walking it) cost about as much again. :class:`MLPPasses`
holds the layers of an ``nn.Sequential`` of ``Linear`` layers with ``ReLU`` or ``Tanh``
between them and computes

* the forward pass as ``F.linear`` does it for a 2-D input (``addmm(bias, x, weight.t())``),
  then the activation;
* the backward pass as autograd's formulas for these operations compute it
  (``FunctionsManual.cpp``, ``derivatives.yaml``): for ``addmm`` with the transposed weight
  the weight's gradient ``grad.t().mm(input)``, the bias's ``grad.sum(0)``, the input's
  ``grad.mm(weight)``; ``threshold_backward(grad, result, 0)`` for ReLU and
  ``tanh_backward(grad, result)`` for Tanh,

so the numbers are the same bit for bit (``tests/test_lean_td3.py`` compares whole
training runs with SB3's ``TD3.train`` and ``tests/test_mlp_passes.py`` each pass with
autograd's). The gradients are written into the parameters' ``.grad`` tensors, which
:class:`~thzcore.train.flat_adam.FlatAdam` keeps as views of its flat buffer; autograd
would add them to the zeroed buffer, which gives the same values (``0 + g = g``; only a
gradient of exactly ``-0.0`` would become ``+0.0``, and Adam's moments and step are the
same for both).
"""

from __future__ import annotations

import torch
from torch import nn

_ACTIVATIONS = {nn.ReLU: "relu", nn.Tanh: "tanh"}


class MLPPasses:
    """The passes of one ``nn.Sequential`` of ``Linear`` layers, each optionally followed by
    a ReLU or Tanh (SB3's ``create_mlp``); :meth:`of` returns None for anything else."""

    def __init__(self, linears: list[nn.Linear], activations: list[str | None]) -> None:
        self.linears = linears
        self.activations = activations
        # the Parameter objects (what ``module.weight`` returns, without nn.Module's
        # attribute lookup at every use); rebinding their ``.data`` keeps them valid
        self.layers = [(m.weight, m.bias, a) for m, a in zip(linears, activations, strict=True)]
        self._pointers: list[int] = []
        self._forward_layers: list[tuple[torch.Tensor, torch.Tensor, str | None]] = []

    @classmethod
    def of(cls, net: nn.Module) -> MLPPasses | None:
        if type(net) is not nn.Sequential:
            return None
        linears: list[nn.Linear] = []
        activations: list[str | None] = []
        for m in net:
            if type(m) is nn.Linear and m.bias is not None:
                linears.append(m)
                activations.append(None)
            elif type(m) in _ACTIVATIONS and linears and activations[-1] is None:
                activations[-1] = _ACTIVATIONS[type(m)]
            else:
                return None
        if not linears or any(m._forward_hooks or m._forward_pre_hooks for m in [net, *net]):
            return None
        return cls(linears, activations)

    def parameters(self) -> list[torch.Tensor]:
        """The weights and biases, in ``nn.Module.parameters()`` order."""
        return [p for weight, bias, _ in self.layers for p in (weight, bias)]

    def _forward_views(self) -> list[tuple[torch.Tensor, torch.Tensor, str | None]]:
        """``(weight.t(), bias, activation)`` per layer, the transposed views made once and
        made again only when a parameter's storage changed (``.data`` rebound, as
        FlatAdam and the flat targets do): a ``t()`` is a dispatched operation, 18 a step."""
        pointers = [p.data_ptr() for weight, bias, _ in self.layers for p in (weight, bias)]
        if pointers != self._pointers:
            self._forward_layers = [(w.detach().t(), b.detach(), a) for w, b, a in self.layers]
            self._pointers = pointers
        return self._forward_layers

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The network's output (call under ``torch.no_grad``)."""
        for weight_t, bias, activation in self._forward_views():
            x = torch.addmm(bias, x, weight_t)
            if activation == "relu":
                x = torch.relu(x)
            elif activation == "tanh":
                x = torch.tanh(x)
        return x

    def forward_saved(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The output and what the backward pass needs: the input of every layer and the
        output (``[x, h_1, ..., h_L]``, each after its activation)."""
        saved = [x]
        for weight_t, bias, activation in self._forward_views():
            x = torch.addmm(bias, x, weight_t)
            if activation == "relu":
                x = torch.relu(x)
            elif activation == "tanh":
                x = torch.tanh(x)
            saved.append(x)
        return x, saved

    def backward(
        self, grad: torch.Tensor, saved: list[torch.Tensor], params: bool = True, input_grad: bool = False
    ) -> torch.Tensor | None:
        """Back-propagates ``grad`` (the gradient of the output) through the layers; with
        ``params`` writes the weights' and biases' gradients into their ``.grad``, with
        ``input_grad`` returns the gradient of the input (else None)."""
        for k in range(len(self.layers) - 1, -1, -1):
            weight, bias, activation = self.layers[k]
            if activation == "relu":
                grad = torch.ops.aten.threshold_backward.default(grad, saved[k + 1], 0)
            elif activation == "tanh":
                grad = torch.ops.aten.tanh_backward.default(grad, saved[k + 1])
            if params:
                w_grad, b_grad = weight.grad, bias.grad
                if w_grad is None or b_grad is None:
                    raise ValueError("MLPPasses.backward: the parameters need bound .grad tensors")
                torch.mm(grad.t(), saved[k], out=w_grad)
                torch.sum(grad, 0, out=b_grad)
            if k > 0 or input_grad:
                grad = grad.mm(weight)
        return grad if input_grad else None
