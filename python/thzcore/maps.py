"""Network outage over grids of UAV positions: evaluation in chunks, outage maps, altitude profiles.

Every grid point is evaluated by ``thzcore.outage_many`` with one seed, so all
points see the same fluctuation draws (common random numbers) and the chunking
does not change any number. matplotlib is imported only inside the plotting
functions, so importing this module stays light.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ._arrays import as_float_array
from ._checks import check_int
from .channel import DEFAULT_GEOMETRY, Geometry
from .outage import DEFAULT_METHOD, P_FLOOR, Method, outage_many
from .plots import pyplot
from .scenario import Scenario

DEFAULT_CHUNK = 2048
"""UAV positions per ``outage_many`` call (one progress-bar tick)."""

PathLike = str | Path


@dataclasses.dataclass(frozen=True)
class PointsEvaluation:
    """Outage at K UAV positions: ``per_link``/``stderr`` (K, M_s); ``max``/``max_stderr`` (K,)."""

    positions: np.ndarray
    per_link: np.ndarray
    stderr: np.ndarray
    samples: int
    seed: int
    geometry: str

    @property
    def max(self) -> np.ndarray:
        """Network outage max_i P_out,i at every position."""
        return np.asarray(np.max(self.per_link, axis=1), dtype=np.float64)

    @property
    def max_stderr(self) -> np.ndarray:
        """Standard error of the worst link at every position."""
        worst = np.argmax(self.per_link, axis=1)
        return np.asarray(np.take_along_axis(self.stderr, worst[:, None], axis=1)[:, 0], dtype=np.float64)


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    """A tqdm bar on stderr, or None when disabled or tqdm is not installed."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is an optional extra; the numbers do not depend on it
        return None
    return tqdm(total=total, desc=desc, unit="pt", leave=False)


def evaluate_points(
    scenario: Scenario,
    positions: npt.ArrayLike,
    sbs: npt.ArrayLike,
    samples: int,
    seed: int,
    geometry: Geometry = DEFAULT_GEOMETRY,
    chunk: int = DEFAULT_CHUNK,
    progress: bool = False,
    desc: str = "outage",
    method: Method = DEFAULT_METHOD,
) -> PointsEvaluation:
    """Outage at every row of ``positions`` (K, 3), m, in chunks of ``chunk`` positions.

    Each chunk is one parallel ``outage_many`` call with the same ``seed`` (and
    ``method``: "mc" or the deterministic "quadrature", which ignores ``samples``
    and ``seed``), so the result equals a single call over all positions, bit for bit.
    """
    pos = as_float_array("positions", positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise ValueError(f"positions must have shape (K, 3) with K >= 1, got {pos.shape}")
    chunk = check_int("chunk", chunk, 1, 10**9)
    bar = _progress_bar(len(pos), progress and len(pos) > chunk, desc)
    per_link, stderr = [], []
    used_samples = 0
    try:
        for start in range(0, len(pos), chunk):
            batch = outage_many(scenario, pos[start : start + chunk], sbs, samples, seed, geometry, method=method)
            per_link.append(batch.per_link)
            stderr.append(batch.stderr)
            used_samples = batch.samples
            if bar is not None:
                bar.update(len(batch.per_link))
    finally:
        if bar is not None:
            bar.close()
    return PointsEvaluation(
        positions=pos,
        per_link=np.concatenate(per_link),
        stderr=np.concatenate(stderr),
        samples=used_samples,
        seed=int(seed),
        geometry=geometry,
    )


def check_altitude(scenario: Scenario, z: float, name: str = "z") -> float:
    """``z`` as a float inside the feasible altitudes ``[h_min, h_max]``; ValueError otherwise."""
    z = float(z)
    if not (math.isfinite(z) and scenario.h_min <= z <= scenario.h_max):
        raise ValueError(
            f"{name} = {z!r} is out of range: allowed [h_min, h_max] = [{scenario.h_min:g}, {scenario.h_max:g}] m"
        )
    return z


def altitude_grid(scenario: Scenario, nz: int) -> np.ndarray:
    """``nz`` altitudes evenly spaced over ``[h_min, h_max]`` (both ends included), m."""
    nz = check_int("nz", nz, 1, 100_000)
    if nz == 1:
        return np.array([0.5 * (scenario.h_min + scenario.h_max)])
    return np.linspace(scenario.h_min, scenario.h_max, nz)


def area_grid(scenario: Scenario, n: int) -> np.ndarray:
    """``n`` coordinates evenly spaced over ``[0, W]`` (both edges included), m."""
    n = check_int("nx", n, 2, 100_000)
    return np.linspace(0.0, scenario.area_m, n)


@dataclasses.dataclass(frozen=True)
class OutageMap:
    """Network outage ``max_i P_out,i`` over an x-y grid; arrays indexed ``[iy, ix]``."""

    xs: np.ndarray
    """Grid x coordinates, m (nx,)."""
    ys: np.ndarray
    """Grid y coordinates, m (ny,)."""
    zs: np.ndarray
    """Altitudes tried per cell, m: one value for a fixed-altitude map."""
    max: np.ndarray
    """Network outage per cell at its altitude (ny, nx)."""
    max_stderr: np.ndarray
    """Standard error of the worst link per cell (ny, nx)."""
    best_z: np.ndarray
    """Altitude of each cell's value, m (ny, nx): the fixed z, or the best of ``zs``."""
    per_link: np.ndarray
    """Per-link outage at each cell's altitude (ny, nx, M_s)."""
    sbs: np.ndarray
    samples: int
    seed: int
    geometry: str
    scenario: dict[str, Any]

    @property
    def mode(self) -> str:
        """``"fixed"`` (one altitude) or ``"best-z"`` (best altitude per cell)."""
        return "fixed" if len(self.zs) == 1 else "best-z"

    def optimum_cell(self) -> dict[str, Any]:
        """The grid cell with the lowest network outage (first one in row-major order on ties)."""
        flat = int(np.argmin(self.max))
        iy, ix = np.unravel_index(flat, self.max.shape)
        return {
            "ix": int(ix),
            "iy": int(iy),
            "point": [float(self.xs[ix]), float(self.ys[iy]), float(self.best_z[iy, ix])],
            "max": float(self.max[iy, ix]),
            "max_stderr": float(self.max_stderr[iy, ix]),
        }

    def save_npz(self, path: PathLike) -> Path:
        """Writes every array plus the settings (scenario as a JSON string) to ``path``."""
        path = Path(path)
        np.savez(
            path,
            xs=self.xs,
            ys=self.ys,
            zs=self.zs,
            max=self.max,
            max_stderr=self.max_stderr,
            best_z=self.best_z,
            per_link=self.per_link,
            sbs=self.sbs,
            samples=self.samples,
            seed=self.seed,
            geometry=self.geometry,
            scenario_json=json.dumps(self.scenario),
        )
        return path

    def save_csv(self, path: PathLike) -> Path:
        """One row per cell: x, y, z, max_outage, max_stderr, then one column per link."""
        path = Path(path)
        m = self.per_link.shape[2]
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["x", "y", "z", "max_outage", "max_stderr"] + [f"p_out_{i}" for i in range(m)])
            for iy, y in enumerate(self.ys):
                for ix, x in enumerate(self.xs):
                    w.writerow(
                        [
                            repr(float(x)),
                            repr(float(y)),
                            repr(float(self.best_z[iy, ix])),
                            repr(float(self.max[iy, ix])),
                            repr(float(self.max_stderr[iy, ix])),
                        ]
                        + [repr(float(v)) for v in self.per_link[iy, ix]]
                    )
        return path

    def plot(self, path: PathLike, optimum_point: Sequence[float] | None = None, title: str = "") -> Path:
        """PNG heat map of the network outage on a log colour scale, SBSs and optima marked.

        The grid's best cell is always marked; ``optimum_point`` (x, y, z), e.g. from
        ``thzcore.optimum``, is marked too when given. Values below ``P_FLOOR`` are
        drawn at the floor (the saved arrays keep the raw values).
        """
        plt = pyplot()
        from matplotlib.colors import LogNorm

        vals = np.maximum(self.max, P_FLOOR)
        fig, ax = plt.subplots(figsize=(6.4, 5.4))
        try:
            vmin, vmax = float(vals.min()), float(vals.max())
            if vmax <= vmin:  # a flat map still needs a valid log range
                vmax = vmin * 1.01
            mesh = ax.pcolormesh(
                self.xs, self.ys, vals, shading="nearest", cmap="viridis", norm=LogNorm(vmin=vmin, vmax=vmax)
            )
            label = "network outage max_i P_out,i"
            fig.colorbar(mesh, ax=ax, label=label + (" (best z per cell)" if self.mode == "best-z" else ""))
            ax.scatter(
                self.sbs[:, 0], self.sbs[:, 1], marker="^", s=70, c="red", edgecolors="white", label="SBS", zorder=3
            )
            cell = self.optimum_cell()
            ax.scatter(
                [cell["point"][0]],
                [cell["point"][1]],
                marker="x",
                s=90,
                c="white",
                linewidths=2.5,
                label=f"best cell: {cell['max']:.3g} at z={cell['point'][2]:.0f} m",
                zorder=4,
            )
            if optimum_point is not None:
                ax.scatter(
                    [optimum_point[0]],
                    [optimum_point[1]],
                    marker="*",
                    s=180,
                    c="gold",
                    edgecolors="black",
                    label=f"optimum (z={optimum_point[2]:.1f} m)",
                    zorder=5,
                )
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_aspect("equal")
            z_text = f"z = {self.zs[0]:g} m" if self.mode == "fixed" else f"best of {len(self.zs)} altitudes"
            ax.set_title(title or f"outage map, {z_text}, {self.samples} draws, seed {self.seed}")
            ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
            fig.tight_layout()
            fig.savefig(path, dpi=120)
        finally:
            plt.close(fig)
        return Path(path)


def outage_map(
    scenario: Scenario,
    sbs: npt.ArrayLike,
    z: float | None = None,
    nx: int = 31,
    nz: int = 11,
    samples: int = 4096,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    chunk: int = DEFAULT_CHUNK,
    progress: bool = False,
    method: Method = DEFAULT_METHOD,
) -> OutageMap:
    """Network outage over an ``nx`` x ``nx`` grid covering the area ``[0, W]^2``.

    ``z`` given: every cell at that altitude (must lie in ``[h_min, h_max]``).
    ``z=None``: each cell takes the best of ``nz`` altitudes spread over
    ``[h_min, h_max]`` (the value and its altitude are kept).
    """
    sbs_arr = as_float_array("sbs", sbs)
    xs = area_grid(scenario, nx)
    zs = np.array([check_altitude(scenario, z)]) if z is not None else altitude_grid(scenario, nz)
    gy, gx, gz = np.meshgrid(xs, xs, zs, indexing="ij")  # [iy, ix, iz]
    positions = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    ev = evaluate_points(
        scenario, positions, sbs_arr, samples, seed, geometry, chunk, progress, "outage map", method=method
    )
    m = ev.per_link.shape[1]
    shape = (len(xs), len(xs), len(zs))
    net = ev.max.reshape(shape)
    best = np.argmin(net, axis=2)  # lowest altitude index on ties

    def take(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a.reshape(shape), best[..., None], axis=2)[..., 0]

    per_link = np.stack([take(ev.per_link[:, i]) for i in range(m)], axis=-1)
    return OutageMap(
        xs=xs,
        ys=xs.copy(),
        zs=zs,
        max=take(ev.max),
        max_stderr=take(ev.max_stderr),
        best_z=zs[best],
        per_link=per_link,
        sbs=sbs_arr,
        samples=ev.samples,
        seed=ev.seed,
        geometry=geometry,
        scenario=scenario.to_dict(),
    )


@dataclasses.dataclass(frozen=True)
class AltitudeProfile:
    """Network outage versus altitude above one ground point."""

    xy: tuple[Any, ...]
    zs: np.ndarray
    max: np.ndarray
    max_stderr: np.ndarray
    per_link: np.ndarray
    """(nz, M_s)."""
    samples: int
    seed: int
    geometry: str

    def best(self) -> dict[str, Any]:
        k = int(np.argmin(self.max))
        return {"z": float(self.zs[k]), "max": float(self.max[k]), "max_stderr": float(self.max_stderr[k])}

    def save_csv(self, path: PathLike) -> Path:
        path = Path(path)
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["z", "max_outage", "max_stderr"] + [f"p_out_{i}" for i in range(self.per_link.shape[1])])
            for k, z in enumerate(self.zs):
                w.writerow(
                    [repr(float(z)), repr(float(self.max[k])), repr(float(self.max_stderr[k]))]
                    + [repr(float(v)) for v in self.per_link[k]]
                )
        return path

    def plot(self, path: PathLike) -> Path:
        """PNG of the network outage and every link's outage versus altitude (log y axis)."""
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        try:

            def floor(a: np.ndarray) -> np.ndarray:  # the log axis; the CSV keeps the raw values
                return np.asarray(np.maximum(a, P_FLOOR), dtype=np.float64)

            # The network curve goes underneath, so the worst link stays visible on top of it.
            ax.plot(self.zs, floor(self.max), "-", color="0.25", lw=4, alpha=0.45, label="max (network)")
            for i in range(self.per_link.shape[1]):
                ax.plot(self.zs, floor(self.per_link[:, i]), lw=1.0, label=f"link {i}")
            b = self.best()
            ax.axvline(b["z"], color="gray", ls="--", lw=1, label=f"best z = {b['z']:.1f} m")
            ax.set_yscale("log")
            ax.set_xlabel("UAV altitude z [m]")
            ax.set_ylabel("outage probability")
            ax.set_title(
                f"altitude profile above ({self.xy[0]:g}, {self.xy[1]:g}) m, {self.samples} draws, seed {self.seed}",
                fontsize=9,
            )
            ax.legend(fontsize=7, ncol=2)
            ax.grid(True, which="both", alpha=0.3)
            fig.tight_layout()
            fig.savefig(path, dpi=120)
        finally:
            plt.close(fig)
        return Path(path)


def altitude_profile(
    scenario: Scenario,
    sbs: npt.ArrayLike,
    xy: Sequence[float],
    nz: int = 101,
    samples: int = 4096,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    method: Method = DEFAULT_METHOD,
) -> AltitudeProfile:
    """Outage at ``nz`` altitudes over ``[h_min, h_max]`` above the ground point ``xy`` (m)."""
    xy_arr = as_float_array("xy", xy)
    if xy_arr.shape != (2,) or not np.all(np.isfinite(xy_arr)):
        raise ValueError(f"xy must be two finite coordinates (x, y) in m, got {xy!r}")
    x, y = float(xy_arr[0]), float(xy_arr[1])
    zs = altitude_grid(scenario, nz)
    positions = np.column_stack([np.full_like(zs, x), np.full_like(zs, y), zs])
    ev = evaluate_points(scenario, positions, sbs, samples, seed, geometry, method=method)
    return AltitudeProfile(
        xy=(x, y),
        zs=zs,
        max=ev.max,
        max_stderr=ev.max_stderr,
        per_link=ev.per_link,
        samples=ev.samples,
        seed=ev.seed,
        geometry=geometry,
    )
