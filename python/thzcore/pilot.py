"""A trained pilot that flies any layout, with numpy only (no torch, no gymnasium).

A pilot is the actor of a TD3 policy trained on the full variant
(``thz train --variant full``), stored as plain arrays in an ``.npz`` file with a JSON
header: the Deep Sets encoder over the antenna slots (:mod:`thzcore.train.encoder`) and
the actor's MLP. :class:`PilotNetwork` is its forward pass in float64 numpy; it gives
the torch policy's actions to about 1e-7 (tested to 1e-6).

```python
import thzcore.pilot

pilot = thzcore.pilot.load()                   # the pilot shipped with the package
pilot = thzcore.pilot.load("runs/full-seed0")  # a run directory of thz train --variant full
action = pilot.act(observation)                # the full variant's observation -> action
flight = thzcore.pilot.fly(pilot, scenario, sbs, start=[75, 75, 80], duration_s=60)
flight.hover_point, flight.hover_outage
```
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from collections import OrderedDict
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import _core, hover_value
from .actuation import ACTION_MODES, actuate
from .channel import Geometry
from .observation import (
    SLOT_FEATURES,
    full_observation,
    normalised_position,
    observation_size,
    position_from_normalised,
)
from .outage import REWARD_METHOD, REWARD_QUADRATURE_RTOL, outage
from .scenario import Scenario

FORMAT = 1
"""Version of the pilot file layout."""
PILOT_FILE = "pilot.npz"
"""The pilot's file inside a run directory."""
DEFAULT_NAME = "default"
HOVER_RTOL = 1e-3
"""Quadrature tolerance of the reported hover outage (the core's default)."""
SETTLE_WITHIN = 0.02
"""A flight has settled once its outage stays within 2 % of its final value."""
DECISION_POINTS = 128
"""Points of the hover value one ``act`` scores at most (:meth:`Pilot.act`), about 0.4 ms
at 3 us a point on a busy machine: a whole decision is 440-543 points on the held-out
topologies (3-6 SBSs), so four or five calls (the candidates of six SBSs and the actor's
waypoint are 153, a polish half-width at most 78). 160 points took the first call, which
also runs the actor, to about 1 ms under load; 96 lengthened the settling (p90 1.39x the
bound against 1.27x with these settings; README "### The learned hover value")."""
FIRST_DECISION_POINTS = 80
"""Points the call that starts a decision scores: it also runs the actor (about 0.13 ms in
a flight, the time of about 48 points), and with 128 it was the slowest call of nearly
every flight (0.82 ms median against 0.44-0.57 for the next three, load average 3)."""
SAME_TOPOLOGY_M = 0.01
"""Two observations whose SBSs are all within this (m) see the same topology: a decision
under way goes on, a decision done is kept (:meth:`Pilot.act`)."""
DECISIONS_KEPT = 64
"""Topologies whose hover-value decisions a pilot keeps (:meth:`Pilot.act`): a vector env
interleaves the topologies of its copies (32 in training)."""


# -- the network -------------------------------------------------------------------------


def _relu(x: np.ndarray) -> np.ndarray:
    return np.asarray(np.maximum(x, 0.0), dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class PilotNetwork:
    """The actor's forward pass: ``encoder`` ("deepsets" or "flat"), then the MLP ``mu``
    (ReLU between layers, tanh at the end). Weights are ``(out, in)`` as in torch."""

    encoder: str
    m_u: int
    n_global: int
    """Observation numbers before the slots: 6, or 9 with the waypoint action."""
    topology_only: bool
    """The encoder sees the SBS positions only (see :mod:`thzcore.train.encoder`)."""
    phi: tuple[tuple[np.ndarray, np.ndarray], ...]
    mu: tuple[tuple[np.ndarray, np.ndarray], ...]

    def features(self, obs: np.ndarray) -> np.ndarray:
        if self.encoder == "flat":
            return obs
        n, g = len(obs), self.n_global
        glob = obs[:, :g]
        slots = obs[:, g:].reshape(n, self.m_u, SLOT_FEATURES)
        rel, mask = slots[:, :, 0:2], slots[:, :, 2:3]
        absolute = glob[:, None, 0:2] + 2.0 * rel
        if self.topology_only:
            h = absolute * mask
        else:
            h = np.concatenate(
                [absolute, rel, slots[:, :, 3:4], np.broadcast_to(glob[:, None, :], (n, self.m_u, g))], axis=2
            )
        for w, b in self.phi:
            h = _relu(h @ w.T + b)
        h = h * mask
        count = mask.sum(axis=1)
        mean = h.sum(axis=1) / np.maximum(count, 1.0)
        peak = h.max(axis=1)
        parts = [mean, peak, count / self.m_u]
        if not self.topology_only:
            parts.insert(0, glob)
        return np.concatenate(parts, axis=1)

    def forward(self, observations: np.ndarray) -> np.ndarray:
        """Actions (n, 3) in [-1, 1] for observations (n, obs_size)."""
        h = self.features(np.asarray(observations, dtype=np.float64))
        for k, (w, b) in enumerate(self.mu):
            h = h @ w.T + b
            if k < len(self.mu) - 1:
                h = _relu(h)
        return np.asarray(np.tanh(h), dtype=np.float64)


# -- the pilot ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Pilot:
    """A trained policy of the full variant: ``act(observation)`` gives its action."""

    network: PilotNetwork
    action_mode: str
    """How the action moves the UAV (:mod:`thzcore.actuation`)."""
    scenario: Scenario
    """The scenario it was trained on."""
    geometry: Geometry
    meta: dict[str, Any]
    """The file's JSON header: training command, config, budget, held-out figures."""
    value: hover_value.HoverValueNetwork | None = None
    """The learned hover value (waypoint pilots trained with ``hover_value_topologies``):
    the waypoint is then the best of the candidates under it, the actor's among them
    (:func:`thzcore.hover_value.best_candidate`); None: the actor's waypoint."""
    _decisions: OrderedDict[tuple[float, ...], _core.HoverDecision | np.ndarray] = dataclasses.field(
        default_factory=OrderedDict, init=False, repr=False, compare=False
    )
    """With a topology-only actor the scored waypoint is a function of the SBSs alone: per
    topology its decision in progress, or its answer once done (normalised), the least
    recently seen dropped beyond ``DECISIONS_KEPT``."""

    @property
    def with_target(self) -> bool:
        """Whether the observation carries the commanded waypoint (waypoint action)."""
        return self.action_mode == "waypoint"

    @property
    def observation_size(self) -> int:
        return observation_size(self.scenario, self.with_target)

    def act(self, observation: Any, anytime: bool = True) -> np.ndarray:
        """The deterministic action (3,) float32 in [-1, 1] for one observation of the
        full variant (or (n, 3) for a batch (n, obs_size)).

        With a hover value and a topology-only actor the decision of a new topology is
        dealt out over the first calls that see it (``anytime``,
        :func:`thzcore.hover_value.decision`): each scores at most ``DECISION_POINTS``
        points (the first, which also runs the actor, ``FIRST_DECISION_POINTS``), so that
        no call costs the whole decision (the first ones score the candidates),
        and the waypoint meanwhile is the best of the stages done; from the call that ends
        it on, it is the one-shot decision's waypoint to the bit. ``anytime=False`` runs
        the decision to its end at once (a refinement's start, a warm start's anchor)."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.observation_size:
            raise ValueError(
                f"observation must have shape ({self.observation_size},) or (n, {self.observation_size}), "
                f"got {obs.shape}"
            )
        if not np.all(np.isfinite(batch)):
            raise ValueError("observation is out of range: allowed finite numbers")
        with np.errstate(over="ignore", invalid="ignore"):
            raw = self.network.forward(batch) if self.value is None else self._valued(batch, anytime)
            out = raw.astype(np.float32)
        if not np.all(np.isfinite(out)):
            raise ValueError("observation is out of range: the network overflowed (observations lie in [-1, 1])")
        return out[0] if single else out

    def actor_act(self, observation: Any) -> np.ndarray:
        """The actor's own action (3,) float32, without the value's candidates."""
        obs = np.asarray(observation, dtype=np.float64).reshape(1, -1)
        return np.asarray(self.network.forward(obs)[0], dtype=np.float32)

    def forget(self) -> None:
        """Drops the decisions in progress and done (:meth:`act`): the next observation of
        any topology starts its decision afresh, as at the instant the network is seen."""
        self._decisions.clear()

    def _valued(self, batch: np.ndarray, anytime: bool) -> np.ndarray:
        """:meth:`act` with the hover value: the actor runs only for the observations that
        need its waypoint (no SBS, a new topology, or an actor that sees more than the
        topology); a topology whose decision is under way or done does not."""
        rows = [self._topology(o) for o in batch]
        need = [i for i, (sbs, key, known) in enumerate(rows) if len(sbs) == 0 or known is None]
        actor = dict(zip(need, self.network.forward(batch[need]), strict=True)) if need else {}
        return np.stack(
            [self._scored(sbs, key, known, actor.get(i), anytime) for i, (sbs, key, known) in enumerate(rows)]
        )

    def _topology(
        self, obs: np.ndarray
    ) -> tuple[np.ndarray, tuple[float, ...], _core.HoverDecision | np.ndarray | None]:
        """The SBSs (M, 2) m of one observation, rounded to the mm (the float32 observation
        carries them to about 1e-5 m), their key and what is known of their decision (a
        topology-only actor's: under way, done, or None)."""
        sc = self.scenario
        slots = obs[self.network.n_global :].reshape(sc.m_u, SLOT_FEATURES)
        here = position_from_normalised(sc, obs[0:3])
        sbs = np.round(here[None, 0:2] + sc.area_m * slots[slots[:, 2] > 0.5, 0:2], 3)
        key = tuple(sbs.ravel().tolist())
        return sbs, key, self._known(key) if self.network.topology_only and len(sbs) else None

    def _known(self, key: tuple[float, ...]) -> _core.HoverDecision | np.ndarray | None:
        """The decision of topology ``key``, or of one within ``SAME_TOPOLOGY_M`` of it (the
        mm rounding of an SBS near a half mm flips as the UAV moves: the same topology,
        which keeps its decision); None for a new topology."""
        known = self._decisions.get(key)
        if known is None:
            for other in reversed(self._decisions):
                if (
                    len(other) == len(key)
                    and abs(other[0] - key[0]) <= SAME_TOPOLOGY_M  # most other topologies stop here
                    and max(abs(a - b) for a, b in zip(other, key, strict=True)) <= SAME_TOPOLOGY_M
                ):
                    known = self._decisions[key] = self._decisions[other]
                    self._trim()
                    break
            else:
                return None
        self._decisions.move_to_end(key)
        return known

    def _trim(self) -> None:
        while len(self._decisions) > DECISIONS_KEPT:
            self._decisions.popitem(last=False)

    def _scored(
        self,
        sbs: np.ndarray,
        key: tuple[float, ...],
        known: _core.HoverDecision | np.ndarray | None,
        action: np.ndarray | None,
        anytime: bool,
    ) -> np.ndarray:
        """The best candidate waypoint (normalised) for one observation's SBSs, the actor's
        ``action`` among the candidates of a new topology (:meth:`act`)."""
        assert self.value is not None
        sc = self.scenario
        if len(sbs) == 0:
            assert action is not None
            return action
        if known is None and self.network.topology_only:
            known = self._known(key)  # an earlier observation of the batch started it
        if isinstance(known, np.ndarray):
            return known
        points = DECISION_POINTS
        if known is None:
            assert action is not None
            points = FIRST_DECISION_POINTS
            waypoint = position_from_normalised(sc, action)
            if not (np.all(np.isfinite(waypoint)) and np.all(np.isfinite(sbs))):
                # the Rust value refuses non-finite points; this is the caller's overflow
                raise ValueError("observation is out of range: the network overflowed (observations lie in [-1, 1])")
            if not self.network.topology_only:  # the actor's waypoint changes every call: one shot
                return normalised_position(sc, hover_value.best_candidate(self.value, sbs, extra=waypoint[None, :]))
            known = self._decisions[key] = hover_value.decision(self.value, sbs, extra=waypoint[None, :])
            self._trim()
        out = normalised_position(sc, known.step(points) if anytime else known.finish())
        if known.done:
            self._decisions[key] = out
        return out


def _pairs(arrays: Any, prefix: str, n: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    return tuple(
        (
            np.asarray(arrays[f"{prefix}{k}.weight"], dtype=np.float64),
            np.asarray(arrays[f"{prefix}{k}.bias"], dtype=np.float64),
        )
        for k in range(n)
    )


def save(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    """Writes a pilot file: ``arrays`` (``phi{k}.weight`` / ``.bias``, ``mu{k}.weight`` /
    ``.bias``, optionally the critics for a warm start) and the JSON header ``meta``
    (it must say ``encoder``, ``action``, ``m_u``, ``phi_layers``, ``mu_layers``,
    ``scenario`` and ``geometry``). Written to a temporary file and renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = json.dumps({"format": FORMAT, **meta}, allow_nan=False)
    tmp = path.with_name("tmp-" + path.name)
    with open(tmp, "wb") as fh:
        payload: dict[str, Any] = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
        np.savez_compressed(fh, meta=np.array(header), **payload)
    tmp.replace(path)
    return path


def read(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and the arrays of a pilot file (no pickles are ever loaded); a file that
    is not one is a ValueError naming it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files") or "meta" not in data.files:
                raise ValueError("no 'meta' header")
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a pilot file ({' '.join(str(exc).split())[:120]})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a pilot file (its header is not a JSON object)")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: pilot format {meta.get('format')!r} is out of range: allowed {FORMAT}")
    return meta, arrays


def _run_variant(run_dir: Path) -> str | None:
    """The ``variant`` a run directory's ``state.json`` names (None without a readable one)."""
    try:
        state = json.loads((run_dir / "state.json").read_text(encoding="utf-8-sig"))
    except (OSError, ValueError):
        return None
    variant = state.get("variant") if isinstance(state, dict) else None
    return variant if isinstance(variant, str) else None


def resolve(source: str | Path) -> Path:
    if str(source) == DEFAULT_NAME:
        return Path(str(resources.files("thzcore") / "data" / "pilot_default.npz"))
    path = Path(source)
    if path.is_dir():
        run, path = path, path / PILOT_FILE
        variant = _run_variant(run)
        if not path.is_file() and variant not in (None, "full"):
            raise ValueError(f"{run} holds a {variant!r} run; a pilot comes from a `thz train --variant full` run")
    if not path.is_file():
        raise ValueError(
            f"pilot {str(source)!r} is out of range: allowed 'default', a run directory of "
            f"`thz train --variant full` (with {PILOT_FILE}) or a pilot .npz file"
        )
    return path


def load(source: str | Path = DEFAULT_NAME) -> Pilot:
    """The shipped pilot (``"default"``), a run directory of ``thz train --variant full``
    or a pilot ``.npz`` file."""
    if not isinstance(source, (str, Path)):
        raise TypeError(f"source must be 'default' or a path, got {type(source).__name__}")
    path = resolve(source)
    meta, arrays = read(path)
    try:
        if meta["action"] not in ACTION_MODES:
            raise ValueError(f"action {meta['action']!r} is out of range: allowed {ACTION_MODES}")
        scenario = Scenario.from_dict(meta["scenario"])
        network = PilotNetwork(
            encoder=meta["encoder"],
            m_u=int(meta["m_u"]),
            n_global=observation_size(scenario, meta["action"] == "waypoint") - SLOT_FEATURES * int(meta["m_u"]),
            topology_only=bool(meta.get("topology_only", False)),
            phi=_pairs(arrays, "phi", int(meta["phi_layers"])),
            mu=_pairs(arrays, "mu", int(meta["mu_layers"])),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a pilot file ({type(exc).__name__}: {exc})") from None
    for name, a in arrays.items():
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: weights {name} hold NaN or inf")
    value = None
    if meta.get("hover_value") is not None:
        if meta["action"] != "waypoint":
            raise ValueError(f"{path}: not a pilot file (a hover value needs the waypoint action)")
        try:
            value = hover_value.from_arrays(meta["hover_value"], arrays)
            w = scenario.area_m  # the layers chain: one point, two SBSs
            value.network(np.array([[w / 2, w / 2, scenario.h_max]]), np.array([[0.0, 0.0], [w, w]]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: not a pilot file (hover value: {type(exc).__name__}: {exc})") from None
    pilot = Pilot(network, meta["action"], scenario, meta["geometry"], meta, value)
    try:
        pilot.act(np.zeros(pilot.observation_size))
    except ValueError as exc:  # numpy's shape mismatch between layers
        raise ValueError(f"{path}: the weights do not chain into a pilot ({exc})") from None
    return pilot


# -- flying one topology -----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PilotFlight:
    """A pilot's flight over one fixed topology, sampled at the control steps."""

    times: np.ndarray
    """(K,) s from the start, every ``dt``."""
    positions: np.ndarray
    """(K, 3) m."""
    velocities: np.ndarray
    """(K, 3) m/s."""
    outage: np.ndarray
    """(K,) network outage at each control instant (the observation's estimate)."""
    actions: np.ndarray
    """(K - 1, 3) the pilot's actions."""
    fine_times: np.ndarray
    """(L,) s: the tracker's sub-step instants (equal to ``times`` without sub-steps)."""
    fine_positions: np.ndarray
    """(L, 3) m at ``fine_times``."""
    hover_point: np.ndarray
    """(3,) m: where the UAV is at the end of the flight."""
    hover_outage: float
    """Network outage at the hover point (deterministic quadrature at rtol 1e-3)."""
    hover_per_link: np.ndarray
    decision_s: np.ndarray
    """(K - 1,) wall time of each decision (``pilot.act``), s."""


def _observed(
    scenario: Scenario, position: np.ndarray, sbs: np.ndarray, slots: np.ndarray, geometry: Geometry
) -> np.ndarray:
    """Per-link outage as the env observes it (its reward estimator)."""
    return outage(
        scenario,
        position,
        sbs,
        geometry=geometry,
        antennas=slots,
        method=REWARD_METHOD,
        rtol=REWARD_QUADRATURE_RTOL,
    ).per_link


def _check_flight_args(pilot: Pilot, scenario: Scenario, sbs: Any, start: Any) -> tuple[np.ndarray, np.ndarray]:
    if scenario.m_u != pilot.scenario.m_u:
        raise ValueError(f"scenario.m_u = {scenario.m_u} is out of range for this pilot: allowed {pilot.scenario.m_u}")
    s = np.asarray(sbs, dtype=np.float64)
    w = scenario.area_m
    if s.ndim != 2 or s.shape[1] != 2 or not 1 <= len(s) <= scenario.m_u:
        raise ValueError(f"sbs must have shape (M, 2) with M in [1, {scenario.m_u}], got {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0) or np.any(s > w):
        raise ValueError(f"sbs is out of range: allowed coordinates in [0, {w:g}] m")
    if start is None:
        p = np.array([w / 2, w / 2, 0.5 * (scenario.h_min + scenario.h_max)])
    else:
        p = np.asarray(start, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"start must be three finite coordinates (x, y, z) in m, got {start!r}")
        if not (0 <= p[0] <= w and 0 <= p[1] <= w and scenario.h_min <= p[2] <= scenario.h_max):
            raise ValueError(
                f"start = {p.tolist()} is out of range: allowed x, y in [0, {w:g}] m and "
                f"z in [{scenario.h_min:g}, {scenario.h_max:g}] m"
            )
    return s, p


def fly(
    pilot: Pilot,
    scenario: Scenario,
    sbs: Any,
    start: Any = None,
    duration_s: float = 60.0,
    velocity: Any = None,
    anytime: bool = True,
) -> PilotFlight:
    """Flies ``pilot`` over the fixed topology ``sbs`` (M, 2) from ``start`` (default the
    area centre at mid altitude) and ``velocity`` (default at rest) for ``duration_s``
    seconds, exactly as the full env would (same observation, same motion); the hover
    point is where the UAV is at the end. The flight starts with no decision in progress
    (:meth:`Pilot.forget`), and ``anytime`` is :meth:`Pilot.act`'s."""
    import time

    if not isinstance(pilot, Pilot):
        raise TypeError(f"pilot must be a Pilot (thzcore.pilot.load(...)), got {type(pilot).__name__}")
    sbs_arr, pos = _check_flight_args(pilot, scenario, sbs, start)
    duration = float(duration_s)
    if not (math.isfinite(duration) and scenario.dt <= duration <= 1e5):
        raise ValueError(f"duration_s = {duration_s!r} is out of range: allowed [{scenario.dt:g}, 1e5] s")
    vel = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64)
    sc = scenario
    m_u = sc.m_u
    slots = np.arange(len(sbs_arr))
    slot_positions = np.zeros((m_u, 2))
    slot_positions[slots] = sbs_arr
    active = np.zeros(m_u, dtype=bool)
    active[slots] = True
    steps = int(math.floor(duration / sc.dt + 1e-9))
    times, positions, velocities, outages, actions, decisions = [0.0], [pos.copy()], [vel.copy()], [], [], []
    fine_t, fine_p = [0.0], [pos.copy()]
    per_link = _observed(sc, pos, sbs_arr, slots, pilot.geometry)
    outages.append(float(per_link.max()))
    target = pos.copy()  # the waypoint at the start: hold the position
    pilot.forget()
    for k in range(steps):
        obs = full_observation(sc, pos, vel, slot_positions, active, per_link, target if pilot.with_target else None)
        t0 = time.perf_counter()
        action = pilot.act(obs, anytime)
        decisions.append(time.perf_counter() - t0)
        move = actuate(sc, pilot.action_mode, pos, vel, np.clip(action.astype(np.float64), -1.0, 1.0))
        n_sub = len(move.path)
        fine_t.extend(k * sc.dt + sc.dt * (np.arange(1, n_sub + 1) / n_sub))
        fine_p.extend(move.path)
        pos, vel = move.position, move.velocity
        target = move.target if move.target is not None else pos.copy()
        per_link = _observed(sc, pos, sbs_arr, slots, pilot.geometry)
        times.append((k + 1) * sc.dt)
        positions.append(pos.copy())
        velocities.append(vel.copy())
        outages.append(float(per_link.max()))
        actions.append(action)
    hover = outage(sc, pos, sbs_arr, geometry=pilot.geometry, method="quadrature", rtol=HOVER_RTOL)
    return PilotFlight(
        times=np.array(times),
        positions=np.array(positions),
        velocities=np.array(velocities),
        outage=np.array(outages),
        actions=np.array(actions).reshape(-1, 3),
        fine_times=np.array(fine_t),
        fine_positions=np.array(fine_p),
        hover_point=pos.copy(),
        hover_outage=hover.max,
        hover_per_link=hover.per_link,
        decision_s=np.array(decisions),
    )


__all__ = [
    "DEFAULT_NAME",
    "PILOT_FILE",
    "Pilot",
    "PilotFlight",
    "PilotNetwork",
    "fly",
    "load",
    "read",
    "resolve",
    "save",
]
