"""LeanTD3's gradient step is SB3's TD3.train bit for bit: after a short run with the same
seed every weight, target weight and Adam moment is equal, with FlatAdam (the flat Polyak
step) and with torch's Adam (SB3's Polyak step)."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

import thzcore
from thzcore.train import TD3Config
from thzcore.train.algorithm1 import make_paper_env
from thzcore.train.flat_adam import FlatAdam
from thzcore.train.lean_td3 import LeanTD3
from thzcore.train.policy import PaperTD3Policy
from thzcore.train.reward import ShiftedReward

SC = thzcore.Scenario()
CFG = TD3Config(learning_starts=20, batch_size=16, buffer_size=64, outage_method="mc", outage_samples=64)


def _trained(cls, flat):
    """A model of ``cls`` as ``make_td3`` builds it (optionally with torch's Adam), after a
    short run past ``learning_starts``; returns it and its weights and Adam moments."""
    env = make_paper_env(SC, thzcore.random_topology(SC, 3, 0), np.array([60.0, 70.0, 80.0]), CFG, 1)
    torch.set_num_threads(1)
    kwargs = {"net_arch": list(CFG.net_arch), **({"optimizer_class": FlatAdam} if flat else {})}
    model = cls(
        PaperTD3Policy,
        ShiftedReward(env),
        learning_rate=CFG.learning_rate,
        buffer_size=CFG.buffer_size,
        learning_starts=CFG.learning_starts,
        batch_size=CFG.batch_size,
        tau=CFG.tau,
        gamma=CFG.gamma,
        action_noise=NormalActionNoise(np.zeros(3), CFG.exploration_noise * np.ones(3)),
        policy_delay=CFG.policy_delay,
        target_policy_noise=CFG.target_policy_noise,
        target_noise_clip=CFG.target_noise_clip,
        policy_kwargs=kwargs,
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=CFG.learning_starts + 45)
    state = {f"policy.{k}": v.clone() for k, v in model.policy.state_dict().items()}
    for name in ("actor", "critic"):
        for k, entry in getattr(model, name).optimizer.state_dict()["state"].items():
            state[f"{name}.adam.{k}.exp_avg"] = entry["exp_avg"].clone()
            state[f"{name}.adam.{k}.exp_avg_sq"] = entry["exp_avg_sq"].clone()
    return model, state


@pytest.mark.parametrize("flat", [True, False], ids=["flat-adam", "torch-adam"])
def test_lean_td3_trains_sb3s_td3_bit_for_bit(flat):
    lean_model, lean = _trained(LeanTD3, flat)
    sb3_model, sb3 = _trained(TD3, flat)
    assert lean_model._n_updates == sb3_model._n_updates == 45
    assert (lean_model._flat_targets is not None) == flat  # the flat Polyak step ran with FlatAdam
    assert lean.keys() == sb3.keys() and len(lean) > 40
    for k in lean:
        assert torch.equal(lean[k], sb3[k]), k
