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

Labelling 1000 topologies takes minutes, so it is incremental: the labels done so far are
written to ``demonstrations.partial.npz`` (atomically: a temporary file, then one
``os.replace``) every ``PARTIAL_EVERY_S`` seconds and when the labelling stops on Ctrl-C
or an error. A new labelling in the same directory continues after the saved labels when
they are a prefix of its own (the same training seed, scenario and geometry; any count);
a partial file of another run is ignored (and replaced), one that cannot be read as the
partial labels thzcore writes raises a ValueError naming the file. The labels are
deterministic, so the resumed ones are those of an uninterrupted labelling bit for bit.
The partial file is removed once ``demonstrations.npz`` is written.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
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
PARTIAL_FILE = "demonstrations.partial.npz"
"""The labels done so far of an unfinished labelling (module docstring)."""
PARTIAL_EVERY_S = 10.0
"""Seconds between two saves of the partial labels (a save takes milliseconds)."""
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
    scenario: Scenario,
    seeds: list[int],
    geometry: Geometry = "exact3d",
    progress: bool = False,
    partial: str | Path | None = None,
) -> Demonstrations:
    """Labels the topology of every seed (module docstring); with ``partial`` (a file
    path), continues after the labels saved there and saves the labels done so far to it
    as it goes and when it stops (module docstring)."""
    from tqdm import tqdm

    n, m_u = len(seeds), scenario.m_u
    counts = np.zeros(n, dtype=np.int64)
    sbs = np.zeros((n, m_u, 2))
    points = np.zeros((n, 3))
    outages = np.zeros(n)
    demos = Demonstrations(np.asarray(seeds, dtype=np.int64), counts, sbs, points, outages)
    done = 0 if partial is None else _read_partial(Path(partial), demos, scenario, geometry)
    saved, saved_at = done, time.monotonic()
    start = start_point(scenario)
    try:
        for k in tqdm(range(done, n), desc="demonstrations", total=n, initial=done, leave=False, disable=not progress):
            layout = topology(scenario, int(seeds[k]))
            found = refine(scenario, layout, start, geometry=geometry)
            counts[k] = len(layout)
            sbs[k, : len(layout)] = layout
            points[k], outages[k] = found.point, found.outage
            done = k + 1
            if partial is not None and time.monotonic() - saved_at >= PARTIAL_EVERY_S:
                _save_partial(Path(partial), demos, done, scenario, geometry)
                saved, saved_at = done, time.monotonic()
    finally:  # Ctrl-C or an error: keep what is done
        if partial is not None and saved < done < n:
            _save_partial(Path(partial), demos, done, scenario, geometry)
    return demos


def _header(scenario: Scenario, geometry: Geometry) -> str:
    return json.dumps({"scenario": scenario.to_dict(), "geometry": geometry})


def _save_partial(path: Path, demos: Demonstrations, done: int, scenario: Scenario, geometry: Geometry) -> None:
    """The first ``done`` labels of ``demos``, written atomically to ``path``."""
    from .checkpoint import replace_atomically

    buf = io.BytesIO()
    arrays = {f.name: getattr(demos, f.name)[:done] for f in dataclasses.fields(demos)}
    np.savez(buf, header=np.array(_header(scenario, geometry)), **arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    replace_atomically(path, buf.getvalue())


def _read_partial(path: Path, demos: Demonstrations, scenario: Scenario, geometry: Geometry) -> int:
    """Copies the labels saved in ``path`` into ``demos`` when they are a prefix of its
    seeds on ``scenario`` and ``geometry`` (or its seeds a prefix of theirs); returns how
    many (0: no file, or the partial labels of another run). A file that is not such a
    record is a ValueError."""
    if not path.exists():
        return 0
    names = [f.name for f in dataclasses.fields(Demonstrations)]
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            saved = {name: np.array(z[name]) for name in names}
    except Exception as exc:  # a truncated zip, a missing array, a pickled object, bad JSON
        raise ValueError(
            f"{path}: not a partial labelling thzcore wrote ({type(exc).__name__}: {exc}); "
            "remove it to label from the first topology"
        ) from None
    if header != json.loads(_header(scenario, geometry)):
        return 0  # another scenario or geometry: not these labels
    k = len(saved["seeds"])
    n, m_u = len(demos), scenario.m_u
    shapes = {"seeds": (k,), "counts": (k,), "sbs": (k, m_u, 2), "points": (k, 3), "outages": (k,)}
    bad = [
        name for name in names if saved[name].shape != shapes[name] or saved[name].dtype != getattr(demos, name).dtype
    ]
    if bad or not np.all((saved["counts"] >= 1) & (saved["counts"] <= m_u)):
        raise ValueError(
            f"{path}: the partial labels are malformed ({', '.join(bad) or 'counts'}); "
            "remove it to label from the first topology"
        )
    k = min(k, n)  # a labelling of fewer topologies than saved uses the first ones
    if saved["seeds"][:k].tolist() != demos.seeds[:k].tolist():
        return 0  # another training seed: not these labels
    for name in names:
        getattr(demos, name)[:k] = saved[name][:k]
    return k


def save(path: str | Path, demos: Demonstrations, scenario: Scenario, geometry: Geometry) -> Path:
    path = Path(path)
    header = _header(scenario, geometry)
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
    (continuing after the partial labels saved there, if any) and saved there."""
    seeds = demonstration_seeds(seed, count)
    path = None if run_dir is None else Path(run_dir) / DEMO_FILE
    demos = None if path is None else read(path, scenario, seeds, geometry)
    if demos is None:
        partial = None if run_dir is None else Path(run_dir) / PARTIAL_FILE
        demos = label(scenario, seeds, geometry, progress, partial=partial)
        if path is not None and partial is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            save(path, demos, scenario, geometry)
            partial.unlink(missing_ok=True)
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
    "PARTIAL_EVERY_S",
    "PARTIAL_FILE",
    "Demonstrations",
    "demonstration_seeds",
    "label",
    "load_or_label",
    "mirrored",
    "observations",
    "read",
    "save",
]
