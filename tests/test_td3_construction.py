"""make_td3's faster construction (FlatAdam, PaperTD3Policy) learns exactly what SB3's
"MlpPolicy" with torch's Adam learns: the same weights, bit for bit, after a short run."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from stable_baselines3.td3.policies import TD3Policy  # noqa: E402

import thzcore  # noqa: E402
from thzcore.train import TD3Config, flat_adam, policy  # noqa: E402
from thzcore.train.algorithm1 import make_paper_env, make_td3  # noqa: E402
from thzcore.train.reward import ShiftedReward  # noqa: E402

CFG = TD3Config(learning_starts=40, batch_size=16, buffer_size=200, net_arch=(64, 32))


def _model() -> Any:
    sc = thzcore.Scenario()
    env = make_paper_env(sc, thzcore.random_topology(sc, 4, 2), np.array([70.0, 80.0, 90.0]), CFG, 5)
    return make_td3(ShiftedReward(env), CFG, seed=3)


def _trained(steps: int = 120) -> Any:
    model = _model()
    model.learn(total_timesteps=steps)
    return model


def _bits(model: Any) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone().view(torch.int32) for k, v in model.policy.state_dict().items()}


def test_fast_construction_learns_the_same_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _trained()
    assert isinstance(fast.critic.optimizer, flat_adam.FlatAdam)
    assert isinstance(fast.policy, policy.PaperTD3Policy) and fast.policy._mode_free
    monkeypatch.setattr(flat_adam, "FlatAdam", torch.optim.Adam)
    monkeypatch.setattr(policy, "PaperTD3Policy", TD3Policy)
    reference = _trained()
    assert type(reference.critic.optimizer) is torch.optim.Adam and type(reference.policy) is TD3Policy
    a, b = _bits(fast), _bits(reference)
    assert a.keys() == b.keys()
    untrained = _bits(_model())
    assert any(not torch.equal(a[k], untrained[k]) for k in a)  # training changed the weights
    assert all(torch.equal(a[k], b[k]) for k in a)
    np.testing.assert_array_equal(fast.replay_buffer.rewards, reference.replay_buffer.rewards)


def test_a_mode_dependent_module_keeps_sb3s_mode_switch() -> None:
    from gymnasium import spaces

    box = spaces.Box(-1.0, 1.0, (3,), np.float32)
    plain = policy.PaperTD3Policy(box, box, lambda _: 1e-3, net_arch=[8])
    assert plain._mode_free
    dropout = policy.PaperTD3Policy(box, box, lambda _: 1e-3, net_arch=[8], activation_fn=torch.nn.Dropout)
    assert not dropout._mode_free
    layers = [m for m in dropout.actor.modules() if isinstance(m, torch.nn.Dropout)]
    dropout.set_training_mode(False)
    assert layers and not any(m.training for m in layers)
    dropout.set_training_mode(True)
    assert all(m.training for m in layers)
