"""SB3's TD3 policy without its per-step mode switches."""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.td3.policies import Actor, TD3Policy

_MODE_FREE = (
    torch.nn.Linear,
    torch.nn.ReLU,
    torch.nn.Tanh,
    torch.nn.Flatten,
    torch.nn.Identity,
    torch.nn.Sequential,
    torch.nn.ModuleList,
    Actor,
    ContinuousCritic,
    FlattenExtractor,
    TD3Policy,
)
"""Modules whose output does not depend on training or evaluation mode."""


class PaperTD3Policy(TD3Policy):
    """``TD3Policy`` ("MlpPolicy") whose ``set_training_mode`` only records the mode when no
    module of the policy depends on it.

    SB3 switches the policy between training and evaluation mode two or three times per
    environment step (collecting, predicting, training), each a walk over every module of
    the actor and the critics. These networks (linear layers and activations) have no
    dropout or batch normalisation, so the mode changes no number and the walks were about
    2 % of an Algorithm 1 run (benches/bench_algorithm1.py). With any other module (a
    ``net_arch`` or extractor that adds one) the walk happens as in SB3."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._mode_free = all(m is self or type(m) in _MODE_FREE for m in self.modules())

    def set_training_mode(self, mode: bool) -> None:
        if self._mode_free:
            # nn.Module.__setattr__ would first look for the name among the parameters,
            # buffers and submodules (three times a step)
            object.__setattr__(self, "training", mode)
        else:
            super().set_training_mode(mode)
