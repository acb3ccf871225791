"""Every knob of a training run in one dataclass (docs/model.md#learning defaults)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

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
class TD3Config:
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
