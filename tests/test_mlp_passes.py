"""The written-out passes of :mod:`thzcore.train.mlp_passes` against autograd on the same
modules (bit for bit: the same aten operations) and against central differences in float64
(an independent check of the formulas)."""

import pytest

pytest.importorskip("stable_baselines3")

import torch
from torch import nn

from thzcore.train.mlp_passes import MLPPasses


def _net(widths, last=None, dtype=torch.float32, seed=0):
    torch.manual_seed(seed)
    layers = []
    for k, (a, b) in enumerate(zip(widths, widths[1:], strict=False)):
        layers.append(nn.Linear(a, b, dtype=dtype))
        if k < len(widths) - 2:
            layers.append(nn.ReLU())
    if last is not None:
        layers.append(last())
    return nn.Sequential(*layers)


def _autograd(net, x, grad_out):
    x = x.clone().requires_grad_(True)
    for p in net.parameters():
        p.grad = None
    net(x).backward(grad_out)
    return [p.grad.clone() for p in net.parameters()], x.grad.clone()


def _written_out(net, x, grad_out):
    passes = MLPPasses.of(net)
    assert passes is not None
    for p in net.parameters():
        p.grad = torch.full_like(p, float("nan"))  # every entry must be written
    with torch.no_grad():
        out, saved = passes.forward_saved(x)
        grad_in = passes.backward(grad_out, saved, input_grad=True)
    return out, [p.grad.clone() for p in net.parameters()], grad_in


@pytest.mark.parametrize(
    ("widths", "last"),
    [((6, 256, 128, 1), None), ((3, 256, 128, 3), nn.Tanh), ((5, 7), None), ((4, 9, 3), nn.Tanh)],
    ids=["critic", "actor", "one-layer", "small"],
)
def test_passes_equal_autograd_bit_for_bit(widths, last):
    torch.set_num_threads(1)
    net = _net(widths, last)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(32, widths[0], generator=gen)
    grad_out = torch.randn(32, widths[-1], generator=gen)
    grads, grad_x = _autograd(net, x, grad_out)
    with torch.no_grad():
        reference_out = net(x)
    out, written, grad_in = _written_out(net, x, grad_out)
    assert torch.equal(out, reference_out)
    for g, w in zip(grads, written, strict=True):
        assert torch.equal(g, w)
    assert torch.equal(grad_in, grad_x)
    # the forward alone, as the target networks and predict use it
    with torch.no_grad():
        assert torch.equal(MLPPasses.of(net).forward(x), reference_out)


def test_passes_match_central_differences_in_float64():
    net = _net((3, 5, 4, 2), nn.Tanh, dtype=torch.float64, seed=2)
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(6, 3, generator=gen, dtype=torch.float64)
    weights = torch.randn(6, 2, generator=gen, dtype=torch.float64)  # loss = sum(out * weights)
    _, grads, grad_in = _written_out(net, x, weights)
    h = 1e-6

    def loss() -> float:
        with torch.no_grad():
            return float((net(x) * weights).sum())

    with torch.no_grad():
        for p, g in zip(net.parameters(), grads, strict=True):
            flat, gflat = p.view(-1), g.view(-1)
            for i in range(flat.numel()):
                keep = float(flat[i])
                flat[i] = keep + h
                up = loss()
                flat[i] = keep - h
                down = loss()
                flat[i] = keep
                assert abs((up - down) / (2 * h) - float(gflat[i])) < 1e-7
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                keep = float(x[i, j])
                x[i, j] = keep + h
                up = loss()
                x[i, j] = keep - h
                down = loss()
                x[i, j] = keep
                assert abs((up - down) / (2 * h) - float(grad_in[i, j])) < 1e-7


def test_passes_refuse_what_they_do_not_write_out():
    assert MLPPasses.of(nn.Sequential(nn.Linear(3, 4), nn.LeakyReLU(), nn.Linear(4, 1))) is None
    assert MLPPasses.of(nn.Sequential(nn.Linear(3, 4), nn.Dropout(0.1), nn.Linear(4, 1))) is None
    assert MLPPasses.of(nn.Sequential(nn.Linear(3, 4, bias=False))) is None
    assert MLPPasses.of(nn.Sequential(nn.ReLU(), nn.Linear(3, 4))) is None
    assert MLPPasses.of(nn.Linear(3, 4)) is None
    hooked = nn.Sequential(nn.Linear(3, 4))
    hooked[0].register_forward_hook(lambda *_: None)
    assert MLPPasses.of(hooked) is None


def test_the_forward_pass_follows_parameters_moved_to_new_storage():
    """The transposed weights are kept between calls; a parameter whose ``.data`` is rebound
    (FlatAdam and the flat targets do it) or changed in place is seen by the next call."""
    torch.set_num_threads(1)
    net = _net((6, 16, 8, 1))
    passes = MLPPasses.of(net)
    x = torch.randn(4, 6, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        assert torch.equal(passes.forward(x), net(x))
        for p in net.parameters():
            p.data = p.data.clone() * 1.5 + 0.25  # new storage, new values
        assert torch.equal(passes.forward(x), net(x))
        assert torch.equal(passes.forward_saved(x)[0], net(x))
        for p in net.parameters():
            p.mul_(-0.5)  # in place: the same storage
        assert torch.equal(passes.forward(x), net(x))
