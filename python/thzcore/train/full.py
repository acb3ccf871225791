"""Training the generalising policy on the ``full`` variant (topologies change
during the episode; the observation carries the SBSs and their outages)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from .. import plots
from ..envs import UavThzEnv
from ..scenario import Scenario
from . import checkpoint
from .algorithm1 import TrainingInterrupted, make_td3
from .callbacks import EpisodeRecorder, StepProgress
from .config import TD3Config
from .reward import ShiftedReward


class _StepCheckpoint(BaseCallback):
    def __init__(self, every: int, save: Callable[[], None]) -> None:
        super().__init__()
        self.every, self.save = every, save

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.save()
        return True


def make_full_env(scenario: Scenario, cfg: TD3Config) -> UavThzEnv:
    return UavThzEnv(
        scenario=scenario, outage_samples=cfg.outage_samples, geometry=cfg.geometry, outage_method=cfg.outage_method
    )


def train_full(
    scenario: Scenario,
    cfg: TD3Config,
    seed: int,
    run_dir: Path | None,
    resume: bool = False,
    progress: bool = True,
    cfg_changes: dict[str, Any] | None = None,
    trust_run_dir: bool = False,
) -> dict[str, Any]:
    """TD3 on the full variant for ``cfg.total_timesteps`` steps, checkpointed every
    ``cfg.checkpoint_every * cfg.episode_steps`` steps; resumable (the saved config
    with ``cfg_changes`` applied, e.g. a larger ``total_timesteps``)."""
    history: list[dict[str, Any]] = []
    if resume:
        if run_dir is None:
            raise ValueError("resume: give the run directory (--out)")
        state = checkpoint.load_state(run_dir)
        if state is None or state["variant"] != "full":
            raise ValueError(f"resume: {run_dir} holds no 'full' run")
        scenario = checkpoint.scenario_of(run_dir, state)
        cfg = checkpoint.config_of(run_dir, state, cfg_changes)
        seed = state["seed"]
        history = state["episodes"]
        env = ShiftedReward(make_full_env(scenario, cfg), math.log(scenario.p_out_th))
        model = checkpoint.load_model(
            run_dir,
            env,
            cfg=cfg,
            seed=seed,
            device=cfg.device,
            torch_threads=cfg.torch_threads,
            trust=trust_run_dir,
            state=state,
        )
        checkpoint.rewrite_episode_log(run_dir, history)
    else:
        env = ShiftedReward(make_full_env(scenario, cfg), math.log(scenario.p_out_th))
        env.reset(seed=seed)
        tb = None if run_dir is None else str(Path(run_dir) / "tb")
        model = make_td3(env, cfg, seed, tensorboard_log=tb)

    def save() -> None:
        if run_dir is not None:
            checkpoint.save(
                run_dir,
                model,
                {
                    "variant": "full",
                    "seed": seed,
                    "cfg": cfg.to_dict(),
                    "scenario": scenario.to_dict(),
                    "episodes": history,
                },
            )

    todo = cfg.total_timesteps - int(model.num_timesteps)
    if todo > 0:
        callbacks = [
            EpisodeRecorder(run_dir, history),
            _StepCheckpoint(cfg.checkpoint_every * cfg.episode_steps, save),
            StepProgress(todo, desc="full", disable=not progress),
        ]
        if run_dir is not None:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
        try:
            model.learn(total_timesteps=todo, callback=callbacks, reset_num_timesteps=False, tb_log_name="td3_full")
        except KeyboardInterrupt:
            save()
            raise TrainingInterrupted(run_dir) from None
        save()
    rewards = [e["reward"] for e in history]
    if run_dir is not None and len(rewards) >= 1:
        plots.plot_rewards(
            rewards,
            Path(run_dir) / "rewards.png",
            window=min(40, max(1, len(rewards) // 4)),
            title="TD3, full variant: episode reward",
        )
    return {
        "timesteps": int(model.num_timesteps),
        "episodes": len(history),
        "mean_reward_last_10": float(np.mean(rewards[-10:])) if rewards else None,
        "mean_final_outage_last_10": float(np.mean([e["final_outage"] for e in history[-10:]])) if history else None,
        "run_dir": None if run_dir is None else str(run_dir),
    }
