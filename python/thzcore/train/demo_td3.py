"""TD3 with a behaviour-cloning term toward oracle demonstrations (TD3+BC, Fujimoto and Gu
2021, "A minimalist approach to offline reinforcement learning"), for the full variant.

The critic's update is TD3's. The actor's loss at every policy update is

    - (alpha / mean|Q1(s, pi(s))|) mean Q1(s, pi(s))  +  w(t) mean ||pi(s_d) - a_d||^2

with ``s`` the replay batch and ``(s_d, a_d)`` a batch of the same size drawn from the
demonstrations (:mod:`thzcore.train.demonstrations`: the observation at the held-out start
and the oracle's waypoint as an action). The Q term is normalised by its own magnitude
(not differentiated through), so ``alpha`` weighs it against the regression whatever the
scale of the rewards. ``w(t)`` goes linearly from ``bc_weight`` at the first step to
``bc_weight_final`` at the end of the budget (SB3's remaining progress). Before the first
env step, :func:`pretrain_actor` fits the actor to the demonstrations alone (plain
regression), and the actor's target network is set to the result.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import TD3
from stable_baselines3.common.utils import polyak_update


class DemoTD3(TD3):
    """``stable_baselines3.TD3`` with the TD3+BC actor loss (module docstring). Call
    :meth:`set_demonstrations` before training."""

    demo_obs: torch.Tensor | None = None
    demo_actions: torch.Tensor | None = None
    bc_alpha: float = 2.5
    bc_weight: float = 1.0
    bc_weight_final: float = 1.0

    def set_demonstrations(
        self, obs: np.ndarray, actions: np.ndarray, alpha: float, weight: float, weight_final: float
    ) -> None:
        self.demo_obs = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        self.demo_actions = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        self.bc_alpha, self.bc_weight, self.bc_weight_final = float(alpha), float(weight), float(weight_final)

    def bc_weight_now(self) -> float:
        """``w(t)``: linear from ``bc_weight`` to ``bc_weight_final`` over the budget."""
        left = float(self._current_progress_remaining)
        return self.bc_weight_final + (self.bc_weight - self.bc_weight_final) * left

    def bc_loss(self, batch_size: int) -> torch.Tensor:
        """Mean squared distance of the actor's actions to the labels on a demonstration batch."""
        assert self.demo_obs is not None and self.demo_actions is not None, "call set_demonstrations first"
        rows = torch.as_tensor(np.random.randint(0, len(self.demo_obs), size=batch_size), device=self.device)
        error: torch.Tensor = self.actor(self.demo_obs[rows]) - self.demo_actions[rows]
        return (error**2).sum(dim=1).mean()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        weight = self.bc_weight_now()
        actor_losses, critic_losses, bc_losses = [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            with torch.no_grad():
                noise = data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(data.next_observations) + noise).clamp(-1, 1)
                next_q = torch.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q, _ = torch.min(next_q, dim=1, keepdim=True)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q
            current_q = self.critic(data.observations, data.actions)
            critic_loss = F.mse_loss(current_q[0], target_q)
            for q in current_q[1:]:
                critic_loss = critic_loss + F.mse_loss(q, target_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[no-untyped-call]
            self.critic.optimizer.step()
            if self._n_updates % self.policy_delay == 0:
                q = self.critic.q1_forward(data.observations, self.actor(data.observations))
                scale = self.bc_alpha / q.abs().mean().detach().clamp(min=1e-6)
                bc = self.bc_loss(batch_size)
                actor_loss = -scale * q.mean() + weight * bc
                actor_losses.append(actor_loss.item())
                bc_losses.append(bc.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()  # type: ignore[no-untyped-call]
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
            self.logger.record("train/bc_loss", np.mean(bc_losses))
            self.logger.record("train/bc_weight", weight)
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "demo_obs", "demo_actions"]


def pretrain_actor(model: DemoTD3, steps: int, batch_size: int) -> list[float]:
    """``steps`` Adam steps of the actor on the demonstrations alone (its own optimizer),
    then the actor's target set to the actor. Returns the losses."""
    losses = []
    for _ in range(int(steps)):
        loss = model.bc_loss(batch_size)
        model.actor.optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        model.actor.optimizer.step()
        losses.append(float(loss.item()))
    with torch.no_grad():
        for p, t in zip(model.actor.parameters(), model.actor_target.parameters(), strict=True):
            t.copy_(p)
    return losses


__all__: list[Any] = ["DemoTD3", "pretrain_actor"]
