"""TD3 training (stable-baselines3) for the UAV trajectory: Algorithm 1 on the
paper variant, the generalising full variant, and the dynamic-network flight.
Needs the ``train`` extra.

Names are imported on first use, so ``thz outage`` (whose parser knows the
training commands) never pays for importing torch.
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "TD3Config": ".config",
    "Flight": "..tracker",
    "fly_path": "..tracker",
    "Greedy": ".algorithm1",
    "PaperTrainer": ".algorithm1",
    "TrainingInterrupted": ".interrupt",
    "greedy_trajectory": ".algorithm1",
    "make_td3": ".algorithm1",
    "run_paper": ".paper_run",
    "train_full": ".full",
    "fly_dynamic": ".dynamic",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
