"""The parameter set of the model (docs/model.md#defaults), validated by the Rust core."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from . import _core
from ._fields import param

_DEFAULTS = _core.SCENARIO_DEFAULTS
"""The core's default scenario: the one source of every default below."""

PerAntennaInt = int | Sequence[int]
PerAntennaFloat = float | Sequence[float]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Every physical and mission parameter, SI units unless the name says otherwise.

    Per-antenna fields (``n_uav``, ``n_sbs``, ``pt_w``) take one value for all
    ``m_u`` antennas or a sequence with one entry per antenna; SBS ``i`` of a
    topology is served by antenna ``i`` unless an explicit assignment is given.
    Construction validates every field in the core: a bad value raises
    ``ValueError`` naming the field and its allowed range.
    """

    n_uav: PerAntennaInt = param(
        _DEFAULTS["n_uav"], "Elements per side of each UAV array N_u, [1, 512].", per_antenna=True
    )
    n_sbs: PerAntennaInt = param(
        _DEFAULTS["n_sbs"], "Elements per side of each SBS array N_s, [1, 512].", per_antenna=True
    )
    pt_w: PerAntennaFloat = param(_DEFAULTS["pt_w"], "Transmit power per UAV antenna, W, (0, 1000].", per_antenna=True)
    fc_hz: float = param(_DEFAULTS["fc_hz"], "Carrier frequency, Hz, [1e8, 1e13].")
    sigma_theta_deg: float = param(
        _DEFAULTS["sigma_theta_deg"], "Std. dev. of each UAV orientation fluctuation angle, degrees, [0, 45]."
    )
    k_abs: float = param(_DEFAULTS["k_abs"], "Molecular absorption (power) coefficient K, 1/m, [0, 10].")
    bandwidth_hz: float = param(_DEFAULTS["bandwidth_hz"], "Receiver bandwidth, Hz, (0, 1e13].")
    noise_figure_db: float = param(_DEFAULTS["noise_figure_db"], "Receiver noise figure, dB, [0, 50].")
    temperature_k: float = param(_DEFAULTS["temperature_k"], "Noise temperature, K, (0, 1e4].")
    gamma_th_db: float = param(_DEFAULTS["gamma_th_db"], "SINR threshold for outage, dB, [-50, 80].")
    los_a: float = param(_DEFAULTS["los_a"], "Al-Hourani LoS constant a (urban), (0, 100].")
    los_b: float = param(_DEFAULTS["los_b"], "Al-Hourani LoS constant b (urban), (0, 10].")
    nlos_loss_db: float | None = param(
        _DEFAULTS["nlos_loss_db"],
        "Excess NLoS loss, dB, [0, 200]; None means an NLoS link is blocked.",
        none_text="blocked",
    )
    p_out_th: float = param(_DEFAULTS["p_out_th"], "QoS bound: every link needs P_out,i < p_out_th, (0, 1).")
    area_m: float = param(_DEFAULTS["area_m"], "Side W of the square service area [0, W]^2, m, (0, 1e5].")
    h_min: float = param(_DEFAULTS["h_min"], "Lowest allowed UAV altitude, m, (0, 1e4].")
    h_max: float = param(_DEFAULTS["h_max"], "Highest allowed UAV altitude, m, (h_min, 1e4].")
    v_max: float = param(_DEFAULTS["v_max"], "UAV speed limit, m/s, (0, 1000].")
    a_max: float = param(_DEFAULTS["a_max"], "UAV acceleration limit, m/s^2, (0, 1000].")
    dt: float = param(_DEFAULTS["dt"], "Control step, s, (0, 100].")
    m_u: int = param(_DEFAULTS["m_u"], "Antennas on the UAV = most SBSs served at once, [1, 64].")
    m_s_min: int = param(_DEFAULTS["m_s_min"], "Fewest active SBSs, [1, m_u].")
    m_d_max: int = param(_DEFAULTS["m_d_max"], "Most SBSs that disconnect at one topology change, [0, m_u].")
    t_min: float = param(_DEFAULTS["t_min"], "Shortest time between topology changes, s, (0, 1e6].")
    t_max: float = param(_DEFAULTS["t_max"], "Longest time between topology changes, s, [t_min, 1e6].")

    _core_handle: _core.CoreScenario = dataclasses.field(init=False, repr=False, compare=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        handle = _core.CoreScenario(**self._core_kwargs())
        object.__setattr__(self, "_core_handle", handle)

    # -- conversion -----------------------------------------------------------------

    def _per_antenna(self, name: str, cast: type[int] | type[float]) -> list[int] | list[float]:
        value = getattr(self, name)
        if isinstance(value, (str, bytes)):
            raise TypeError(f"{name} must be a number or a sequence of numbers, got {value!r}")
        if isinstance(value, Sequence) or hasattr(value, "__array__"):
            values = [v for v in value]
        else:
            values = [value] * self.m_u if isinstance(self.m_u, int) else [value]
        if cast is float:
            return [float(v) for v in values]
        for v in values:
            if isinstance(v, bool) or not float(v).is_integer():
                raise ValueError(f"{name} = {v!r} is out of range: allowed an integer in [1, {_core.MAX_ELEMENTS}]")
        return [int(v) for v in values]

    def _core_kwargs(self) -> dict[str, Any]:
        for name in ("m_u", "m_s_min", "m_d_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise TypeError(f"{name} must be an int, got {type(v).__name__} {v!r}")
        kwargs = {f.name: getattr(self, f.name) for f in self.fields()}
        kwargs["n_uav"] = self._per_antenna("n_uav", int)
        kwargs["n_sbs"] = self._per_antenna("n_sbs", int)
        kwargs["pt_w"] = self._per_antenna("pt_w", float)
        return kwargs

    @property
    def core(self) -> _core.CoreScenario:
        """The validated handle the Rust functions take."""
        return self._core_handle

    @classmethod
    def fields(cls) -> tuple[dataclasses.Field[Any], ...]:
        """The public parameter fields, in declaration order."""
        return tuple(f for f in dataclasses.fields(cls) if f.init)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in cls.fields())

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - set(self.field_names())
        if unknown:
            raise ValueError(f"unknown Scenario field(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of every field (per-antenna values as given)."""
        out: dict[str, Any] = {}
        for name in self.field_names():
            v = getattr(self, name)
            if isinstance(v, Sequence) and not isinstance(v, str):
                v = list(v)
            elif hasattr(v, "tolist"):
                v = v.tolist()
            out[name] = v
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        unknown = set(data) - set(cls.field_names())
        if unknown:
            raise ValueError(
                f"unknown Scenario field(s): {', '.join(sorted(unknown))}; known: {', '.join(cls.field_names())}"
            )
        return cls(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Reads fields from a TOML file (top level or a ``[scenario]`` table)."""
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        if "scenario" in data and isinstance(data["scenario"], dict):
            data = data["scenario"]
        # A field whose None has a word (nlos_loss_db = "blocked") takes that word in TOML, which has no null.
        words = {f.name: f.metadata["none_text"] for f in cls.fields() if "none_text" in f.metadata}
        data = {k: None if k in words and v == words[k] else v for k, v in data.items()}
        return cls.from_dict(data)

    # -- derived quantities ------------------------------------------------------------

    @property
    def wavelength_m(self) -> float:
        return self.core.wavelength_m

    @property
    def noise_power_w(self) -> float:
        """Thermal noise k_B T B 10^(NF/10), W."""
        return self.core.noise_power_w

    @property
    def noise_power_dbm(self) -> float:
        return 10.0 * math.log10(self.noise_power_w * 1e3)

    @property
    def gamma_th(self) -> float:
        return float(10.0 ** (self.gamma_th_db / 10.0))

    @property
    def sigma_theta_rad(self) -> float:
        return math.radians(self.sigma_theta_deg)

    @property
    def max_step_m(self) -> float:
        """Longest displacement in one control step, ``v_max dt + a_max dt^2 / 2``."""
        return self.v_max * self.dt + 0.5 * self.a_max * self.dt**2
