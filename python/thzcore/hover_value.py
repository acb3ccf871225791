"""A learned hover value: the log network max-outage at a hover point, and the pilot's
decision as the best of a set of candidate waypoints under it (numpy and the Rust core;
no torch).

Regressing the best hover point directly stalls: the map from topology to optimum jumps
(a 2 m move of one SBS moves it 5.5 m at the 90th percentile) and the landscape has
several basins. The outage itself is smooth in the point and in the SBSs, so this module
learns the value instead and takes an argmin over candidates, which handles the jumps
and the basins (the README's pilot section).

**Structure** (exact in the max). Per active link ``i`` and hover point ``p`` the value
predicts ``log P_out,i``; the network value is ``max_i`` of those, as the network outage
is the max of the per-link outages (docs/model.md#outage-and-reward). The prediction of
link ``i`` is ``link([own_i, sum_{j != i} pair(g_ij)])``, like the critic's hover-value
head (:mod:`thzcore.train.critic`), so it does not depend on the order of the SBSs and is
unchanged by a translation of the whole scene:

* ``own_i`` (5): ``log(L_i / 100 m)``, the elevation (rad), ``log(1 - P_LoS,i) / 5``
  (the blocked-NLoS floor of the link's outage), the log SNR at boresight and the log
  SINR without fluctuation (both in units of 10 nepers), from the scenario's closed
  forms (``SnrModel``);
* ``g_ij`` (4): where ``S_i`` lies in the panel frame of antenna ``j``
  (``10 u_i . x'_j``, ``10 u_i . y'_j`` clipped to [-4, 4]), the angle between the
  links in units of 10 degrees, and ``log10`` of antenna ``j``'s array factor toward
  ``S_i`` without fluctuation (floored at 1e-8, divided by 8).

The fluctuation, the LoS mixing and the side-lobe averaging are what the networks learn
from the core's quadrature outage (:mod:`thzcore.train.hover_data`,
:mod:`thzcore.train.value_fit`). :class:`HoverValueNetwork` is the numpy forward pass
(float64), equal to the torch one to round-off (tested).

**Decision** (:func:`best_candidate`): the candidates are the actor's waypoint, a grid of
the box, points above the SBS centroid, each SBS and each pair midpoint at several
altitudes; the best few are then polished by a shrinking local pattern on the value
(no core call anywhere: the decision is zero-shot).

**Speed.** :meth:`HoverValueNetwork.network` and :meth:`~HoverValueNetwork.per_link` run
the Rust forward pass (``thzcore._core.HoverValue``, rust/hover_value.rs), the same
formulas in f64: numpy's per-call overhead on the small (K, M, M) arrays made one decision
cost about 14 ms for 3.3 MFLOP. The numpy forward pass stays as the reference
(:meth:`~HoverValueNetwork.per_link_numpy`, :class:`NumpyReference`; the torch fit is
tested against :func:`features`). :func:`best_candidate` with a network is one Rust call
(``thzcore._core.HoverValue.best_candidate``, rust/hover_decision.rs); the Python loop
(:func:`best_candidate_loop`) is its reference, equal to the last bit. :func:`decision` is
the same decision a bounded number of points at a time, for the pilot's ``act``: one call
stays well under a millisecond, and the answer at the end is the same bits.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from . import _core
from .scenario import Scenario

PAIR_SCALE = 10.0
PAIR_CLIP = 4.0
GAIN_FLOOR = 1e-8
OWN_FEATURES = 6
PAIR_FEATURES = 4
LOG_FLOOR = math.log(1e-4)
"""Per-link log outages below this do not matter for the max at any useful hover point:
the fit does not chase them (:mod:`thzcore.train.value_fit`)."""


@dataclasses.dataclass(frozen=True)
class SnrModel:
    """The scenario's closed forms the features need: boresight SNR
    ``c0 / L^2 exp(-K L)`` with ``c0 = P_t G0(N_s) G0(N_u) (lambda / 4 pi)^2 / sigma^2``,
    the LoS law's constants and the UAV array size."""

    log_c0: float
    k_abs: float
    los_a: float
    los_b: float
    n_uav: int
    box: tuple[float, float, float]
    """(area_m, h_min, h_max)."""

    @classmethod
    def of(cls, scenario: Scenario) -> SnrModel:
        from .channel import g0

        per = {name: getattr(scenario, name) for name in ("n_uav", "n_sbs", "pt_w")}
        for name, v in per.items():
            if isinstance(v, (list, tuple)) and len(set(v)) > 1:
                raise ValueError(
                    f"{name} = {v!r} is out of range for the hover value: allowed one value for every antenna"
                )
        if scenario.nlos_loss_db is not None:
            raise ValueError(
                f"nlos_loss_db = {scenario.nlos_loss_db!r} is out of range for the hover value: allowed None "
                "(NLoS blocked)"
            )

        def one(v: Any) -> Any:
            return v[0] if isinstance(v, (list, tuple)) else v

        n_uav, n_sbs, pt = int(one(per["n_uav"])), int(one(per["n_sbs"])), float(one(per["pt_w"]))
        lam = scenario.wavelength_m
        c0 = pt * g0(n_sbs) * g0(n_uav) * (lam / (4.0 * math.pi)) ** 2 / scenario.noise_power_w
        return cls(
            math.log(c0),
            float(scenario.k_abs),
            float(scenario.los_a),
            float(scenario.los_b),
            n_uav,
            (float(scenario.area_m), float(scenario.h_min), float(scenario.h_max)),
        )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["box"] = list(self.box)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SnrModel:
        return cls(
            float(d["log_c0"]),
            float(d["k_abs"]),
            float(d["los_a"]),
            float(d["los_b"]),
            int(d["n_uav"]),
            (float(d["box"][0]), float(d["box"][1]), float(d["box"][2])),
        )


def _dirichlet(n: int, c: np.ndarray) -> np.ndarray:
    """``D_N(pi c) = sin(N pi c / 2) / (N sin(pi c / 2)) = sinc(N c / 2) / sinc(c / 2)``
    (numpy's normalised sinc), finite for |c| <= 1 (docs/model.md#antenna)."""
    return np.asarray(np.sinc(n * c / 2.0) / np.sinc(c / 2.0), dtype=np.float64)


def _envelope(n: int, c: np.ndarray) -> np.ndarray:
    """The side-lobe envelope of ``D_N(pi c)^2``, ``min(1, 1 / (N sin(pi c / 2))^2)``: a
    smooth bound of the array factor that the fluctuation's averaging approaches."""
    s = n * np.sin(0.5 * np.pi * c)
    return np.asarray(1.0 / np.maximum(s * s, 1.0), dtype=np.float64)


def features(model: SnrModel, points: np.ndarray, sbs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inputs of the value at hover points ``points`` (K, 3) for one topology ``sbs``
    (M, 2): per link ``own`` (K, M, 5) and per ordered pair ``pair`` (K, M, M, 4); the
    diagonal of ``pair`` is not used (module docstring)."""
    p = np.asarray(points, dtype=np.float64)
    s = np.asarray(sbs, dtype=np.float64)
    k, m = len(p), len(s)
    d = np.empty((k, m, 3))
    d[:, :, 0:2] = s[None, :, :] - p[:, None, 0:2]
    d[:, :, 2] = -p[:, None, 2]
    length = np.sqrt((d * d).sum(axis=2))
    u = d / length[:, :, None]
    z = p[:, 2:3]
    elevation = np.arcsin(np.clip(z / length, -1.0, 1.0))
    # Panel frame of antenna j: x' = normalize(e_z x u_j) = normalize((-u_y, u_x, 0)), y' = u_j x x'.
    # An SBS straight below (|e_z x u_j| < 1e-9) takes x' = e_x, as the core does.
    horiz = np.sqrt(u[:, :, 0] ** 2 + u[:, :, 1] ** 2)
    below = horiz < 1e-9
    safe = np.where(below, 1.0, horiz)
    xp = np.stack(
        [np.where(below, 1.0, -u[:, :, 1] / safe), np.where(below, 0.0, u[:, :, 0] / safe), np.zeros((k, m))], axis=2
    )
    yp = np.cross(u, xp)
    cx = np.einsum("kid,kjd->kij", u, xp)  # [k, i, j] = u_i . x'_j
    cy = np.einsum("kid,kjd->kij", u, yp)
    cos = np.clip(np.einsum("kid,kjd->kij", u, u), -1.0, 1.0)
    gain = (_dirichlet(model.n_uav, cx) * _dirichlet(model.n_uav, cy)) ** 2
    off = 1.0 - np.eye(m)[None, :, :]
    interference = (gain * off).sum(axis=2)  # (K, M): sum over j != i
    envelope = (_envelope(model.n_uav, cx) * _envelope(model.n_uav, cy) * off).sum(axis=2)
    log_snr = model.log_c0 - 2.0 * np.log(length) - model.k_abs * length
    noise = np.exp(-log_snr)
    log_sinr = -np.log(interference + noise)
    log_sinr_envelope = -np.log(envelope + noise)
    t = math.log(model.los_a) - model.los_b * (np.degrees(elevation) - model.los_a)
    log_nlos = -np.logaddexp(0.0, -t)  # log(1 - P_LoS)
    own = np.stack(
        [
            np.log(length / 100.0),
            elevation,
            log_nlos / 5.0,
            log_snr / 10.0,
            log_sinr / 10.0,
            log_sinr_envelope / 10.0,
        ],
        axis=2,
    )
    pair = np.stack(
        [
            np.clip(PAIR_SCALE * cx, -PAIR_CLIP, PAIR_CLIP),
            np.clip(PAIR_SCALE * cy, -PAIR_CLIP, PAIR_CLIP),
            np.arccos(cos) * (18.0 / math.pi),
            np.log10(np.maximum(gain, GAIN_FLOOR)) / 8.0,
        ],
        axis=3,
    )
    return own, pair


def _relu(x: np.ndarray) -> np.ndarray:
    return np.asarray(np.maximum(x, 0.0), dtype=np.float64)


GEMM_SINGLE_THREAD = 262_144
"""OpenBLAS runs a product of ``m n k`` multiply-adds up to this on one thread; above it
it wakes its threads, which costs more than these small layers under load (measured:
8.6 ms against 2.2 ms for 114 candidates at a load average of 4)."""


def dense(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x @ w.T + b`` in row blocks small enough for one BLAS thread each."""
    rows = max(1, GEMM_SINGLE_THREAD // max(1, w.shape[0] * w.shape[1]))
    if len(x) <= rows:
        return np.asarray(x @ w.T + b, dtype=np.float64)
    return np.concatenate([x[k : k + rows] @ w.T + b for k in range(0, len(x), rows)])


Layers = tuple[tuple[np.ndarray, np.ndarray], ...]


@dataclasses.dataclass(frozen=True)
class HoverValueNetwork:
    """The value's forward pass (module docstring): ``pair`` layers (ReLU after each),
    summed over the other links, then ``link`` layers (ReLU between, linear output, the
    link's ``log P_out``). Weights are ``(out, in)`` as in torch."""

    snr: SnrModel
    pair: Layers
    link: Layers
    core: _core.HoverValue = dataclasses.field(init=False, repr=False, compare=False)
    """The Rust forward pass of these weights, built once (it checks that they chain)."""

    def __post_init__(self) -> None:
        def f64(layers: Layers) -> list[tuple[np.ndarray, np.ndarray]]:
            return [
                (np.ascontiguousarray(w, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64))
                for w, b in layers
            ]

        core = _core.HoverValue(
            log_c0=self.snr.log_c0,
            k_abs=self.snr.k_abs,
            los_a=self.snr.los_a,
            los_b=self.snr.los_b,
            n_uav=self.snr.n_uav,
            pair=f64(self.pair),
            link=f64(self.link),
        )
        object.__setattr__(self, "core", core)

    def per_link(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        """Predicted ``log P_out,i`` (K, M) at ``points`` (K, 3) for the SBSs ``sbs`` (M, 2)
        (the Rust forward pass; equal to :meth:`per_link_numpy` to round-off)."""
        return self.core.per_link(_f64(points), _f64(sbs))

    def network(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        """Predicted ``log max_i P_out,i`` (K,): the max over the links of :meth:`per_link`."""
        return self.core.network(_f64(points), _f64(sbs))

    def per_link_numpy(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        """:meth:`per_link` in numpy from :func:`features`: the reference."""
        own, pair = features(self.snr, points, sbs)
        k, m = own.shape[:2]
        g = own.reshape(k * m, -1)
        if self.pair:
            h = pair.reshape(k * m * m, PAIR_FEATURES)
            for w, b in self.pair:
                h = _relu(dense(h, w, b))
            per_pair = h.reshape(k, m, m, -1)
            off = ~np.eye(m, dtype=bool)
            summed = (per_pair * off[None, :, :, None]).sum(axis=2)
            g = np.concatenate([own, summed], axis=2).reshape(k * m, -1)
        for n, (w, b) in enumerate(self.link):
            g = dense(g, w, b)
            if n < len(self.link) - 1:
                g = _relu(g)
        return np.asarray(g.reshape(k, m), dtype=np.float64)

    def network_numpy(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        """:meth:`network` in numpy: the reference."""
        return np.asarray(self.per_link_numpy(points, sbs).max(axis=1), dtype=np.float64)


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class NumpyReference:
    """A value scored by the numpy forward pass (:meth:`HoverValueNetwork.network_numpy`)
    under the interface :func:`best_candidate` takes: the decision before the Rust port,
    for tests and benchmarks."""

    value: HoverValueNetwork

    @property
    def snr(self) -> SnrModel:
        return self.value.snr

    def network(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        return self.value.network_numpy(points, sbs)


# -- candidates and the decision ---------------------------------------------------------

GRID_XY = 4
"""Grid points per horizontal axis of the box's candidate grid."""
ALTITUDES = (35.0, 50.0, 65.0, 80.0)
"""Candidate altitudes of the grid, the centroid, the SBSs and the pair midpoints (m): the
oracle's hover altitudes lie in 30-90 m (held-out and validation topologies); the polish
reaches the rest of the box."""
POLISH_STARTS = 3
"""Best candidates polished by the local pattern."""
POLISH_STEPS_M = (8.0, 4.0, 2.0, 1.0, 0.5)
"""Half-widths of the local 3 x 3 x 3 pattern, one batched value call each."""


def fixed_candidates(scenario_box: tuple[float, float, float], sbs: np.ndarray) -> np.ndarray:
    """The topology's candidate waypoints (n, 3) m without the actor's: the grid of the
    box at ``ALTITUDES``, the SBS centroid, every SBS and every pair midpoint at each
    altitude, kept inside the box."""
    area, h_min, h_max = scenario_box
    s = np.asarray(sbs, dtype=np.float64)
    xs = (np.arange(GRID_XY) + 0.5) * (area / GRID_XY)
    m = len(s)
    iu, ju = np.triu_indices(m, k=1)
    ground = np.concatenate(
        [
            np.stack(np.meshgrid(xs, xs, indexing="ij"), axis=2).reshape(-1, 2),
            s.mean(axis=0, keepdims=True),
            s,
            0.5 * (s[iu] + s[ju]),
        ]
    )
    z = np.clip(np.asarray(ALTITUDES), h_min, h_max)
    pts = np.concatenate([np.repeat(ground, len(z), axis=0), np.tile(z, len(ground))[:, None]], axis=1)
    return pts


_CUBE = np.stack(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij"), axis=3).reshape(
    -1, 3
)


def best_candidate(
    value: HoverValueNetwork | NumpyReference,
    sbs: np.ndarray,
    extra: np.ndarray | None = None,
    starts: int = POLISH_STARTS,
    steps_m: tuple[float, ...] = POLISH_STEPS_M,
) -> np.ndarray:
    """The candidate (3,) m with the lowest predicted network outage: the fixed candidates
    and ``extra`` (e.g. the actor's waypoint, (n, 3) m), then the ``starts`` best each
    polished by a 3 x 3 x 3 pattern at each half-width of ``steps_m`` (the pattern moves
    to its best point, one batched value call per width).

    A :class:`HoverValueNetwork` decides in Rust (:func:`decision` run to its end, what
    ``thzcore._core.HoverValue.best_candidate`` does in one call; rust/hover_decision.rs), the same steps
    in the same order; any other value (:class:`NumpyReference`, a test's exact value) runs
    :func:`best_candidate_loop`, the reference."""
    if isinstance(value, HoverValueNetwork):
        return decision(value, sbs, extra, starts, steps_m).finish()
    return best_candidate_loop(value, sbs, extra, starts, steps_m)


def decision(
    value: HoverValueNetwork,
    sbs: np.ndarray,
    extra: np.ndarray | None = None,
    starts: int = POLISH_STARTS,
    steps_m: tuple[float, ...] = POLISH_STEPS_M,
) -> _core.HoverDecision:
    """:func:`best_candidate` a few points at a time (``thzcore._core.HoverDecision``), for
    a caller with a time budget per call (the pilot's ``act``, :class:`thzcore.pilot.Pilot`):
    each ``step(points)`` scores at most ``points`` more points, on through the stages (the
    candidates, then one polish per half-width), and returns the best point (3,) m of the
    stages done (within the candidates, of those scored). Once ``done`` (or after
    ``finish()``) that is :func:`best_candidate`'s answer to the last bit, however the
    points were dealt out."""
    area, h_min, h_max = value.snr.box
    pts = np.zeros((0, 3)) if extra is None else _f64(np.asarray(extra, dtype=np.float64).reshape(-1, 3))
    return value.core.decision(
        _f64(sbs),
        pts,
        area_m=area,
        h_min=h_min,
        h_max=h_max,
        grid_xy=GRID_XY,
        altitudes=list(ALTITUDES),
        starts=max(1, int(starts)),
        steps_m=[float(s) for s in steps_m],
    )


def best_candidate_loop(
    value: HoverValueNetwork | NumpyReference,
    sbs: np.ndarray,
    extra: np.ndarray | None = None,
    starts: int = POLISH_STARTS,
    steps_m: tuple[float, ...] = POLISH_STEPS_M,
) -> np.ndarray:
    """:func:`best_candidate` in numpy, one ``value.network`` call per stage: the reference
    of the Rust decision (tested against it)."""
    area, h_min, h_max = value.snr.box
    lo = np.array([0.0, 0.0, h_min])
    hi = np.array([area, area, h_max])
    cands = fixed_candidates(value.snr.box, sbs)
    if extra is not None:
        cands = np.concatenate([np.clip(np.asarray(extra, dtype=np.float64).reshape(-1, 3), lo, hi), cands])
    scores = value.network(cands, sbs)
    order = np.argsort(scores, kind="stable")[: max(1, int(starts))]
    centres, best = cands[order], scores[order]
    for step in steps_m:
        trial = np.clip(centres[:, None, :] + step * _CUBE[None, :, :], lo, hi).reshape(-1, 3)
        vals = value.network(trial, sbs).reshape(len(centres), len(_CUBE))
        k = np.argmin(vals, axis=1)
        better = vals[np.arange(len(centres)), k] < best
        centres = np.where(
            better[:, None], trial.reshape(len(centres), len(_CUBE), 3)[np.arange(len(centres)), k], centres
        )
        best = np.where(better, vals[np.arange(len(centres)), k], best)
    return np.asarray(centres[int(np.argmin(best))], dtype=np.float64)


def layers_of(arrays: dict[str, np.ndarray], prefix: str, n: int) -> Layers:
    return tuple(
        (
            np.asarray(arrays[f"{prefix}{k}.weight"], dtype=np.float64),
            np.asarray(arrays[f"{prefix}{k}.bias"], dtype=np.float64),
        )
        for k in range(n)
    )


def from_arrays(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> HoverValueNetwork:
    """The value stored in a pilot file (``meta["hover_value"]``, arrays ``value/pair*``
    and ``value/link*``)."""
    return HoverValueNetwork(
        SnrModel.from_dict(meta["snr"]),
        layers_of(arrays, "value/pair", int(meta["pair_layers"])),
        layers_of(arrays, "value/link", int(meta["link_layers"])),
    )


__all__ = [
    "HoverValueNetwork",
    "NumpyReference",
    "SnrModel",
    "best_candidate",
    "best_candidate_loop",
    "decision",
    "features",
    "fixed_candidates",
    "from_arrays",
]
