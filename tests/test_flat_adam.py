"""FlatAdam against torch's own Adam, bit for bit, on the shapes of TD3's networks."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")

from thzcore.train.flat_adam import FlatAdam  # noqa: E402


def _nets(seed: int) -> list[torch.nn.Module]:
    torch.manual_seed(seed)

    def mlp(n_in: int, n_out: int) -> torch.nn.Module:
        return torch.nn.Sequential(
            torch.nn.Linear(n_in, 256),
            torch.nn.ReLU(),
            torch.nn.Linear(256, 128),
            torch.nn.ReLU(),
            torch.nn.Linear(128, n_out),
        )

    # twin critics (6 -> 1, a bias of one element) and an actor (3 -> 3)
    return [mlp(6, 1), mlp(6, 1), mlp(3, 3)]


def _loss(nets: list[torch.nn.Module], k: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(k)
    x6, x3 = torch.randn(32, 6, generator=g), torch.randn(32, 3, generator=g)
    y = torch.randn(32, 1, generator=g)
    return sum(((n(x6 if i < 2 else x3) - y) ** 2).mean() for i, n in enumerate(nets))  # type: ignore[return-value]


def _train(nets: list[torch.nn.Module], opt: torch.optim.Optimizer, steps: range) -> None:
    for k in steps:
        opt.zero_grad()
        _loss(nets, k).backward()
        opt.step()


def _params(nets: list[torch.nn.Module]) -> list[torch.Tensor]:
    return [p.detach().clone() for n in nets for p in n.parameters()]


def _same_bits(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(
        x.shape == y.shape and torch.equal(x.view(torch.int32), y.view(torch.int32)) for x, y in zip(a, b, strict=True)
    )


def test_the_same_bits_as_torch_adam() -> None:
    ref, flat = _nets(0), _nets(0)
    _train(ref, torch.optim.Adam([p for n in ref for p in n.parameters()], lr=1e-3), range(50))
    _train(flat, FlatAdam([p for n in flat for p in n.parameters()], lr=1e-3), range(50))
    assert not _same_bits(_params(ref), _params(_nets(0)))  # the parameters moved
    assert _same_bits(_params(ref), _params(flat))


def test_state_dict_is_torchs_layout_both_ways() -> None:
    # 20 steps with torch's Adam, its state loaded into FlatAdam, 20 more: as 40 with torch
    ref, mixed = _nets(1), _nets(1)
    ref_opt = torch.optim.Adam([p for n in ref for p in n.parameters()], lr=3e-4)
    _train(ref, ref_opt, range(20))
    mixed_params = [p for n in mixed for p in n.parameters()]
    for p, q in zip(mixed_params, [p for n in ref for p in n.parameters()], strict=True):
        p.data.copy_(q.data)
    flat = FlatAdam(mixed_params, lr=3e-4)
    flat.load_state_dict(copy.deepcopy(ref_opt.state_dict()))
    _train(ref, ref_opt, range(20, 40))
    _train(mixed, flat, range(20, 40))
    assert _same_bits(_params(ref), _params(mixed))
    # and back: FlatAdam's state_dict continues in torch's Adam
    back = _nets(2)
    back_params = [p for n in back for p in n.parameters()]
    for p, q in zip(back_params, mixed_params, strict=True):
        p.data.copy_(q.data)
    torch_opt = torch.optim.Adam(back_params, lr=3e-4)
    torch_opt.load_state_dict(copy.deepcopy(flat.state_dict()))
    _train(back, torch_opt, range(40, 50))
    _train(mixed, flat, range(40, 50))
    assert _same_bits(_params(back), _params(mixed))


def test_refuses_what_it_does_not_compute() -> None:
    params = list(_nets(0)[0].parameters())
    with pytest.raises(ValueError, match="weight_decay"):
        FlatAdam(params, weight_decay=0.1)
    with pytest.raises(ValueError, match="amsgrad"):
        FlatAdam(params, amsgrad=True)
    with pytest.raises(ValueError, match="float32"):
        FlatAdam([torch.zeros(3, dtype=torch.float64, requires_grad=True)])


def test_training_never_imports_the_compiler_stack() -> None:
    code = (
        "import sys, torch\n"
        "from thzcore.train.flat_adam import FlatAdam\n"
        "net = torch.nn.Linear(4, 2)\n"
        "opt = FlatAdam(net.parameters())\n"
        "for _ in range(3):\n"
        "    opt.zero_grad(); net(torch.ones(1, 4)).sum().backward(); opt.step()\n"
        "opt.load_state_dict(opt.state_dict())\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "False"


@pytest.mark.timeout(300)
def test_the_full_variant_trains_the_same_weights_with_flat_adam_as_with_torch_adam(tmp_path, monkeypatch):
    """train_full's model uses FlatAdam on the CPU; a tiny run (past learning_starts, several
    episode ends) gives the same exported weights bit for bit as the run with torch's Adam."""
    pytest.importorskip("stable_baselines3")
    import numpy as np

    import thzcore
    import thzcore.train.flat_adam as flat_adam
    from thzcore.train.config import FullConfig
    from thzcore.train.full import make_training, train_full

    tiny = FullConfig(
        total_timesteps=96,
        demonstrations=0,
        hover_value_topologies=0,
        n_envs=2,
        learning_starts=32,
        batch_size=16,
        buffer_size=512,
        train_t_min=4.0,
        train_t_max=6.0,
        outage_samples=512,
        checkpoint_every=10**6,
    )
    sc = thzcore.Scenario()
    _, model = make_training(sc, tiny, seed=3)
    assert type(model.actor.optimizer) is FlatAdam and type(model.critic.optimizer) is FlatAdam
    train_full(sc, tiny, seed=3, run_dir=tmp_path / "flat", progress=False)
    monkeypatch.setattr(flat_adam, "FlatAdam", torch.optim.Adam)
    _, model = make_training(sc, tiny, seed=3)
    assert type(model.critic.optimizer) is torch.optim.Adam
    train_full(sc, tiny, seed=3, run_dir=tmp_path / "torch", progress=False)
    with np.load(tmp_path / "flat" / "pilot.npz") as a, np.load(tmp_path / "torch" / "pilot.npz") as b:
        assert a.files == b.files and len(a.files) > 4
        for k in a.files:
            if k != "meta":
                assert a[k].tobytes() == b[k].tobytes(), k
