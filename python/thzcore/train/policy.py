"""SB3's TD3 policy without its per-step mode switches."""

from __future__ import annotations

from stable_baselines3.td3.policies import TD3Policy


class PaperTD3Policy(TD3Policy):
    """``TD3Policy`` ("MlpPolicy") whose ``set_training_mode`` returns at once when the
    mode does not change.

    SB3 switches the policy between training and evaluation mode two or three times per
    environment step (collecting, predicting, training), each a walk over every module of
    the actor, the critics and their targets. The networks here have no dropout or batch
    normalisation, so the mode changes no number; the walk was about 2 % of an Algorithm 1
    run (benches/bench_algorithm1.py)."""

    def set_training_mode(self, mode: bool) -> None:
        if mode != self.training:
            super().set_training_mode(mode)
