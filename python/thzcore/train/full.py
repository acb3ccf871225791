"""Training the generalising pilot: TD3 on the full variant (topologies change during
the episode; the observation carries the SBSs and their outages), with the full
variant's own hyperparameters (:class:`thzcore.train.config.FullConfig`).

Design (measured in the README's ablation): the waypoint action flown by the path
tracker, a Deep Sets encoder over the antenna slots, the waypoint potential as reward
shaping and a critic with a hover-value head; ``n_envs`` copies of the env step together
with one batched core call. The run directory gets the SB3 checkpoint (resume) and
``pilot.npz``, the actor (and critics) as plain arrays, which
:func:`thzcore.pilot.load` flies with numpy only.

Seeds: copy ``i`` of the vector env is reset with ``TRAIN_SEED_BASE + 1000 seed + i`` and
then draws every later episode from its own generator, so the training topologies come
from generators seeded at 1e9 and above, disjoint from the held-out seeds of
:mod:`thzcore.evaluation` (and from the seeds of ``thz fly`` and the reproduction).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback

from .. import plots
from ..pilot import PILOT_FILE
from ..scenario import Scenario
from . import checkpoint
from .callbacks import StepProgress
from .config import FullConfig
from .export import export_pilot
from .interrupt import TrainingInterrupted

TRAIN_SEED_BASE = 10**9
"""Reset seeds of the training copies start here (see the module docstring)."""


def train_seeds(seed: int, n_envs: int) -> list[int]:
    """The reset seed of each training copy."""
    return [TRAIN_SEED_BASE + 1000 * int(seed) + i for i in range(n_envs)]


def training_scenario(scenario: Scenario, cfg: FullConfig) -> Scenario:
    """``scenario`` with the training's change interval."""
    return scenario.replace(t_min=cfg.train_t_min, t_max=cfg.train_t_max)


def make_vec_env(scenario: Scenario, cfg: FullConfig, seed: int) -> Any:
    """The vector env of the training, seeded, wrapped in the learner's reward."""
    from ..envs.sb3 import UavThzSb3VecEnv
    from .shaping import LearnerReward

    venv = UavThzSb3VecEnv(
        cfg.n_envs,
        scenario=training_scenario(scenario, cfg),
        action=cfg.action,
        outage_method=cfg.outage_method,
        outage_samples=cfg.outage_samples,
        geometry=cfg.geometry,
    )
    venv.seed(train_seeds(seed, cfg.n_envs)[0])  # SB3 seeds copy i with seed + i
    return LearnerReward(venv, scenario.p_out_th, gamma=cfg.gamma if cfg.shaping else None)


def policy_spec(scenario: Scenario, cfg: FullConfig) -> tuple[Any, dict[str, Any]]:
    """The SB3 policy class and its keyword arguments for ``cfg``."""
    kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    if cfg.encoder == "deepsets":
        from .encoder import SlotSetExtractor

        kwargs["features_extractor_class"] = SlotSetExtractor
        kwargs["features_extractor_kwargs"] = {"m_u": scenario.m_u, "phi": tuple(cfg.phi)}
        if cfg.actor_inputs == "topology":
            kwargs["actor_features"] = {"m_u": scenario.m_u, "phi": tuple(cfg.phi), "topology_only": True}
    if cfg.critic == "hover" or "actor_features" in kwargs:
        from .critic import WaypointTD3Policy

        kwargs["hover_value"] = (
            None
            if cfg.critic != "hover"
            else {
                "m_u": scenario.m_u,
                "box": (scenario.area_m, scenario.h_min, scenario.h_max),
                "kappa": cfg.gamma / (1.0 - cfg.gamma),
                "pair": tuple(cfg.pair),
                "link": tuple(cfg.link),
            }
        )
        return WaypointTD3Policy, kwargs
    return "MlpPolicy", kwargs


def make_model(
    env: Any,
    scenario: Scenario,
    cfg: FullConfig,
    seed: int,
    tensorboard_log: str | None = None,
) -> Any:
    """SB3 TD3 on the full variant with ``cfg``."""
    import torch

    from .flat_adam import optimizer_kwargs

    torch.set_num_threads(cfg.torch_threads)
    policy, kwargs = policy_spec(scenario, cfg)
    kwargs.update(optimizer_kwargs(cfg.device))  # FlatAdam on the CPU: torch's Adam bit for bit, faster
    learner: type[TD3] = TD3
    if cfg.demonstrations > 0:
        from .demo_td3 import DemoTD3

        learner = DemoTD3  # TD3+BC; set_demonstrations before training (train_full does)
    return learner(
        policy,
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=cfg.gradient_steps,
        action_noise=exploration_noise(cfg, seed, env.num_envs),
        policy_delay=cfg.policy_delay,
        target_policy_noise=cfg.target_policy_noise,
        target_noise_clip=cfg.target_noise_clip,
        policy_kwargs=kwargs,
        tensorboard_log=tensorboard_log,
        seed=seed,
        device=cfg.device,
        verbose=0,
    )


def make_training(
    scenario: Scenario,
    cfg: FullConfig,
    seed: int,
    tensorboard_log: str | None = None,
    run_dir: Path | None = None,
    progress: bool = False,
) -> tuple[Any, Any]:
    """The seeded vector env and the TD3 model of a fresh training run; with
    ``cfg.demonstrations``, the learner has its demonstrations (labelled, or read back from
    ``run_dir``) and its actor is pretrained on them."""
    env = make_vec_env(scenario, cfg, seed)
    model = make_model(env, scenario, cfg, seed, tensorboard_log=tensorboard_log)
    reseed_copies(env, seed)
    if cfg.demonstrations > 0:
        attach_demonstrations(model, scenario, cfg, seed, run_dir, pretrain=True, progress=progress)
    return env, model


def reseed_copies(env: Any, seed: int) -> None:
    """Puts back the training seeds of the copies (the module docstring): building TD3 with
    ``seed`` reseeds its env with ``seed`` itself (copy i: ``seed + i``, the seeds of
    ordinary topologies)."""
    env.seed(train_seeds(seed, env.num_envs)[0])


def attach_demonstrations(
    model: Any,
    scenario: Scenario,
    cfg: FullConfig,
    seed: int,
    run_dir: Path | None,
    pretrain: bool,
    progress: bool = False,
) -> None:
    """Labels the run's demonstrations (or reads them back from ``run_dir``), gives their
    mirrored observations and actions to the TD3+BC learner and, for a fresh run, fits the
    actor to them first (``cfg.bc_pretrain_steps``)."""
    from . import demonstrations as demo
    from .demo_td3 import pretrain_actor

    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    demos = demo.load_or_label(run_dir, scenario, seed, cfg.demonstrations, cfg.geometry, progress=progress)
    obs, actions = demo.observations(demo.mirrored(demos, scenario), scenario, cfg.geometry)
    model.set_demonstrations(obs, actions, cfg.bc_alpha, cfg.bc_weight, cfg.bc_weight_final)
    if pretrain and cfg.bc_pretrain_steps > 0:
        pretrain_actor(model, cfg.bc_pretrain_steps, cfg.batch_size)


def exploration_noise(cfg: FullConfig, seed: int, n_envs: int) -> Any:
    """One :class:`JumpNoise` per copy, each with its own seeded generator."""
    from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise

    from .noise import JumpNoise

    noises: list[ActionNoise] = [
        JumpNoise(3, cfg.exploration_noise, cfg.exploration_jump, seed=[seed, i]) for i in range(n_envs)
    ]
    vec = VectorizedActionNoise(noises[0], n_envs)
    vec.noises = noises  # SB3 deep-copies one noise per copy: give each its own generator
    return vec


class VecEpisodeRecorder(BaseCallback):
    """One row per finished episode of any copy in ``episodes.csv`` (flushed): the sum of
    the paper's rewards, its length and the outage at its last step."""

    def __init__(self, run_dir: Path | None, history: list[dict[str, Any]]):
        super().__init__()
        self.history = history
        self._path = None if run_dir is None else Path(run_dir) / "episodes.csv"
        self._sums: np.ndarray | None = None
        self._lens: np.ndarray | None = None

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._sums, self._lens = np.zeros(n), np.zeros(n, dtype=int)
        if self._path is not None and not self._path.exists():
            self._path.write_text("episode,timesteps,copy,steps,reward,final_outage\n")

    def _on_step(self) -> bool:
        assert self._sums is not None and self._lens is not None
        infos, dones = self.locals["infos"], self.locals["dones"]
        for i, info in enumerate(infos):
            self._sums[i] += float(info.get("paper_reward", 0.0))
            self._lens[i] += 1
            if dones[i]:
                row = {
                    "episode": len(self.history) + 1,
                    "timesteps": int(self.num_timesteps),
                    "copy": i,
                    "steps": int(self._lens[i]),
                    "reward": float(self._sums[i]),
                    "final_outage": float(info.get("outage", np.nan)),
                }
                self.history.append(row)
                self.logger.record("episode/reward_per_step", row["reward"] / max(1, row["steps"]))
                if self._path is not None:
                    with open(self._path, "a") as fh:
                        fh.write(",".join(str(row[k]) for k in row) + "\n")
                self._sums[i], self._lens[i] = 0.0, 0
        return True


class PilotSnapshots(BaseCallback):
    """Calls ``export(n)`` with the model as it stands after ``n`` env steps for every
    budget ``n`` of ``budgets``: the model :func:`train_full` with ``total_timesteps = n``
    returns.

    SB3 calls ``_on_step`` after each env step but before that step's gradient steps, so a
    snapshot taken there misses the last ``gradient_steps`` updates (up to 1e-3 in an actor
    weight with the defaults). The budget is noted there and exported when the next
    rollout starts or the training ends, both after the gradient steps."""

    def __init__(self, budgets: list[int], export: Callable[[int], None]):
        super().__init__()
        self.budgets = sorted(int(n) for n in budgets)
        self.export = export
        self._due: list[int] = []

    def _on_step(self) -> bool:
        while self.budgets and self.num_timesteps >= self.budgets[0]:
            self._due.append(self.budgets.pop(0))
        return True

    def _flush(self) -> None:
        while self._due:
            self.export(self._due.pop(0))

    def _on_rollout_start(self) -> None:
        self._flush()

    def _on_training_end(self) -> None:
        self._flush()


class _StepCheckpoint(BaseCallback):
    def __init__(self, every: int, save: Callable[[], None]):
        super().__init__()
        self.every, self.save = every, save
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = int(self.num_timesteps)

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.every:
            self.save()
            self._last = int(self.num_timesteps)
        return True


def train_full(
    scenario: Scenario,
    cfg: FullConfig,
    seed: int,
    run_dir: Path | None,
    resume: bool = False,
    progress: bool = True,
    cfg_changes: dict[str, Any] | None = None,
    trust_run_dir: bool = False,
) -> dict[str, Any]:
    """TD3 on the full variant for ``cfg.total_timesteps`` env steps, checkpointed every
    ``cfg.checkpoint_every`` steps (model, replay buffer, state and ``pilot.npz``);
    resumable with the saved config and ``cfg_changes`` (e.g. a larger
    ``total_timesteps``). A resumed run starts new episodes (the env state mid-episode is
    not saved), so it is not bit-identical to an uninterrupted one."""
    history: list[dict[str, Any]] = []
    spent = {"wall_s": 0.0, "cpu_s": 0.0}
    t0, c0 = time.perf_counter(), time.process_time()  # the labelling of demonstrations counts
    if resume:
        if run_dir is None:
            raise ValueError("resume needs a run directory")
        state = checkpoint.load_state(run_dir)
        if state is None or state["variant"] != "full":
            raise ValueError(f"resume: {run_dir} holds no 'full' run")
        scenario = checkpoint.scenario_of(run_dir, state)
        cfg = checkpoint.full_config_of(run_dir, state, cfg_changes)
        seed = state["seed"]
        history = state["episodes"]
        spent = state.get("spent", spent)
        env = make_vec_env(scenario, cfg, seed)
        model = checkpoint.load_model(
            run_dir,
            env,
            seed=seed,
            device=cfg.device,
            torch_threads=cfg.torch_threads,
            trust=trust_run_dir,
            state=state,
            build=lambda tb: make_model(env, scenario, cfg, seed, tensorboard_log=tb),
        )
        reseed_copies(env, seed)
        if cfg.demonstrations > 0:  # read back from the run directory, the actor already fitted
            attach_demonstrations(model, scenario, cfg, seed, run_dir, pretrain=False, progress=progress)
        checkpoint.rewrite_episode_log(run_dir, history, variant="full")
    else:
        tb = None if run_dir is None else str(Path(run_dir) / "tb")
        env, model = make_training(scenario, cfg, seed, tensorboard_log=tb, run_dir=run_dir, progress=progress)
    value = None
    if cfg.hover_value_topologies > 0:  # fitted once (data resumed), read back from the run directory
        from .value_fit import load_or_fit

        value = load_or_fit(run_dir, scenario, cfg, seed, progress=progress)

    def save() -> None:
        if run_dir is None:
            return
        used = {
            "wall_s": spent["wall_s"] + time.perf_counter() - t0,
            "cpu_s": spent["cpu_s"] + time.process_time() - c0,
        }
        checkpoint.save(
            run_dir,
            model,
            {
                "variant": "full",
                "seed": seed,
                "full_cfg": cfg.to_dict(),
                "scenario": scenario.to_dict(),
                "episodes": history,
                "spent": used,
            },
        )
        export_pilot(
            model,
            Path(run_dir) / PILOT_FILE,
            scenario,
            cfg.action,
            cfg.geometry,
            {"training": {"seed": seed, "timesteps": int(model.num_timesteps), "config": cfg.to_dict(), **used}},
            value=value,
        )

    todo = cfg.total_timesteps - int(model.num_timesteps)
    if todo > 0:
        if run_dir is not None:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
        callbacks = [
            VecEpisodeRecorder(run_dir, history),
            _StepCheckpoint(cfg.checkpoint_every, save),
            StepProgress(todo, desc="full", disable=not progress),
        ]
        try:
            model.learn(total_timesteps=todo, callback=callbacks, reset_num_timesteps=False, tb_log_name="td3_full")
        except KeyboardInterrupt:
            save()
            raise TrainingInterrupted(run_dir) from None
    save()
    wall = spent["wall_s"] + time.perf_counter() - t0
    cpu = spent["cpu_s"] + time.process_time() - c0
    per_step = [e["reward"] / max(1, e["steps"]) for e in history]
    if run_dir is not None and len(per_step) >= 1:
        plots.plot_rewards(
            per_step,
            Path(run_dir) / "rewards.png",
            window=min(40, max(1, len(per_step) // 4)),
            title="TD3, full variant: reward per step of each episode",
        )
    return {
        "timesteps": int(model.num_timesteps),
        "episodes": len(history),
        "mean_reward_per_step_last_20": float(np.mean(per_step[-20:])) if per_step else None,
        "mean_final_outage_last_20": float(np.mean([e["final_outage"] for e in history[-20:]])) if history else None,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "run_dir": None if run_dir is None else str(run_dir),
        "pilot": None if run_dir is None else str(Path(run_dir) / PILOT_FILE),
    }
