"""Training data of the learned hover value (:mod:`thzcore.hover_value`): per-link
outages of the core's deterministic quadrature at many hover points of many training
topologies.

* **Topologies**: the initial draw (``thzcore.evaluation.topology``) from the
  demonstrations' seeds (:func:`thzcore.train.demonstrations.demonstration_seeds`: 2e9 +
  1e6 seed + k), disjoint from every evaluation seed and from the training copies.
* **Points** per topology, in two rounds of one batched core call each: ``spread`` of
  them uniform in the box, ``spread`` above the SBSs (a random SBS, 0-10 m off it
  horizontally, uniform altitude) and ``spread`` around the SBS centroid (15 m
  horizontally, uniform altitude); then ``focus`` around the best point of that round
  (Gaussian, 2 m and 6 m std in each axis), where the argmin is decided.
* **Outage**: ``thzcore.outage_many(..., method="quadrature", rtol=1e-2)``, per link.
  Deterministic: the data is a function of the seeds.

The 4 exact mirrors of the square (:data:`thzcore.train.demonstrations.MIRRORS`) are
applied by the fit, not stored. The data is saved in the run directory
(``hover_values.npz``) every ``SAVE_EVERY`` topologies and resumed from there.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..channel import Geometry
from ..evaluation import topology
from ..outage import outage_many
from ..scenario import Scenario
from .demonstrations import demonstration_seeds

DATA_FILE = "hover_values.npz"
DATA_RTOL = 1e-2
SAVE_EVERY = 50
POINT_SEED = 7
"""Mixed with the topology seed for the points' generator."""


@dataclasses.dataclass(frozen=True)
class HoverData:
    """Per topology ``t``: ``sbs`` (T, m_u, 2) m in slots ``0..counts-1`` (zeros after);
    per point ``k``: its topology ``topo`` (K,), ``points`` (K, 3) m and the per-link
    outages ``per_link`` (K, m_u) in slot order (zeros after the topology's count)."""

    seeds: np.ndarray
    counts: np.ndarray
    sbs: np.ndarray
    topo: np.ndarray
    points: np.ndarray
    per_link: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def topology_points(
    scenario: Scenario, sbs: np.ndarray, seed: int, spread: int, focus: int, geometry: Geometry
) -> tuple[np.ndarray, np.ndarray]:
    """The points (n, 3) and per-link outages (n, M) of one topology (module docstring)."""
    rng = np.random.default_rng([POINT_SEED, int(seed)])
    w, h_lo, h_hi = scenario.area_m, scenario.h_min, scenario.h_max
    lo, hi = np.array([0.0, 0.0, h_lo]), np.array([w, w, h_hi])

    def alt(n: int) -> np.ndarray:
        return rng.uniform(h_lo, h_hi, n)

    uniform = np.column_stack([rng.uniform(0, w, (spread, 2)), alt(spread)])
    near = sbs[rng.integers(0, len(sbs), spread)]
    radius, angle = 10.0 * np.sqrt(rng.uniform(0, 1, spread)), rng.uniform(0, 2 * np.pi, spread)
    above = np.column_stack([near + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]), alt(spread)])
    centre = np.column_stack([sbs.mean(axis=0) + rng.normal(0, 15.0, (spread, 2)), alt(spread)])
    first = np.clip(np.concatenate([uniform, above, centre]), lo, hi)
    out1 = outage_many(scenario, first, sbs, geometry=geometry, method="quadrature", rtol=DATA_RTOL).per_link
    best = first[int(np.argmin(out1.max(axis=1)))]
    scale = np.where(np.arange(focus)[:, None] < focus // 2, 2.0, 6.0)
    second = np.clip(best + scale * rng.normal(0, 1, (focus, 3)), lo, hi)
    out2 = outage_many(scenario, second, sbs, geometry=geometry, method="quadrature", rtol=DATA_RTOL).per_link
    return np.concatenate([first, second]), np.concatenate([out1, out2])


def _header(scenario: Scenario, geometry: Geometry, spread: int, focus: int) -> str:
    return json.dumps({"scenario": scenario.to_dict(), "geometry": geometry, "spread": spread, "focus": focus})


def save(path: Path, data: HoverData, header: str) -> None:
    tmp = path.with_name("tmp-" + path.name)
    with open(tmp, "wb") as fh:
        np.savez(fh, header=np.array(header), **{f.name: getattr(data, f.name) for f in dataclasses.fields(data)})
    tmp.replace(path)


def _read(path: Path, header: str, seeds: list[int]) -> HoverData | None:
    """The saved data if it is a prefix of ``seeds`` with the same header (else None)."""
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as z:
        if str(z["header"]) != header:
            return None
        saved = z["seeds"].tolist()
        if saved != [int(s) for s in seeds[: len(saved)]]:
            return None
        return HoverData(**{f.name: np.array(z[f.name]) for f in dataclasses.fields(HoverData)})


def generate(
    scenario: Scenario,
    seed: int,
    topologies: int,
    spread: int,
    focus: int,
    geometry: Geometry = "exact3d",
    run_dir: Path | None = None,
    progress: bool = False,
) -> HoverData:
    """The data of training seed ``seed`` (module docstring), resumed from and saved to
    ``run_dir / DATA_FILE``; the result depends on the seeds only, not on where it
    was interrupted."""
    from tqdm import tqdm

    seeds = demonstration_seeds(seed, topologies)
    header = _header(scenario, geometry, spread, focus)
    path = None if run_dir is None else Path(run_dir) / DATA_FILE
    m_u = scenario.m_u
    done = None if path is None else _read(path, header, seeds)
    parts: dict[str, list[np.ndarray]] = {f.name: [] for f in dataclasses.fields(HoverData)}
    if done is not None:
        for f in dataclasses.fields(HoverData):
            parts[f.name].append(getattr(done, f.name))
    start = 0 if done is None else len(done.seeds)

    def collected() -> HoverData:
        empty = {
            "seeds": np.zeros(0, np.int64),
            "counts": np.zeros(0, np.int64),
            "sbs": np.zeros((0, m_u, 2)),
            "topo": np.zeros(0, np.int64),
            "points": np.zeros((0, 3)),
            "per_link": np.zeros((0, m_u)),
        }
        return HoverData(**{k: np.concatenate(v) if v else empty[k] for k, v in parts.items()})

    for t in tqdm(
        range(start, len(seeds)),
        desc="hover values",
        disable=not progress,
        leave=False,
        initial=start,
        total=len(seeds),
    ):
        layout = topology(scenario, seeds[t])
        pts, per = topology_points(scenario, layout, seeds[t], spread, focus, geometry)
        slots = np.zeros((1, m_u, 2))
        slots[0, : len(layout)] = layout
        padded = np.zeros((len(pts), m_u))
        padded[:, : len(layout)] = per
        parts["seeds"].append(np.array([seeds[t]], dtype=np.int64))
        parts["counts"].append(np.array([len(layout)], dtype=np.int64))
        parts["sbs"].append(slots)
        parts["topo"].append(np.full(len(pts), t, dtype=np.int64))
        parts["points"].append(pts)
        parts["per_link"].append(padded)
        if path is not None and ((t + 1) % SAVE_EVERY == 0 or t + 1 == len(seeds)):
            path.parent.mkdir(parents=True, exist_ok=True)
            save(path, collected(), header)
    return collected()


__all__ = ["DATA_FILE", "HoverData", "generate", "topology_points"]
