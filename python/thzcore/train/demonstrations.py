"""Oracle demonstrations for the full variant: training topologies labelled with their
best hover point, for the behaviour-cloning term of TD3+BC (:mod:`thzcore.train.demo_td3`).

* **Topologies**: the initial draw of docs/model.md#network-dynamics (``thzcore.evaluation.topology``) from
  the seeds ``DEMO_SEED_BASE + 10**6 seed + k``, ``k < demonstrations``: 2e9 and above,
  disjoint from every evaluation seed and from the reset seeds of the training copies
  (1e9 + 1000 seed + i).
* **Label**: :func:`thzcore.refine.refine` from the held-out start point (the area centre
  at mid altitude), the compass search on the deterministic quadrature. Measured on 10
  training topologies against ``thzcore.optimum`` (quadrature; 1.3-9.1 s wall each): the
  label's outage was 0.955-1.003 of the oracle's at 0.25-2.7 s wall (load average 8), the
  Monte Carlo ``optimum`` 1.000-1.027 at 0.9-9.3 s. Deterministic, so the same seeds give
  the same labels on any machine and thread count.
* **Mirrors**: the outage is invariant, to round-off (1e-14 relative, measured), under
  the reflections of the square area about its two middle lines and the half turn: the
  UAV's fluctuation ``R_y(Theta_y) R_x(Theta_x)`` with ``Theta ~ N(0, sigma^2)`` is
  symmetric under ``Theta_x -> -Theta_x`` and ``Theta_y -> -Theta_y``. It is *not*
  invariant under the quarter turns and the diagonal reflections (they swap the order
  of the two rotations): up to 0.8 % per link and 1.3 % on the network outage. So each
  topology gives 4 demonstrations, not 8.
* **Observation**: the full variant's, as the env shows it at the held-out start (the
  area centre at mid altitude, at rest, the waypoint there, the per-link outages the
  env's reward estimator gives there), so a waypoint actor's first action from that
  start is what the label trains.

The labels are saved in the run directory (``demonstrations.npz``) and read back on
resume or when the file matches the run (same seeds, scenario and geometry).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..channel import Geometry
from ..evaluation import start_point, topology
from ..observation import full_observation, normalised_position
from ..outage import REWARD_METHOD, REWARD_QUADRATURE_RTOL, outage
from ..refine import refine
from ..scenario import Scenario

DEMO_SEED_BASE = 2 * 10**9
"""Topology seeds of the demonstrations start here (module docstring)."""
DEMO_SEED_STRIDE = 10**6
"""Seeds per training seed: at most this many demonstrations."""
DEMO_FILE = "demonstrations.npz"
MIRRORS = ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0))
"""The exact symmetries of the model (module docstring), as signs of (x, y) about the centre."""


def demonstration_seeds(seed: int, count: int) -> list[int]:
    """Topology seeds of the ``count`` demonstrations of training seed ``seed``."""
    return [DEMO_SEED_BASE + DEMO_SEED_STRIDE * int(seed) + k for k in range(int(count))]


@dataclasses.dataclass(frozen=True)
class Demonstrations:
    """Labelled topologies: ``sbs`` (n, m_u, 2) m in slots ``0..counts-1`` (zeros after),
    ``points`` (n, 3) m the label, ``outages`` (n,) the label's network outage
    (quadrature at rtol 1e-3)."""

    seeds: np.ndarray
    counts: np.ndarray
    sbs: np.ndarray
    points: np.ndarray
    outages: np.ndarray

    def __len__(self) -> int:
        return len(self.seeds)

    def topology(self, k: int) -> np.ndarray:
        return np.asarray(self.sbs[k, : int(self.counts[k])])


def label(
    scenario: Scenario, seeds: list[int], geometry: Geometry = "exact3d", progress: bool = False
) -> Demonstrations:
    """Labels the topology of every seed (module docstring)."""
    from tqdm import tqdm

    n, m_u = len(seeds), scenario.m_u
    counts = np.zeros(n, dtype=np.int64)
    sbs = np.zeros((n, m_u, 2))
    points = np.zeros((n, 3))
    outages = np.zeros(n)
    start = start_point(scenario)
    for k, s in enumerate(tqdm(seeds, desc="demonstrations", disable=not progress, leave=False)):
        layout = topology(scenario, int(s))
        found = refine(scenario, layout, start, geometry=geometry)
        counts[k] = len(layout)
        sbs[k, : len(layout)] = layout
        points[k], outages[k] = found.point, found.outage
    return Demonstrations(np.asarray(seeds, dtype=np.int64), counts, sbs, points, outages)


def save(path: str | Path, demos: Demonstrations, scenario: Scenario, geometry: Geometry) -> Path:
    path = Path(path)
    header = json.dumps({"scenario": scenario.to_dict(), "geometry": geometry})
    tmp = path.with_name("tmp-" + path.name)
    with open(tmp, "wb") as fh:
        np.savez(fh, header=np.array(header), **{f.name: getattr(demos, f.name) for f in dataclasses.fields(demos)})
    tmp.replace(path)
    return path


def read(path: str | Path, scenario: Scenario, seeds: list[int], geometry: Geometry) -> Demonstrations | None:
    """The demonstrations in ``path`` if they are those of ``seeds`` on ``scenario`` and
    ``geometry`` (else None)."""
    path = Path(path)
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(str(z["header"]))
        if header != {"scenario": scenario.to_dict(), "geometry": geometry}:
            return None
        if z["seeds"].tolist() != [int(s) for s in seeds]:
            return None
        return Demonstrations(**{f.name: np.array(z[f.name]) for f in dataclasses.fields(Demonstrations)})


def load_or_label(
    run_dir: Path | None, scenario: Scenario, seed: int, count: int, geometry: Geometry, progress: bool = False
) -> Demonstrations:
    """The run's demonstrations: read back from ``run_dir`` when they match, else labelled
    (and saved there)."""
    seeds = demonstration_seeds(seed, count)
    path = None if run_dir is None else Path(run_dir) / DEMO_FILE
    demos = None if path is None else read(path, scenario, seeds, geometry)
    if demos is None:
        demos = label(scenario, seeds, geometry, progress)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            save(path, demos, scenario, geometry)
    return demos


def mirrored(demos: Demonstrations, scenario: Scenario) -> Demonstrations:
    """Each demonstration under the 4 exact symmetries (``MIRRORS``; the identity first)."""
    c = scenario.area_m / 2.0
    parts = []
    for sx, sy in MIRRORS:
        sign = np.array([sx, sy])
        sbs = np.where(
            np.arange(scenario.m_u)[None, :, None] < demos.counts[:, None, None], c + sign * (demos.sbs - c), 0.0
        )
        points = demos.points.copy()
        points[:, :2] = c + sign * (points[:, :2] - c)
        parts.append(Demonstrations(demos.seeds, demos.counts, sbs, points, demos.outages))
    return Demonstrations(
        *(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(Demonstrations))
    )


def observations(
    demos: Demonstrations, scenario: Scenario, geometry: Geometry, with_target: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The env's observation at the held-out start (module docstring) and the label as an
    action of the waypoint mode: (n, obs_size) and (n, 3) float32."""
    start = start_point(scenario)
    obs, actions = [], []
    for k in range(len(demos)):
        layout = demos.topology(k)
        slots = np.arange(len(layout))
        per_link = outage(
            scenario,
            start,
            layout,
            geometry=geometry,
            antennas=slots,
            method=REWARD_METHOD,
            rtol=REWARD_QUADRATURE_RTOL,
        ).per_link
        active = np.zeros(scenario.m_u, dtype=bool)
        active[slots] = True
        obs.append(
            full_observation(
                scenario, start, np.zeros(3), demos.sbs[k], active, per_link, start if with_target else None
            )
        )
        actions.append(normalised_position(scenario, demos.points[k]))
    return np.array(obs, dtype=np.float32), np.clip(np.array(actions), -1.0, 1.0).astype(np.float32)


__all__ = [
    "DEMO_FILE",
    "DEMO_SEED_BASE",
    "MIRRORS",
    "Demonstrations",
    "demonstration_seeds",
    "label",
    "load_or_label",
    "mirrored",
    "observations",
    "read",
    "save",
]
