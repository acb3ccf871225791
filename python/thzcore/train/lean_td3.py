"""SB3's TD3 with a leaner gradient step: the same update, fewer tensor operations around it.

``TD3.train`` per gradient step, besides the networks' forward and backward passes: five
copies of the sampled batch into new tensors, a tensor cloned only to hold the target
noise, ``0 + loss_1 + loss_2`` for the critic loss (the ``sum`` of a generator), the twin
target values concatenated then reduced along a dimension, and at every policy update two
Polyak averages that walk every parameter of the actor and the critics (two tensor
operations each, 36 in all). :class:`LeanTD3` does the same arithmetic with:

* the batch as tensors over the sampled arrays (the same ``np.random.randint`` draws as
  SB3's ``ReplayBuffer.sample``); with one env, :class:`SampledBatch` takes the rows into
  the same arrays every step, and SB3's second draw, ``randint(0, high=1)``, which is all
  zeros and consumes nothing from the generator, is left out;
* the target noise drawn into an empty tensor of the actions' shape (the same
  ``normal_`` call on the same generator, so the same numbers);
* ``loss_1 + loss_2`` (adding 0 first changes no bit and no gradient);
* the elementwise minimum of the two target values (the same selection);
* the actor loss differentiated for the actor's parameters only: SB3's backward also
  accumulates the critic's gradients of it, which the next critic update zeroes unread;
* with :class:`~thzcore.train.flat_adam.FlatAdam` on both networks, the targets' parameters
  in one flat buffer per network laid out like the optimizer's, so each Polyak average is
  the same two elementwise operations applied once.

For SB3's MLP ``Actor`` and ``ContinuousCritic`` with :class:`FlatAdam` (and no optimizer
step hook), the gradient step and :meth:`LeanTD3.predict` go further: the networks' forward
and backward passes are written out (:mod:`.mlp_passes`: the aten operations autograd runs
for them, without the module calls and the autograd graph), and FlatAdam's arithmetic is
called without torch's step wrapper. On that path the gradients are not zeroed first (the
backward passes overwrite every entry), the two gradient seeds of the losses are made once,
the target noise is drawn into one tensor, and the Python numbers of the target values are
float32 0-dim tensors (:func:`~thzcore.train.flat_adam.scalar`: torch would cast each one
in four dispatched operations). Anything else takes the autograd path above.

``tests/test_lean_td3.py`` checks a short run against ``TD3.train`` bit for bit (weights,
targets and Adam moments). Anything outside what it covers (a ``VecNormalize`` env,
n-step or other replay buffers, batch-norm statistics, ``optimize_memory_usage``, an
optimizer that is not FlatAdam for the flat Polyak step) goes through SB3's own code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.td3.policies import Actor

from . import lean_collect
from .flat_adam import FlatAdam, scalar
from .mlp_passes import MLPPasses


class FlatTargets:
    """The parameters of a target network as views into one flat buffer laid out like the
    online network's :class:`FlatAdam` buffer, so that a Polyak step is two operations."""

    def __init__(self, optimizer: FlatAdam, target: torch.nn.Module) -> None:
        self.online = optimizer._flat
        params = list(target.parameters())
        shapes = [p.shape for p in optimizer._params]
        if [p.shape for p in params] != shapes:
            raise ValueError("the target network's parameters do not match the online network's")
        self.flat = torch.zeros_like(self.online)
        views = optimizer._views(self.flat)
        with torch.no_grad():
            for p, view in zip(params, views, strict=True):
                view.copy_(p)
                p.data = view
        self._params = params
        self._pointers = [v.data_ptr() for v in views]
        self._online_pointers = [p.data_ptr() for p in optimizer._params]
        self._optimizer = optimizer

    def bound(self) -> bool:
        """Whether every parameter still lives in the flat buffers (nothing rebound them)."""
        return (
            self._optimizer._flat is self.online
            and [p.data_ptr() for p in self._params] == self._pointers
            and [p.data_ptr() for p in self._optimizer._params] == self._online_pointers
        )

    @torch.no_grad()
    def update(self, tau: float) -> None:
        """``polyak_update(online, target, tau)`` over the whole buffer."""
        self.flat.mul_(scalar(1 - tau))
        torch.add(self.flat, self.online, alpha=tau, out=self.flat)


def _mean(values: list[float]) -> np.float64:
    """``np.mean(values)``; one value (one gradient step a call) is itself, without numpy's
    reduction machinery (about 10 us)."""
    return np.float64(values[0]) if len(values) == 1 else np.float64(np.mean(values))


def normal_noise(noise: NormalActionNoise) -> np.ndarray:
    """``noise()``: numpy's legacy ``normal(mu, sigma)`` is ``mu + sigma * gauss`` per entry
    from the same Gaussian stream as ``standard_normal`` (``legacy_normal`` and
    ``legacy_gauss`` in numpy's ``random/src/legacy``), so this draws the same numbers
    without the broadcasting and the check that sigma >= 0 (SB3 built it from a valid
    sigma); tests/test_lean_collect.py compares both."""
    mu, sigma = noise._mu, noise._sigma
    return (mu + sigma * np.random.standard_normal(np.shape(mu))).astype(noise._dtype)


def shape_of(space: spaces.Space[Any]) -> tuple[int, ...]:
    shape = space.shape
    assert shape is not None, "a Box space has a shape"
    return shape


class Passes:
    """The written-out passes (:mod:`.mlp_passes`) of TD3's actor, critics and their
    targets, for networks SB3's ``Actor`` and ``ContinuousCritic`` build on a flat Box
    observation (no image preprocessing, ``FlattenExtractor``)."""

    def __init__(self, model: TD3) -> None:
        self.nets = (model.actor, model.actor_target, model.critic, model.critic_target)
        made = self._of(model)
        self.ok = made is not None
        if made is not None:
            self.actor, self.actor_target, self.critics, self.critic_targets = made

    def current(self, model: TD3) -> bool:
        """Whether these passes are over the model's networks (nothing replaced them)."""
        nets = (model.actor, model.actor_target, model.critic, model.critic_target)
        return all(a is b for a, b in zip(nets, self.nets, strict=True))

    @staticmethod
    def _of(model: TD3) -> tuple[MLPPasses, MLPPasses, list[MLPPasses], list[MLPPasses]] | None:
        space = model.observation_space
        if not (isinstance(space, spaces.Box) and len(space.shape) == 1 and space.dtype == np.float32):
            return None
        actors = []
        for actor in (model.actor, model.actor_target):
            if type(actor) is not Actor or type(actor.features_extractor) is not FlattenExtractor:
                return None
            actors.append(MLPPasses.of(actor.mu))
        critics: list[list[MLPPasses | None]] = []
        for critic in (model.critic, model.critic_target):
            if type(critic) is not ContinuousCritic or type(critic.features_extractor) is not FlattenExtractor:
                return None
            critics.append([MLPPasses.of(q) for q in critic.q_networks])
        a, a_t = actors
        if a is None or a_t is None or any(c is None for twins in critics for c in twins):
            return None
        online = [c for c in critics[0] if c is not None]
        target = [c for c in critics[1] if c is not None]
        # the gradients the passes write must be all the optimizers read
        for optimizer, nets in ((model.actor.optimizer, [a]), (model.critic.optimizer, online)):
            written = [p for net in nets for p in net.parameters()]
            if not isinstance(optimizer, FlatAdam) or [id(p) for p in optimizer._params] != [id(p) for p in written]:
                return None
        return a, a_t, online, target


class SampledBatch:
    """The arrays a one-env ``ReplayBuffer.sample`` fills, allocated once, and tensors over
    them: :meth:`take` writes the sampled rows into them with ``np.take`` (the values of
    SB3's fancy indexing, without five new arrays and five new tensors a step). The tensors
    are overwritten by the next sample, so a gradient step must be done with them first
    (LeanTD3's are)."""

    def __init__(self, buf: ReplayBuffer, batch_size: int) -> None:
        self._sources = (buf.observations, buf.actions, buf.next_observations, buf.dones, buf.timeouts, buf.rewards)
        self.batch_size = batch_size
        # (buffer rows, envs, *shape) -> (batch, *shape)
        self._obs = np.empty((batch_size, *buf.observations.shape[2:]), dtype=buf.observations.dtype)
        self._actions = np.empty((batch_size, *buf.actions.shape[2:]), dtype=buf.actions.dtype)
        self._next_obs = np.empty((batch_size, *buf.next_observations.shape[2:]), dtype=buf.next_observations.dtype)
        self._dones = np.empty((batch_size, 1), dtype=buf.dones.dtype)
        self._timeouts = np.empty((batch_size, 1), dtype=buf.timeouts.dtype)
        self._rewards = np.empty((batch_size, 1), dtype=buf.rewards.dtype)
        self.tensors = tuple(
            torch.from_numpy(a) for a in (self._obs, self._actions, self._next_obs, self._dones, self._rewards)
        )

    def fits(self, buf: ReplayBuffer, batch_size: int) -> bool:
        """Whether this batch is for ``buf``'s current arrays and this batch size."""
        sources = (buf.observations, buf.actions, buf.next_observations, buf.dones, buf.timeouts, buf.rewards)
        return batch_size == self.batch_size and all(a is b for a, b in zip(sources, self._sources, strict=True))

    def take(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The transitions ``rows`` of env 0: observations, actions, next observations,
        dones (``done * (1 - timeout)``) and rewards, as (batch, *shape) tensors. (``clip``:
        the rows are drawn inside the buffer, so no index is clipped, and numpy writes
        into ``out`` without a buffer.)"""
        obs, actions, next_obs, dones, timeouts, rewards = self._sources
        np.take(obs[:, 0], rows, axis=0, mode="clip", out=self._obs)
        np.take(actions[:, 0], rows, axis=0, mode="clip", out=self._actions)
        np.take(next_obs[:, 0], rows, axis=0, mode="clip", out=self._next_obs)
        np.take(dones[:, 0:1], rows, axis=0, mode="clip", out=self._dones)
        np.take(timeouts[:, 0:1], rows, axis=0, mode="clip", out=self._timeouts)
        np.take(rewards[:, 0:1], rows, axis=0, mode="clip", out=self._rewards)
        # SB3's dones * (1 - timeouts), the same float32 operations
        np.subtract(1, self._timeouts, out=self._timeouts)
        np.multiply(self._dones, self._timeouts, out=self._dones)
        return self.tensors


class LeanTD3(TD3):
    """``stable_baselines3.TD3`` whose ``train`` does the same update with fewer tensor
    operations (see the module docs); everything else is SB3's."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._flat_targets: list[tuple[FlatTargets, torch.nn.Module, torch.nn.Module]] | None = None
        self._passes: Passes | None = None
        self._batch: SampledBatch | None = None
        self._noise: torch.Tensor | None = None
        self._constants: dict[tuple[str, int], torch.Tensor] = {}
        self._rows_ahead: np.ndarray | None = None
        self.overlap_stats: lean_collect.OverlapStats | None = None

    def _lean(self) -> bool:
        buf = self.replay_buffer
        return (
            self._vec_normalize_env is None
            and type(buf) is ReplayBuffer
            and not buf.optimize_memory_usage
            and not self.critic_batch_norm_stats
            and not self.actor_batch_norm_stats
        )

    def _targets(self) -> list[tuple[FlatTargets, torch.nn.Module, torch.nn.Module]] | None:
        """The flat target buffers (made on first use, after any loading of weights), or None
        when an optimizer is not FlatAdam."""
        pairs = ((self.critic, self.critic_target), (self.actor, self.actor_target))
        if not all(isinstance(net.optimizer, FlatAdam) for net, _ in pairs):
            return None
        if self._flat_targets is None or not all(flat.bound() for flat, _, _ in self._flat_targets):
            made: list[tuple[FlatTargets, torch.nn.Module, torch.nn.Module]] = []
            for net, target in pairs:
                optimizer = net.optimizer
                assert isinstance(optimizer, FlatAdam)
                made.append((FlatTargets(optimizer, target), net, target))
            self._flat_targets = made
        return self._flat_targets

    def _sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        """SB3's ``ReplayBuffer.sample`` without a VecNormalize env: the same draws, the same
        values; with one env (:class:`SampledBatch`) into the same arrays every step, else
        the tensors over the freshly indexed arrays."""
        buf = self.replay_buffer
        assert isinstance(buf, ReplayBuffer)
        rows = self._rows_ahead
        self._rows_ahead = None
        if rows is None:
            upper = buf.buffer_size if buf.full else buf.pos
            rows = np.random.randint(0, upper, size=batch_size)
        if buf.n_envs == 1 and self.device.type == "cpu":
            # randint(0, high=1) is all zeros and draws nothing from the generator
            # (tests/test_lean_td3.py checks both), so SB3's second draw is left out
            batch = self._batch
            if batch is None or not batch.fits(buf, batch_size):
                batch = self._batch = SampledBatch(buf, batch_size)
            return batch.take(rows)
        envs = np.random.randint(0, high=buf.n_envs, size=(len(rows),))
        dones = (buf.dones[rows, envs] * (1 - buf.timeouts[rows, envs])).reshape(-1, 1)
        arrays = (
            buf.observations[rows, envs, :],
            buf.actions[rows, envs, :],
            buf.next_observations[rows, envs, :],
            dones,
            buf.rewards[rows, envs].reshape(-1, 1),
        )
        return tuple(torch.as_tensor(a, device=self.device) for a in arrays)

    def draw_ahead(self, rows: np.ndarray) -> None:
        """The rows the next gradient step's mini-batch takes, drawn by the caller where
        SB3's ``ReplayBuffer.sample`` would have drawn them (:mod:`.lean_collect`)."""
        if self._rows_ahead is not None:
            raise RuntimeError("draw_ahead: the rows drawn before were not used")
        self._rows_ahead = rows

    def learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 4,
        tb_log_name: str = "TD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> LeanTD3:
        """SB3's ``learn``; on Algorithm 1's setting (:func:`.lean_collect.applies`, safe
        callbacks) with env steps run beside the gradient steps, the same numbers."""
        if not (self._lean() and lean_collect.applies(self) and lean_collect.callbacks_safe(callback, progress_bar)):
            super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
            return self
        # OffPolicyAlgorithm.learn's names, for the locals the callbacks are given
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        self.overlap_stats = lean_collect.learn(self, total_timesteps, callback, log_interval)
        callback.on_training_end()
        return self

    def _written_out(self) -> Passes | None:
        """The written-out passes when this model's networks and optimizers allow them (and
        no optimizer step hook is registered), else None: autograd's path."""
        if self._passes is None or not self._passes.current(self):
            self._passes = Passes(self)
        optimizers = (self.actor.optimizer, self.critic.optimizer)
        if not self._passes.ok or any(not isinstance(o, FlatAdam) or o.step_hooks() for o in optimizers):
            return None
        return self._passes

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if not self._lean():
            super().train(gradient_steps, batch_size)
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        targets = self._targets()
        passes = self._written_out() if targets is not None else None
        actor_losses: list[float] = []
        critic_losses: list[float] = []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self._sample(batch_size)
            if passes is not None and targets is not None:
                self._step_written_out(passes, targets, batch, actor_losses, critic_losses)
            else:
                self._step_autograd(targets, batch, actor_losses, critic_losses)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if len(actor_losses) > 0:
            self.logger.record("train/actor_loss", _mean(actor_losses))
        self.logger.record("train/critic_loss", _mean(critic_losses))

    @torch.no_grad()
    def _step_written_out(
        self,
        passes: Passes,
        targets: list[tuple[FlatTargets, torch.nn.Module, torch.nn.Module]],
        batch: tuple[torch.Tensor, ...],
        actor_losses: list[float],
        critic_losses: list[float],
    ) -> None:
        """One gradient step with the written-out passes: :meth:`_step_autograd`'s
        operations in its order, the backward passes as autograd computes them."""
        obs, actions, next_obs, dones, rewards = batch
        # the same normal_ call on a tensor of the same shape draws the same numbers; the
        # in-place clamps and add give the values of the out-of-place ones
        noise = self._noise
        if noise is None or noise.shape != actions.shape:
            noise = self._noise = torch.empty_like(actions)
        noise.normal_(0, self.target_policy_noise).clamp_(-self.target_noise_clip, self.target_noise_clip)
        next_actions = passes.actor_target.forward(next_obs).add_(noise).clamp_(-1, 1)
        next_in = torch.cat([next_obs, next_actions], dim=1)
        next_q_values = passes.critic_targets[0].forward(next_in)
        for critic in passes.critic_targets[1:]:
            next_q_values = torch.minimum(next_q_values, critic.forward(next_in))
        # rewards + (1 - dones) * gamma * next_q, the same operations in the same order
        # (scalar(): the Python numbers as the float32 they become, without four casts each)
        target_q_values = rewards + torch.sub(scalar(1.0), dones).mul_(scalar(self.gamma)).mul_(next_q_values)
        q_in = torch.cat([obs, actions], dim=1)
        current = [critic.forward_saved(q_in) for critic in passes.critics]
        # F.mse_loss's operation, without its broadcasting checks (the shapes are equal)
        critic_loss = torch.ops.aten.mse_loss.default(current[0][0], target_q_values, 1)  # 1: mean
        for q, _ in current[1:]:
            critic_loss = critic_loss + torch.ops.aten.mse_loss.default(q, target_q_values, 1)
        critic_losses.append(critic_loss.item())
        critic_optimizer = self.critic.optimizer
        assert isinstance(critic_optimizer, FlatAdam)
        # the backward passes write every gradient entry (no zeroing needed)
        critic_optimizer.prepare_overwrite()
        # d(loss)/d(loss) = 1, passed unchanged through the sum to every twin's mse_loss
        one = self._constant("one", 1, lambda: torch.ones_like(critic_loss))
        for critic, (q, saved) in zip(passes.critics, current, strict=True):
            critic.backward(torch.ops.aten.mse_loss_backward.default(one, q, target_q_values, 1), saved)  # 1: mean
        critic_optimizer.update()
        if self._n_updates % self.policy_delay == 0:
            pi, saved_pi = passes.actor.forward_saved(obs)
            q, saved_q = passes.critics[0].forward_saved(torch.cat([obs, pi], dim=1))
            actor_loss = -q.mean()
            actor_losses.append(actor_loss.item())
            actor_optimizer = self.actor.optimizer
            assert isinstance(actor_optimizer, FlatAdam)
            actor_optimizer.prepare_overwrite()
            # neg, then mean: grad.neg(), then grad.expand(sizes) / numel (autograd's formulas),
            # the same (contiguous, the division's result) tensor at every step
            grad = self._constant(
                "actor_loss_grad", len(q), lambda: torch.ones_like(actor_loss).neg().expand(q.shape) / q.numel()
            )
            grad_in = passes.critics[0].backward(grad, saved_q, params=False, input_grad=True)
            assert grad_in is not None
            # cat's backward: the slice of the actions
            passes.actor.backward(grad_in.narrow(1, obs.shape[1], pi.shape[1]), saved_pi)
            actor_optimizer.update()
            for flat, _, _ in targets:
                flat.update(self.tau)

    def _constant(self, name: str, rows: int, make: Any) -> torch.Tensor:
        """A tensor that is the same at every gradient step (for a batch of ``rows``), made
        once by ``make()``; the steps only read it."""
        key = (name, rows)
        value = self._constants.get(key)
        if value is None:
            value = self._constants[key] = make()
        return value

    def _step_autograd(
        self,
        targets: list[tuple[FlatTargets, torch.nn.Module, torch.nn.Module]] | None,
        batch: tuple[torch.Tensor, ...],
        actor_losses: list[float],
        critic_losses: list[float],
    ) -> None:
        """One gradient step with the networks' modules and autograd."""
        obs, actions, next_obs, dones, rewards = batch
        with torch.no_grad():
            noise = torch.empty_like(actions).normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (self.actor_target(next_obs) + noise).clamp(-1, 1)
            next_q = self.critic_target(next_obs, next_actions)
            next_q_values = next_q[0] if len(next_q) == 1 else torch.minimum(next_q[0], next_q[1])
            for q in next_q[2:]:
                next_q_values = torch.minimum(next_q_values, q)
            target_q_values = rewards + (1 - dones) * self.gamma * next_q_values
        current_q = self.critic(obs, actions)
        critic_loss = F.mse_loss(current_q[0], target_q_values)
        for q in current_q[1:]:
            critic_loss = critic_loss + F.mse_loss(q, target_q_values)
        critic_losses.append(critic_loss.item())
        self.critic.optimizer.zero_grad()
        critic_loss.backward()  # type: ignore[no-untyped-call]
        self.critic.optimizer.step()
        if self._n_updates % self.policy_delay == 0:
            # the critic's own gradients are not wanted here (the next critic update zeroes
            # them first): only the actor's, which are the same without them
            critic_params = list(self.critic.parameters())
            for p in critic_params:
                p.requires_grad_(False)
            try:
                actor_loss = -self.critic.q1_forward(obs, self.actor(obs)).mean()
            finally:
                for p in critic_params:
                    p.requires_grad_(True)
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()  # type: ignore[no-untyped-call]
            self.actor.optimizer.step()
            if targets is not None:
                for flat, _, _ in targets:
                    flat.update(self.tau)
            else:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``_sample_action`` after the warm-up for a Box action space: the policy's
        action scaled to [-1, 1], the exploration noise added and clipped, and unscaled again,
        with the same numpy operations on the same values; the noise of a
        ``NormalActionNoise`` as ``mu + sigma * standard_normal`` (:func:`normal_noise`)."""
        space = self.action_space
        if self.num_timesteps < learning_starts or self.use_sde or not isinstance(space, spaces.Box):
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self._last_obs is not None, "self._last_obs was not set"
        unscaled, _ = self.predict(self._last_obs, deterministic=False)
        low, high = space.low, space.high
        # BasePolicy.scale_action and unscale_action, without the method calls and asserts
        scaled = 2.0 * ((unscaled - low) / (high - low)) - 1.0
        if action_noise is not None:
            noise = normal_noise(action_noise) if type(action_noise) is NormalActionNoise else action_noise()
            scaled = np.clip(scaled + noise, -1, 1)
        return low + (0.5 * (scaled + 1.0) * (high - low)), scaled

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict`` (``BasePolicy.predict``: evaluation mode, the actor's output
        unscaled to the action space, the batch dimension removed for a single observation)
        with the actor's written-out forward pass; SB3's own for anything else."""
        passes = self._written_out()
        shape = self.observation_space.shape
        if (
            passes is None
            or state is not None
            or not isinstance(observation, np.ndarray)
            or observation.dtype != np.float32
            or not self.policy.squash_output
            or shape is None
            or (observation.shape != shape and observation.shape[1:] != shape)
        ):
            return super().predict(observation, state, episode_start, deterministic)
        self.policy.set_training_mode(False)
        obs = torch.as_tensor(observation.reshape((-1, *shape)))
        with torch.no_grad():
            actions = passes.actor.forward(obs).numpy().reshape((-1, *shape_of(self.action_space)))
        actions = self.policy.unscale_action(actions)
        if observation.shape == shape:
            actions = actions.squeeze(axis=0)
        return actions, state

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_flat_targets",
            "_passes",
            "_batch",
            "_noise",
            "_constants",
            "_rows_ahead",
            "overlap_stats",
        ]
