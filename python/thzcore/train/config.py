"""Every knob of a training run in one dataclass (docs/model.md#learning defaults)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Self

from .. import _core
from .._checks import check_choice
from .._fields import Range, check_fields, param
from .._files import read_toml
from ..channel import DEFAULT_GEOMETRY, GEOMETRIES, Geometry
from ..outage import METHODS, REWARD_METHOD, REWARD_SAMPLES, Method

_DEVICE = re.compile(r"cpu|auto|mps|cuda(:\d+)?")
"""The torch devices a run can ask for (availability is checked when the model is built)."""

HOVER_RULES = ("best", "last")
"""Where the UAV stops on the greedy trajectory (``TD3Config.hover``)."""


def _count(low: float, high: float) -> Range:
    return Range(low, high, integer=True)


@dataclasses.dataclass(frozen=True)
class _Fields:
    """What both configs do with their fields: list them, replace some by name (an
    unknown name is an error, not a silent new attribute)."""

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> Self:
        unknown = set(changes) - set(self.field_names())
        if unknown:
            raise ValueError(f"unknown {type(self).__name__} field(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class TD3Config(_Fields):
    """TD3 hyperparameters (the paper's values) and the training budget.

    Every field can be overridden from the command line (``--learning-rate 3e-4``)
    or a TOML file (a top-level table or ``[td3]``).
    """

    net_arch: tuple[int, ...] = param((256, 128), "Hidden layers of the actor and of each twin critic (widths 1-65536)")
    learning_rate: float = param(1e-4, "Adam step size of actor and critics", allowed=Range(0, 1, True, True))
    gamma: float = param(0.9, "Discount factor", allowed=Range(0, 1, high_open=True))
    batch_size: int = param(32, "Mini-batch size", allowed=_count(1, 65536))
    buffer_size: int = param(1000, "Replay buffer capacity in transitions, at least batch_size", allowed=_count(1, 1e8))
    tau: float = param(0.01, "Polyak averaging factor of the target networks", allowed=Range(0, 1, low_open=True))
    policy_delay: int = param(2, "Critic updates per actor (and target) update", allowed=_count(1, 1000))
    target_policy_noise: float = param(
        0.2, "Std of the target policy smoothing noise (action units)", allowed=Range(0, 10)
    )
    target_noise_clip: float = param(0.5, "Clip of the target policy smoothing noise", allowed=Range(0, 10))
    exploration_noise: float = param(
        0.1, "Std of the Gaussian exploration noise added to actions (SB3 default: none)", allowed=Range(0, 10)
    )
    learning_starts: int = param(
        100,
        "Uniformly random steps before learning starts (SB3's default; the paper is silent)",
        allowed=_count(0, 1e9),
    )
    episodes: int = param(150, "Episodes of Algorithm 1 per topology (paper variant)", allowed=_count(1, 1e7))
    episode_steps: int = param(10, "Steps per episode (paper variant)", allowed=_count(1, 1e6))
    total_timesteps: int = param(
        60_000, "Training budget of the generalising ``full`` variant", allowed=_count(1, 1e10)
    )
    checkpoint_every: int = param(
        25,
        "Episodes between checkpoints (paper variant; the full variant uses x episode_steps x 10 steps)",
        allowed=_count(1, 1e7),
    )
    outage_samples: int = param(REWARD_SAMPLES, "Monte Carlo draws per reward", allowed=_count(1, _core.MAX_SAMPLES))
    outage_method: Method = param(
        REWARD_METHOD,
        "Outage estimator of the reward: the deterministic quadrature by default, 'mc' for Monte Carlo "
        "with ``outage_samples`` draws",
        choices=METHODS,
    )
    geometry: Geometry = param(DEFAULT_GEOMETRY, "Geometry of the channel model", choices=GEOMETRIES)
    hover: str = param(
        "best",
        "Where the UAV stops on the greedy trajectory: 'best' (the waypoint whose reward was highest; the "
        "trained policy often passes the optimum and drifts on) or 'last' (the paper's literal end point "
        "after episode_steps steps)",
        choices=HOVER_RULES,
    )
    device: str = param("cpu", "torch device")
    torch_threads: int = param(
        1,
        "torch CPU threads: one is fastest for these small networks, and it leaves the other cores to the "
        "Rust outage core",
        allowed=_count(1, 256),
    )

    def __post_init__(self) -> None:
        given: Any = self.net_arch  # from TOML or a caller: any sequence, checked here
        if isinstance(given, (str, bytes)) or not hasattr(given, "__iter__"):
            raise TypeError(f"net_arch must be a sequence of layer widths, got {given!r}")
        arch = tuple(given)
        if not arch or any(isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65536 for w in arch):
            raise ValueError(f"net_arch = {arch!r} is out of range: allowed 1+ integer widths in [1, 65536]")
        object.__setattr__(self, "net_arch", arch)
        check_fields(self)
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"buffer_size = {self.buffer_size} is out of range: allowed [batch_size = {self.batch_size}, 1e8]"
            )
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if choices is not None:
                check_choice(f.name, getattr(self, f.name), choices)
        if not isinstance(self.device, str) or not _DEVICE.fullmatch(self.device):
            raise ValueError(
                f"device = {self.device!r} is out of range: allowed 'cpu', 'auto', 'cuda', 'cuda:N' or 'mps'"
            )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TD3Config:
        return cls().replace(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> TD3Config:
        """Reads fields from a TOML file (top level or a ``[td3]`` table; UTF-8, a BOM allowed).
        Every error names the file; a ``[scenario]`` table is refused (it belongs in ``--scenario``)."""
        data = read_toml(path)
        if isinstance(data.get("scenario"), dict):
            raise ValueError(
                f"{path}: a [scenario] table belongs in a --scenario file; --config takes TD3Config fields "
                "(top level or [td3])"
            )
        if isinstance(data.get("td3"), dict):
            data = data["td3"]
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        except TypeError as exc:
            raise TypeError(f"{path}: {exc}") from None


ACTIONS = ("waypoint", "velocity", "acceleration")
"""Action modes of the full env (``thzcore.actuation``), the learner's choice first."""
ENCODERS = ("deepsets", "flat")
CRITICS = ("hover", "plain")
ACTOR_INPUTS = ("full", "topology")
_WIDTHS = ("phi", "pair", "link", "net_arch", "value_pair", "value_link")


@dataclasses.dataclass(frozen=True)
class FullConfig(_Fields):
    """The full variant's own hyperparameters and budget (``thz train --variant full``).

    The paper's values (:class:`TD3Config`) belong to Algorithm 1 on one topology; a pilot
    that generalises over topologies is a different learning problem, and these defaults
    are the design measured in the README's ablation. Every field is a ``thz train``
    option (``--variant full --batch-size 64``) or a key of a TOML file (``[full]``).
    """

    action: str = param("waypoint", "Action mode of the env (thzcore.actuation)", choices=ACTIONS)
    encoder: str = param(
        "deepsets", "Observation encoder: permutation-invariant over the antenna slots, or flat", choices=ENCODERS
    )
    phi: tuple[int, ...] = param((64, 64), "Hidden widths of the Deep Sets per-slot network")
    actor_inputs: str = param(
        "topology",
        "What the actor sees: the whole observation ('full'), or the SBS positions only ('topology': its "
        "waypoint is a function of the network alone). The critic always sees the whole observation",
        choices=ACTOR_INPUTS,
    )
    critic: str = param(
        "hover", "Critic: SB3's plus the hover-value head (waypoint action only), or plain", choices=CRITICS
    )
    pair: tuple[int, ...] = param((32, 32), "Hidden widths of the hover-value head's pair network")
    link: tuple[int, ...] = param((64, 64), "Hidden widths of the hover-value head's link network")
    shaping: bool = param(True, "Potential-based shaping on the commanded waypoint (waypoint action only)")
    net_arch: tuple[int, ...] = param((128, 128), "Hidden layers of the actor's and each critic's MLP")
    learning_rate: float = param(3e-4, "Adam step size of actor and critics", allowed=Range(0, 1, True, True))
    gamma: float = param(0.9, "Discount factor", allowed=Range(0, 1, high_open=True))
    batch_size: int = param(128, "Mini-batch size", allowed=_count(1, 65536))
    buffer_size: int = param(
        300_000, "Replay buffer capacity in transitions, at least batch_size", allowed=_count(1, 1e8)
    )
    tau: float = param(0.005, "Polyak averaging factor of the target networks", allowed=Range(0, 1, low_open=True))
    policy_delay: int = param(2, "Critic updates per actor (and target) update", allowed=_count(1, 1000))
    target_policy_noise: float = param(
        0.05, "Std of the target policy smoothing noise (action units)", allowed=Range(0, 10)
    )
    target_noise_clip: float = param(0.1, "Clip of the target policy smoothing noise", allowed=Range(0, 10))
    exploration_noise: float = param(
        0.1, "Std of the Gaussian exploration noise added to actions", allowed=Range(0, 10)
    )
    exploration_jump: float = param(
        0.1,
        "Probability per step and copy of a uniform jump anywhere in the box instead of the Gaussian noise "
        "(thzcore.train.noise)",
        allowed=Range(0, 1),
    )
    learning_starts: int = param(
        2000, "Uniformly random steps (all copies together) before learning", allowed=_count(0, 1e9)
    )
    n_envs: int = param(8, "Env copies stepped together (one batched core call per step)", allowed=_count(1, 4096))
    gradient_steps: int = param(2, "Gradient steps per step of all copies", allowed=_count(1, 1e6))
    total_timesteps: int = param(25_000, "Training budget in env steps (all copies together)", allowed=_count(1, 1e10))
    train_t_min: float = param(
        20.0,
        "Shortest time between topology changes during training, s (the scenario's t_min is the "
        "deployment's; a shorter one shows the learner more topologies)",
        allowed=Range(0, 1e6, low_open=True),
    )
    train_t_max: float = param(
        35.0, "Longest time between topology changes during training, s", allowed=Range(0, 1e6, low_open=True)
    )
    outage_method: Method = param(
        "mc",
        "Outage estimator of the training reward: 'mc' (outage_samples draws, common random numbers; about 3x "
        "cheaper than the quadrature) or 'quadrature'",
        choices=METHODS,
    )
    outage_samples: int = param(
        REWARD_SAMPLES, "Monte Carlo draws per reward with outage_method 'mc'", allowed=_count(1, _core.MAX_SAMPLES)
    )
    geometry: Geometry = param(DEFAULT_GEOMETRY, "Geometry of the channel model", choices=GEOMETRIES)
    demonstrations: int = param(
        1000,
        "Training topologies labelled with the oracle's hover point (thzcore.train.demonstrations) for the "
        "behaviour-cloning term of TD3+BC (thzcore.train.demo_td3); 0: plain TD3",
        allowed=_count(0, 1e6),
    )
    bc_alpha: float = param(
        2.5, "TD3+BC's alpha: weight of the Q term, normalised by mean |Q|, in the actor loss", allowed=Range(0, 1e6)
    )
    bc_weight: float = param(
        10.0, "Weight of the behaviour-cloning term in the actor loss at the first step", allowed=Range(0, 1e6)
    )
    bc_weight_final: float = param(
        10.0, "Weight of the behaviour-cloning term at the end of the budget (linear in between)", allowed=Range(0, 1e6)
    )
    bc_pretrain_steps: int = param(
        5000,
        "Gradient steps of the actor on the demonstrations alone before the first env step",
        allowed=_count(0, 1e7),
    )
    hover_value_topologies: int = param(
        1000,
        "Training topologies of the learned hover value (thzcore.hover_value, thzcore.train.hover_data): the "
        "pilot's waypoint is the best of its candidates under the value, the actor's among them; 0: the actor's "
        "waypoint (waypoint action only)",
        allowed=_count(0, 1e6),
    )
    value_spread: int = param(
        64,
        "Hover-value points per topology in each of the box, above the SBSs and around their centroid",
        allowed=_count(1, 1e5),
    )
    value_focus: int = param(
        96, "Hover-value points per topology around the best point of the first round", allowed=_count(0, 1e5)
    )
    value_steps: int = param(15_000, "Adam steps of the hover value's fit", allowed=_count(1, 1e8))
    value_pair: tuple[int, ...] = param((16, 16), "Hidden widths of the hover value's pair network")
    value_link: tuple[int, ...] = param((32, 32), "Hidden widths of the hover value's link network")
    checkpoint_every: int = param(10_000, "Env steps between checkpoints", allowed=_count(1, 1e10))
    device: str = param("cpu", "torch device")
    torch_threads: int = param(1, "torch CPU threads", allowed=_count(1, 256))

    def __post_init__(self) -> None:
        for name in _WIDTHS:
            given: Any = getattr(self, name)  # from TOML or a caller: any sequence, checked here
            if isinstance(given, (str, bytes)) or not hasattr(given, "__iter__"):
                raise TypeError(f"{name} must be a sequence of layer widths, got {given!r}")
            arch = tuple(given)
            if not arch or any(isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65536 for w in arch):
                raise ValueError(f"{name} = {arch!r} is out of range: allowed 1+ integer widths in [1, 65536]")
            object.__setattr__(self, name, arch)
        if not isinstance(self.shaping, bool):
            raise TypeError(f"shaping must be a bool, got {self.shaping!r}")
        check_fields(self)
        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if choices is not None:
                check_choice(f.name, getattr(self, f.name), choices)
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"buffer_size = {self.buffer_size} is out of range: allowed [batch_size = {self.batch_size}, 1e8]"
            )
        if self.train_t_max < self.train_t_min:
            raise ValueError(
                f"train_t_max = {self.train_t_max} is out of range: allowed [train_t_min = {self.train_t_min}, 1e6]"
            )
        if self.action != "waypoint" and (self.critic == "hover" or self.shaping):
            raise ValueError(
                f"action = {self.action!r} is out of range with critic = {self.critic!r}, shaping = {self.shaping}: "
                "the hover critic and the waypoint shaping need action 'waypoint' (use critic 'plain', shaping false)"
            )
        if self.demonstrations > 0 and self.action != "waypoint":
            raise ValueError(
                f"demonstrations = {self.demonstrations} is out of range with action = {self.action!r}: the "
                "demonstrations label waypoints (use action 'waypoint', or demonstrations 0)"
            )
        if self.hover_value_topologies > 0 and self.action != "waypoint":
            raise ValueError(
                f"hover_value_topologies = {self.hover_value_topologies} is out of range with action = "
                f"{self.action!r}: the hover value scores waypoints (use action 'waypoint', or "
                "hover_value_topologies 0)"
            )
        if self.actor_inputs == "topology" and (self.encoder != "deepsets" or self.action != "waypoint"):
            raise ValueError(
                f"actor_inputs = 'topology' is out of range with encoder = {self.encoder!r}, action = "
                f"{self.action!r}: it needs the deepsets encoder and the waypoint action (use actor_inputs 'full')"
            )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for name in _WIDTHS:
            d[name] = list(getattr(self, name))
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FullConfig:
        return cls().replace(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> FullConfig:
        """Reads fields from a TOML file (top level or a ``[full]`` table; UTF-8, a BOM allowed).
        Every error names the file."""
        data = read_toml(path)
        if isinstance(data.get("full"), dict):
            data = data["full"]
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        except TypeError as exc:
            raise TypeError(f"{path}: {exc}") from None
