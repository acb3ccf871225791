"""A run directory: model, replay buffer and run state, written atomically so an
interrupted save never leaves a half-written checkpoint behind."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

MODEL = "checkpoint.zip"
BUFFER = "replay_buffer.pkl"
STATE = "state.json"


def _replace_atomically(tmp: Path, final: Path) -> None:
    os.replace(tmp, final)


def save(run_dir: Path, model: Any, state: dict[str, Any]) -> None:
    """Writes model, replay buffer and ``state`` (JSON-ready) into ``run_dir``."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    # SB3 appends ".zip" to a path without it: give it the final suffix on the temp file.
    tmp_model = run_dir / ("tmp-" + MODEL)
    model.save(tmp_model)
    tmp_buffer = run_dir / ("tmp-" + BUFFER)
    model.save_replay_buffer(tmp_buffer)
    tmp_state = run_dir / ("tmp-" + STATE)
    tmp_state.write_text(json.dumps({**state, "num_timesteps": int(model.num_timesteps)}, indent=1))
    _replace_atomically(tmp_model, run_dir / MODEL)
    _replace_atomically(tmp_buffer, run_dir / BUFFER)
    _replace_atomically(tmp_state, run_dir / STATE)


RUN_FILES = (MODEL, BUFFER, STATE, "episodes.csv", "result.json")


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` has a checkpoint or an episode log of an earlier run."""
    return any((Path(run_dir) / f).exists() for f in (STATE, "episodes.csv"))


def clear(run_dir: Path) -> None:
    """Removes an earlier run's files (not the directory's other contents)."""
    import shutil

    for f in RUN_FILES:
        (Path(run_dir) / f).unlink(missing_ok=True)
    shutil.rmtree(Path(run_dir) / "tb", ignore_errors=True)


def load_state(run_dir: Path) -> dict[str, Any] | None:
    path = Path(run_dir) / STATE
    if not path.exists():
        return None
    state: dict[str, Any] = json.loads(path.read_text())
    return state


def load_model(run_dir: Path, env: Any, device: str = "cpu", torch_threads: int = 1) -> Any:
    """The TD3 model of a run directory, attached to ``env``, with its replay buffer."""
    import torch
    from stable_baselines3 import TD3

    torch.set_num_threads(torch_threads)
    run_dir = Path(run_dir)
    if not (run_dir / MODEL).exists():
        raise ValueError(f"resume: no checkpoint in {run_dir} (expected {MODEL})")
    model = TD3.load(run_dir / MODEL, env=env, device=device)
    if (run_dir / BUFFER).exists():
        model.load_replay_buffer(run_dir / BUFFER)
    return model
