"""Algorithm 1 of the paper on the ``paper`` variant: train TD3 on one topology
from a start point, then fly the greedy trajectory under the kinematic limits."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .._arrays import check_memory
from ..envs import UavThzPaperEnv
from ..scenario import Scenario
from ..tracker import Flight, fly_path
from . import checkpoint
from .callbacks import EpisodeCheckpoint, EpisodeProgress, EpisodeRecorder
from .config import TD3Config
from .interrupt import TrainingInterrupted
from .reward import ShiftedReward


def training_memory(cfg: TD3Config, obs_dim: int, act_dim: int) -> tuple[float, float]:
    """Estimated bytes of TD3's networks and of its replay buffer (float32 throughout).

    Networks: the actor and two critics (``net_arch`` each, with biases), each with a
    target copy, a gradient and Adam's two moments (5 copies), plus the activations of
    a mini-batch. Buffer: per transition the observation, the next observation, the
    action, reward, done and timeout (SB3's ``ReplayBuffer``)."""

    def params(n_in: int, n_out: int) -> int:
        widths = [n_in, *cfg.net_arch, n_out]
        return sum((a + 1) * b for a, b in zip(widths, widths[1:], strict=False))

    weights = params(obs_dim, act_dim) + 2 * params(obs_dim + act_dim, 1)
    activations = 6 * cfg.batch_size * sum(cfg.net_arch)
    networks = 4.0 * (5 * weights + activations)
    buffer = 4.0 * cfg.buffer_size * (2 * obs_dim + act_dim + 3)
    return networks, buffer


def check_training_memory(cfg: TD3Config, obs_dim: int, act_dim: int) -> None:
    """ValueError naming ``net_arch`` or ``buffer_size`` (and the limit) when the model
    would not fit in the core's memory limit, before torch allocates anything."""
    networks, buffer = training_memory(cfg, obs_dim, act_dim)
    check_memory("net_arch", ",".join(map(str, cfg.net_arch)), networks)
    check_memory("buffer_size", cfg.buffer_size, networks + buffer)


def check_device(device: str, torch: Any) -> None:
    """ValueError when the requested torch device is not on this machine (stable-baselines3
    would fall back to the CPU without a word)."""
    if device.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(device.split(":")[1]) if ":" in device else 0
        if index >= count:
            raise ValueError(
                f"device = {device!r} is out of range: torch sees {count} CUDA device(s) on this machine; "
                "use 'cpu' or 'auto'"
            )
    if device == "mps" and not torch.backends.mps.is_available():
        raise ValueError(
            "device = 'mps' is out of range: torch sees no MPS device on this machine; use 'cpu' or 'auto'"
        )


def make_td3(env: Any, cfg: TD3Config, seed: int, tensorboard_log: str | None = None) -> Any:
    """SB3 TD3 with the hyperparameters of ``cfg`` (actor and critics share ``net_arch``)."""
    check_training_memory(cfg, int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape)))
    import torch
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecEnv

    from .flat_adam import optimizer_kwargs
    from .lean_td3 import LeanTD3
    from .lean_vec_env import CopyFreeVecEnv
    from .policy import PaperTD3Policy

    check_device(cfg.device, torch)
    if not isinstance(env, VecEnv) and isinstance(env.unwrapped, UavThzPaperEnv):
        # SB3's own wrapping (Monitor, then a DummyVecEnv) without the deep copy of every
        # step's infos, which the paper env builds afresh (lean_vec_env.py)
        single = env
        env = CopyFreeVecEnv([lambda: Monitor(single)])

    torch.set_num_threads(cfg.torch_threads)
    n = env.action_space.shape[0]
    noise = NormalActionNoise(mean=np.zeros(n), sigma=cfg.exploration_noise * np.ones(n))
    # FlatAdam: torch's Adam arithmetic in a few operations a step, and no import of torch's
    # compiler stack (benches/bench_algorithm1.py); CUDA/MPS keep torch's Adam.
    optimizer = optimizer_kwargs(cfg.device)
    # LeanTD3: TD3's update with fewer tensor operations around it, bit for bit (lean_td3.py)
    return LeanTD3(
        PaperTD3Policy,
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=noise,
        policy_delay=cfg.policy_delay,
        target_policy_noise=cfg.target_policy_noise,
        target_noise_clip=cfg.target_noise_clip,
        policy_kwargs={"net_arch": list(cfg.net_arch), **optimizer},
        tensorboard_log=tensorboard_log,
        seed=seed,
        device=cfg.device,
        verbose=0,
    )


def make_paper_env(
    scenario: Scenario, sbs: np.ndarray, start: np.ndarray, cfg: TD3Config, outage_seed: int
) -> UavThzPaperEnv:
    """The paper env for Algorithm 1; one outage seed for every episode, so the
    reward is a fixed function of position (common random numbers)."""
    return UavThzPaperEnv(
        scenario=scenario,
        sbs=sbs,
        start=start,
        episode_steps=cfg.episode_steps,
        outage_samples=cfg.outage_samples,
        outage_seed=outage_seed,
        geometry=cfg.geometry,
        outage_method=cfg.outage_method,
    )


@dataclasses.dataclass
class Greedy:
    """The deterministic policy's trajectory on the paper env."""

    waypoints: np.ndarray
    """(steps + 1, 3) positions, start first, m."""
    outage: np.ndarray
    """(steps + 1,) network outage at each waypoint (the env's estimate)."""
    hover_index: int
    """The waypoint the UAV stops at."""
    flight: Flight
    """The waypoints up to ``hover_index`` flown under the kinematic limits."""


def greedy_trajectory(model: Any, env: UavThzPaperEnv, hover: str = "best") -> Greedy:
    """Rolls out the deterministic policy; the UAV flies to the best waypoint
    (lowest outage under the env's common random numbers; the earliest on ties)
    or, with ``hover="last"``, to the end of the rollout."""
    obs, info = env.reset()
    points, outages = [env.position], [info["outage"]]
    for _ in range(env.episode_steps):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, _, info = env.step(action)
        points.append(env.position)
        outages.append(info["outage"])
    waypoints, values = np.array(points), np.array(outages)
    stop = int(np.argmin(values)) if hover == "best" else len(waypoints) - 1
    return Greedy(waypoints, values, stop, fly_path(env.scenario, waypoints[: stop + 1]))


@dataclasses.dataclass
class PaperTrainer:
    """Algorithm 1 with checkpoints; the model and its env survive topology changes.

    ``run_dir``: where checkpoints, ``episodes.csv`` and TensorBoard logs go (None:
    nothing is written). Rewards of every episode accumulate in ``history``.
    """

    scenario: Scenario
    cfg: TD3Config
    seed: int
    run_dir: Path | None = None
    progress: bool = True
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    topology_index: int = 0

    def __post_init__(self) -> None:
        self.model: Any = None  # the SB3 TD3 model, once set_topology() made it
        self.env: UavThzPaperEnv | None = None
        self.outage_seed = int(np.random.default_rng(self.seed).integers(0, 2**62))
        if self.run_dir is not None:
            self.run_dir = Path(self.run_dir)

    @property
    def paper_env(self) -> UavThzPaperEnv:
        """The training env (after :meth:`set_topology`)."""
        if self.env is None:
            raise ValueError("call set_topology(sbs, start) first")
        return self.env

    # -- state ------------------------------------------------------------------------------

    def _state(self) -> dict[str, Any]:
        return {
            "variant": "paper",
            "seed": self.seed,
            "outage_seed": self.outage_seed,
            "cfg": self.cfg.to_dict(),
            "scenario": self.scenario.to_dict(),
            "sbs": self.paper_env.sbs.tolist(),
            "start": self.paper_env.start.tolist(),
            "topology_index": self.topology_index,
            "episodes": self.history,
        }

    def save(self) -> None:
        if self.run_dir is not None and self.model is not None:
            checkpoint.save(self.run_dir, self.model, self._state())

    @classmethod
    def resume(
        cls, run_dir: Path, progress: bool = True, trust_run_dir: bool = False, **cfg_changes: Any
    ) -> PaperTrainer:
        """A trainer in the state of the last checkpoint in ``run_dir``; ``cfg_changes``
        override saved TD3Config fields (e.g. a larger ``episodes`` budget). The episode
        log is rewritten to the checkpoint's episodes (a crash may have left later ones).
        ``trust_run_dir`` allows the old pickle format (see :mod:`.checkpoint`)."""
        run_dir = Path(run_dir)
        state = checkpoint.load_state(run_dir)
        if state is None:
            raise ValueError(f"resume: {run_dir} holds no {checkpoint.STATE}")
        if state["variant"] != "paper":
            raise ValueError(f"resume: {run_dir} holds a {state['variant']!r} run, not 'paper'")
        tr = cls(
            scenario=checkpoint.scenario_of(run_dir, state),
            cfg=checkpoint.config_of(run_dir, state, cfg_changes),
            seed=state["seed"],
            run_dir=run_dir,
            progress=progress,
            history=state["episodes"],
            topology_index=state["topology_index"],
        )
        tr.outage_seed = state["outage_seed"]
        try:
            tr.env = make_paper_env(
                tr.scenario, np.array(state["sbs"]), np.array(state["start"]), tr.cfg, tr.outage_seed
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{run_dir / checkpoint.STATE}: sbs or start: {exc}") from None
        tr.model = checkpoint.load_model(
            run_dir,
            ShiftedReward(tr.env),
            cfg=tr.cfg,
            seed=tr.seed,
            device=tr.cfg.device,
            torch_threads=tr.cfg.torch_threads,
            trust=trust_run_dir,
            state=state,
        )
        checkpoint.rewrite_episode_log(run_dir, tr.history)
        return tr

    # -- Algorithm 1 ----------------------------------------------------------------------

    def set_topology(self, sbs: np.ndarray, start: np.ndarray) -> None:
        """Line 1 of Algorithm 1: a new topology, training from the UAV's position.
        The networks carry over; the replay buffer is emptied because its rewards
        belong to the old topology."""
        if self.env is None:
            self.env = make_paper_env(self.scenario, sbs, start, self.cfg, self.outage_seed)
            tb = None if self.run_dir is None else str(self.run_dir / "tb")
            self.model = make_td3(ShiftedReward(self.env), self.cfg, self.seed, tensorboard_log=tb)
            return
        self.env.set_topology(sbs)
        self.env.set_start(start)
        self.topology_index += 1
        self.model.replay_buffer.reset()

    def episodes_done_on_topology(self) -> int:
        return sum(1 for e in self.history if e.get("topology", 0) == self.topology_index)

    def train(self, episodes: int | None = None) -> list[dict[str, Any]]:
        """Trains until ``episodes`` (default cfg.episodes) episodes are done on the
        current topology; returns this topology's episode records."""
        if self.model is None:
            raise ValueError("train: call set_topology(sbs, start) first")
        target = self.cfg.episodes if episodes is None else episodes
        todo = target - self.episodes_done_on_topology()
        if todo > 0:
            callbacks = [
                _TaggedRecorder(self.run_dir, self.history, self.topology_index),
                EpisodeCheckpoint(self.cfg.checkpoint_every, self.history, self.save),
                EpisodeProgress(
                    target,
                    _TopologyView(self.history, self.topology_index),
                    desc=f"topology {self.topology_index}",
                    disable=not self.progress,
                ),
            ]
            try:
                self.model.learn(
                    total_timesteps=todo * self.cfg.episode_steps,
                    callback=callbacks,
                    reset_num_timesteps=False,
                    tb_log_name=f"td3_topology{self.topology_index}",
                )
            except KeyboardInterrupt:
                self.save()
                raise TrainingInterrupted(self.run_dir) from None
            self.save()
        return [e for e in self.history if e.get("topology", 0) == self.topology_index]

    def greedy(self) -> Greedy:
        # A fresh env with the same topology, start and outage seed: the greedy
        # rollout must not advance the training env's episode.
        env = make_paper_env(self.scenario, self.paper_env.sbs, self.paper_env.start, self.cfg, self.outage_seed)
        return greedy_trajectory(self.model, env, hover=self.cfg.hover)


class _TaggedRecorder(EpisodeRecorder):
    """Records episodes with the index of the topology they trained on."""

    overlap_safe = True
    """Like its base class, acts only when an episode ends (thzcore.train.lean_collect)."""

    def __init__(self, run_dir: Path | None, history: list[dict[str, Any]], topology: int) -> None:
        super().__init__(run_dir, history)
        self.topology = topology

    def _on_step(self) -> bool:
        before = len(self.history)
        super()._on_step()
        if len(self.history) > before:
            self.history[-1]["topology"] = self.topology
        return True


class _TopologyView:
    """The episodes of one topology, as a live list view for the progress bar, while
    :meth:`PaperTrainer.train` appends this topology's episodes to the history (the
    progress bar asks for the length at every step: counted, not filtered, each time)."""

    def __init__(self, history: list[dict[str, Any]], topology: int) -> None:
        self._h, self._t = history, topology
        self._before = [e for e in history if e.get("topology", 0) == topology]
        self._start = len(history)

    def _items(self) -> list[dict[str, Any]]:
        return self._before + self._h[self._start :]

    def __len__(self) -> int:
        return len(self._before) + len(self._h) - self._start

    def __getitem__(self, k: int) -> dict[str, Any]:
        return self._items()[k]
