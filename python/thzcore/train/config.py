"""Every knob of a training run in one dataclass (SPEC section 8 defaults)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._fields import param
from ..channel import Geometry
from ..outage import METHODS, Method

HOVER_RULES = ("best", "last")
"""Where the UAV stops on the greedy trajectory (``TD3Config.hover``)."""


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters (the paper's values) and the training budget.

    Every field can be overridden from the command line (``--learning-rate 3e-4``)
    or a TOML file (a top-level table or ``[td3]``).
    """

    net_arch: tuple[int, ...] = param((256, 128), "Hidden layers of the actor and of each twin critic.")
    learning_rate: float = param(1e-4, "Adam step size of actor and critics, (0, 1).")
    gamma: float = param(0.9, "Discount factor, [0, 1).")
    batch_size: int = param(32, "Mini-batch size, [1, 65536].")
    buffer_size: int = param(1000, "Replay buffer capacity in transitions, [batch_size, 1e8].")
    tau: float = param(0.01, "Polyak averaging factor of the target networks, (0, 1].")
    policy_delay: int = param(2, "Critic updates per actor (and target) update, [1, 1000].")
    target_policy_noise: float = param(0.2, "Std of the target policy smoothing noise (action units), [0, 10].")
    target_noise_clip: float = param(0.5, "Clip of the target policy smoothing noise, [0, 10].")
    exploration_noise: float = param(
        0.1, "Std of the Gaussian exploration noise added to actions, [0, 10] (SB3 default: none)."
    )
    learning_starts: int = param(
        100, "Uniformly random steps before learning starts (SB3's default; the paper is silent), [0, 1e9]."
    )
    episodes: int = param(150, "Episodes of Algorithm 1 per topology (paper variant), [1, 1e7].")
    episode_steps: int = param(10, "Steps per episode (paper variant), [1, 1e6].")
    total_timesteps: int = param(60_000, "Training budget of the generalising ``full`` variant, [1, 1e10].")
    checkpoint_every: int = param(
        25, "Episodes between checkpoints (paper variant; the full variant uses x episode_steps x 10 steps), [1, 1e7]."
    )
    outage_samples: int = param(4096, "Monte Carlo draws per reward, [1, 2^36].")
    outage_method: Method = param(
        "quadrature",
        "Outage estimator of the reward (one of thzcore.outage.METHODS): the deterministic quadrature by "
        "default, 'mc' for Monte Carlo with ``outage_samples`` draws.",
    )
    geometry: Geometry = param("exact3d", "Geometry of the channel model, 'exact3d' or 'paper'.")
    hover: str = param(
        "best",
        "Where the UAV stops on the greedy trajectory: 'best' (the waypoint whose reward was highest; the "
        "trained policy often passes the optimum and drifts on) or 'last' (the paper's literal end point "
        "after episode_steps steps).",
        choices=HOVER_RULES,
    )
    device: str = param("cpu", "torch device.")
    torch_threads: int = param(
        1,
        "torch CPU threads, [1, 256]: one is fastest for these small networks, and it leaves the other "
        "cores to the Rust outage core.",
    )

    def __post_init__(self) -> None:
        given: Any = self.net_arch  # from TOML or a caller: any sequence, checked here
        if isinstance(given, (str, bytes)) or not hasattr(given, "__iter__"):
            raise TypeError(f"net_arch must be a sequence of layer widths, got {given!r}")
        arch = tuple(given)
        if not arch or any(isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65536 for w in arch):
            raise ValueError(f"net_arch = {arch!r} is out of range: allowed 1+ integer widths in [1, 65536]")
        object.__setattr__(self, "net_arch", arch)
        _check_float("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True, high_open=True)
        _check_float("gamma", self.gamma, 0.0, 1.0, high_open=True)
        _check_float("tau", self.tau, 0.0, 1.0, low_open=True)
        for name in ("target_policy_noise", "target_noise_clip", "exploration_noise"):
            _check_float(name, getattr(self, name), 0.0, 10.0)
        _check_int("batch_size", self.batch_size, 1, 65536)
        _check_int("buffer_size", self.buffer_size, self.batch_size, 10**8)
        _check_int("policy_delay", self.policy_delay, 1, 1000)
        _check_int("learning_starts", self.learning_starts, 0, 10**9)
        _check_int("episodes", self.episodes, 1, 10**7)
        _check_int("episode_steps", self.episode_steps, 1, 10**6)
        _check_int("total_timesteps", self.total_timesteps, 1, 10**10)
        _check_int("checkpoint_every", self.checkpoint_every, 1, 10**7)
        _check_int("outage_samples", self.outage_samples, 1, 2**36)
        _check_int("torch_threads", self.torch_threads, 1, 256)
        if self.outage_method not in METHODS:
            raise ValueError(f"outage_method = {self.outage_method!r} is out of range: allowed one of {METHODS}")
        if self.hover not in HOVER_RULES:
            raise ValueError(f"hover = {self.hover!r} is out of range: allowed one of {HOVER_RULES}")
        if self.geometry not in ("exact3d", "paper"):
            raise ValueError(f"geometry = {self.geometry!r} is out of range: allowed 'exact3d' or 'paper'")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> TD3Config:
        unknown = set(changes) - set(self.field_names())
        if unknown:
            raise ValueError(f"unknown TD3Config field(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TD3Config:
        return cls().replace(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> TD3Config:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        if isinstance(data.get("td3"), dict):
            data = data["td3"]
        return cls.from_dict(data)


def _check_float(
    name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False
) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    ok = (
        math.isfinite(value)
        and (value > low if low_open else value >= low)
        and (value < high if high_open else value <= high)
    )
    if not ok:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(f"{name} = {value!r} is out of range: allowed {lo}{low}, {high}{hi}")


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{name} = {value} is out of range: allowed [{low}, {high}]")
