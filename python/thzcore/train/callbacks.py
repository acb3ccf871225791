"""stable-baselines3 callbacks: per-episode records, TensorBoard scalars,
checkpoints every N episodes, and a progress bar."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class EpisodeLog(Protocol):
    """What the progress bar reads: the number of episodes and the last one."""

    def __len__(self) -> int: ...
    def __getitem__(self, k: int, /) -> dict[str, Any]: ...


class EpisodeRecorder(BaseCallback):
    """Sums the rewards of every finished episode (single env) and appends one row
    per episode to ``episodes.csv`` (flushed, so a crash loses nothing).

    Columns: episode, timesteps, reward (sum over the episode), final_outage (the
    network outage at the last step), final x, y, z.
    """

    overlap_safe = True
    """Acts only when an episode ends and never stops the training (thzcore.train.lean_collect)."""

    def __init__(self, run_dir: Path | None, history: list[dict[str, Any]], verbose: int = 0) -> None:
        super().__init__(verbose)
        self.history = history
        self._current = 0.0
        self._path = None if run_dir is None else Path(run_dir) / "episodes.csv"

    def _on_training_start(self) -> None:
        if self._path is not None and not self._path.exists():
            with open(self._path, "w", newline="") as fh:
                csv.writer(fh).writerow(["episode", "timesteps", "reward", "final_outage", "x", "y", "z"])

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        # The learner may see a transformed reward; record the paper's.
        self._current += float(info.get("paper_reward", self.locals["rewards"][0]))
        if self.locals["dones"][0]:
            pos = np.asarray(info.get("position", [np.nan] * 3), dtype=float)
            row = {
                "episode": len(self.history) + 1,
                "timesteps": int(self.num_timesteps),
                "reward": self._current,
                "final_outage": float(info.get("outage", np.nan)),
                "position": pos.tolist(),
            }
            self.history.append(row)
            self.logger.record("episode/reward", row["reward"])
            self.logger.record("episode/final_outage", row["final_outage"])
            if self._path is not None:
                with open(self._path, "a", newline="") as fh:
                    csv.writer(fh).writerow(
                        [row["episode"], row["timesteps"], row["reward"], row["final_outage"], *pos.tolist()]
                    )
            self._current = 0.0
        return True


class EpisodeCheckpoint(BaseCallback):
    """Calls ``save()`` every ``every`` finished episodes (and never loses the last one:
    the trainer saves again at the end and on Ctrl-C)."""

    overlap_safe = True
    """Acts only when an episode ends and never stops the training (thzcore.train.lean_collect)."""

    def __init__(self, every: int, history: list[dict[str, Any]], save: Callable[[], None]) -> None:
        super().__init__()
        self.every = every
        self.history = history
        self.save = save
        self._saved_at = len(history)

    def _on_step(self) -> bool:
        done = len(self.history)
        if done - self._saved_at >= self.every:
            self.save()
            self._saved_at = done
        return True


class EpisodeProgress(BaseCallback):
    """A tqdm bar over episodes showing the last episode reward and outage."""

    overlap_safe = True
    """Acts only when an episode ends and never stops the training (thzcore.train.lean_collect)."""

    def __init__(self, total: int, history: EpisodeLog, desc: str = "train", disable: bool = False) -> None:
        super().__init__()
        self.total = total
        self.history = history
        self.desc = desc
        self.disable = disable
        self._bar: Any = None
        self._seen = len(history)

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(
            total=self.total, initial=min(self._seen, self.total), desc=self.desc, unit="ep", disable=self.disable
        )

    def _on_step(self) -> bool:
        if self._bar is not None and len(self.history) > self._seen:
            self._bar.update(len(self.history) - self._seen)
            self._seen = len(self.history)
            last = self.history[-1]
            self._bar.set_postfix(reward=f"{last['reward']:.2f}", outage=f"{last['final_outage']:.3g}")
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class StepProgress(BaseCallback):
    """A tqdm bar over timesteps (the full variant, whose episodes vary in length)."""

    def __init__(self, total: int, desc: str = "train", disable: bool = False) -> None:
        super().__init__()
        self.total = total
        self.desc = desc
        self.disable = disable
        self._bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(total=self.total, desc=self.desc, unit="step", disable=self.disable)

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(1)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
