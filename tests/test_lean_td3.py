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


@pytest.mark.parametrize(
    ("full", "obs_shape"), [(False, (3,)), (True, (3,)), (True, (2, 3))], ids=["filling", "full", "2-d"]
)
def test_the_preallocated_batch_is_sb3s_sample_and_draws_the_same(full, obs_shape):
    """LeanTD3's one-env sample (SampledBatch) against SB3's ReplayBuffer.sample from the same
    numpy state: the same five tensors bit for bit (dones times one minus the timeouts, with
    both set on some rows), and the same generator state afterwards although SB3's second
    draw, ``randint(0, high=1)``, is left out (it draws nothing)."""
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from thzcore.train.lean_td3 import SampledBatch

    obs_space = spaces.Box(-1.0, 1.0, obs_shape, np.float32)
    act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    buf = ReplayBuffer(64, obs_space, act_space, device="cpu", n_envs=1)
    rng = np.random.default_rng(5)
    for _ in range(64 + 7 if full else 40):
        done = rng.random() < 0.3
        buf.add(
            rng.standard_normal((1, *obs_shape)).astype(np.float32),
            rng.standard_normal((1, *obs_shape)).astype(np.float32),
            rng.standard_normal((1, 3)).astype(np.float32),
            rng.standard_normal(1).astype(np.float32),
            np.array([done]),
            [{"TimeLimit.truncated": bool(done and rng.random() < 0.5)}],
        )
    assert buf.full == full and buf.timeouts.any() and (buf.dones * (1 - buf.timeouts)).any()
    batch = SampledBatch(buf, 32)
    assert batch.fits(buf, 32) and not batch.fits(buf, 16)
    for seed in range(5):
        np.random.seed(seed)
        reference = buf.sample(32)
        after_sb3 = np.random.get_state()
        np.random.seed(seed)
        upper = buf.buffer_size if buf.full else buf.pos
        ours = batch.take(np.random.randint(0, upper, size=32))
        after_ours = np.random.get_state()
        assert after_sb3[2:] == after_ours[2:] and np.array_equal(after_sb3[1], after_ours[1])
        expected = (
            reference.observations,
            reference.actions,
            reference.next_observations,
            reference.dones,
            reference.rewards,
        )
        for mine, theirs in zip(ours, expected, strict=True):
            assert mine.dtype == theirs.dtype and mine.shape == theirs.shape
            assert torch.equal(mine, theirs)
