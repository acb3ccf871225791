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


ACTIONS = ("waypoint", "velocity", "acceleration")
"""Action modes of the full env (``thzcore.actuation``), the learner's choice first."""
ENCODERS = ("deepsets", "flat")
CRITICS = ("hover", "plain")
ACTOR_INPUTS = ("full", "topology")


@dataclasses.dataclass(frozen=True)
class FullConfig:
    """The full variant's own hyperparameters and budget (``thz train --variant full``).

    The paper's values (:class:`TD3Config`) belong to Algorithm 1 on one topology; a pilot
    that generalises over topologies is a different learning problem, and these defaults
    are the design measured in the README's ablation. Every field is a ``thz train``
    option (``--variant full --batch-size 64``) or a key of a TOML file (``[full]``).
    """

    action: str = param("waypoint", "Action mode of the env (thzcore.actuation).", choices=ACTIONS)
    encoder: str = param(
        "deepsets", "Observation encoder: permutation-invariant over the antenna slots, or flat.", choices=ENCODERS
    )
    phi: tuple[int, ...] = param((64, 64), "Hidden widths of the Deep Sets per-slot network.")
    actor_inputs: str = param(
        "full",
        "What the actor sees: the SBS positions only ('topology': the waypoint is a function of the network "
        "alone), or the whole observation ('full'). The critic always sees the whole observation.",
        choices=ACTOR_INPUTS,
    )
    critic: str = param(
        "hover", "Critic: SB3's plus the hover-value head (waypoint action only), or plain.", choices=CRITICS
    )
    pair: tuple[int, ...] = param((32, 32), "Hidden widths of the hover-value head's pair network.")
    link: tuple[int, ...] = param((64, 64), "Hidden widths of the hover-value head's link network.")
    shaping: bool = param(True, "Potential-based shaping on the commanded waypoint (waypoint action only).")
    net_arch: tuple[int, ...] = param((128, 128), "Hidden layers of the actor's and each critic's MLP.")
    learning_rate: float = param(3e-4, "Adam step size of actor and critics, (0, 1).")
    gamma: float = param(0.9, "Discount factor, [0, 1).")
    batch_size: int = param(128, "Mini-batch size, [1, 65536].")
    buffer_size: int = param(300_000, "Replay buffer capacity in transitions, [batch_size, 1e8].")
    tau: float = param(0.005, "Polyak averaging factor of the target networks, (0, 1].")
    policy_delay: int = param(2, "Critic updates per actor (and target) update, [1, 1000].")
    target_policy_noise: float = param(0.05, "Std of the target policy smoothing noise (action units), [0, 10].")
    target_noise_clip: float = param(0.1, "Clip of the target policy smoothing noise, [0, 10].")
    exploration_noise: float = param(0.1, "Std of the Gaussian exploration noise added to actions, [0, 10].")
    exploration_jump: float = param(
        0.1,
        "Probability per step and copy of a uniform jump anywhere in the box instead of the Gaussian noise "
        "(thzcore.train.noise), [0, 1].",
    )
    learning_starts: int = param(2000, "Uniformly random steps (all copies together) before learning, [0, 1e9].")
    n_envs: int = param(8, "Env copies stepped together (one batched core call per step), [1, 4096].")
    gradient_steps: int = param(2, "Gradient steps per step of all copies, [1, 1e6].")
    total_timesteps: int = param(60_000, "Training budget in env steps (all copies together), [1, 1e10].")
    train_t_min: float = param(
        20.0,
        "Shortest time between topology changes during training, s (the scenario's t_min is the deployment's; "
        "a shorter one shows the learner more topologies).",
    )
    train_t_max: float = param(35.0, "Longest time between topology changes during training, s.")
    outage_method: Method = param(
        "mc",
        "Outage estimator of the training reward: 'mc' (outage_samples draws, common random numbers; about 3x "
        "cheaper than the quadrature) or 'quadrature'.",
    )
    outage_samples: int = param(4096, "Monte Carlo draws per reward with outage_method 'mc', [1, 2^36].")
    geometry: Geometry = param("exact3d", "Geometry of the channel model, 'exact3d' or 'paper'.")
    checkpoint_every: int = param(10_000, "Env steps between checkpoints, [1, 1e10].")
    device: str = param("cpu", "torch device.")
    torch_threads: int = param(1, "torch CPU threads, [1, 256].")

    def __post_init__(self) -> None:
        for name in ("phi", "pair", "link", "net_arch"):
            arch = getattr(self, name)
            if isinstance(arch, (str, bytes)) or not hasattr(arch, "__iter__"):
                raise TypeError(f"{name} must be a sequence of layer widths, got {arch!r}")
            arch = tuple(arch)
            if not arch or any(isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65536 for w in arch):
                raise ValueError(f"{name} = {arch!r} is out of range: allowed 1+ integer widths in [1, 65536]")
            object.__setattr__(self, name, arch)
        _check_choice("action", self.action, ACTIONS)
        _check_choice("encoder", self.encoder, ENCODERS)
        _check_choice("critic", self.critic, CRITICS)
        _check_choice("actor_inputs", self.actor_inputs, ACTOR_INPUTS)
        if self.actor_inputs == "topology" and (self.encoder != "deepsets" or self.action != "waypoint"):
            raise ValueError(
                f"actor_inputs = 'topology' is out of range with encoder = {self.encoder!r}, action = "
                f"{self.action!r}: it needs the deepsets encoder and the waypoint action (use actor_inputs 'full')"
            )
        _check_choice("outage_method", self.outage_method, METHODS)
        _check_choice("geometry", self.geometry, ("exact3d", "paper"))
        if not isinstance(self.shaping, bool):
            raise TypeError(f"shaping must be a bool, got {self.shaping!r}")
        if self.action != "waypoint" and (self.critic == "hover" or self.shaping):
            raise ValueError(
                f"action = {self.action!r} is out of range with critic = {self.critic!r}, shaping = {self.shaping}: "
                "the hover critic and the waypoint shaping need action 'waypoint' (use critic 'plain', shaping false)"
            )
        _check_float("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True, high_open=True)
        _check_float("gamma", self.gamma, 0.0, 1.0, high_open=True)
        _check_float("tau", self.tau, 0.0, 1.0, low_open=True)
        for name in ("target_policy_noise", "target_noise_clip", "exploration_noise"):
            _check_float(name, getattr(self, name), 0.0, 10.0)
        _check_float("exploration_jump", self.exploration_jump, 0.0, 1.0)
        _check_float("train_t_min", self.train_t_min, 0.0, 1e6, low_open=True)
        _check_float("train_t_max", self.train_t_max, self.train_t_min, 1e6)
        _check_int("batch_size", self.batch_size, 1, 65536)
        _check_int("buffer_size", self.buffer_size, self.batch_size, 10**8)
        _check_int("policy_delay", self.policy_delay, 1, 1000)
        _check_int("learning_starts", self.learning_starts, 0, 10**9)
        _check_int("n_envs", self.n_envs, 1, 4096)
        _check_int("gradient_steps", self.gradient_steps, 1, 10**6)
        _check_int("total_timesteps", self.total_timesteps, 1, 10**10)
        _check_int("checkpoint_every", self.checkpoint_every, 1, 10**10)
        _check_int("outage_samples", self.outage_samples, 1, 2**36)
        _check_int("torch_threads", self.torch_threads, 1, 256)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> FullConfig:
        unknown = set(changes) - set(self.field_names())
        if unknown:
            raise ValueError(f"unknown FullConfig field(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for name in ("phi", "pair", "link", "net_arch"):
            d[name] = list(getattr(self, name))
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FullConfig:
        return cls().replace(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> FullConfig:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        if isinstance(data.get("full"), dict):
            data = data["full"]
        return cls.from_dict(data)


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is out of range: allowed one of {', '.join(map(repr, allowed))}")
