"""Power and array-size allocation on random topologies, and where the array size pays (issue 10).

For each of N seeded random topologies (the topology process's first draw from seed k,
docs/model.md#network-dynamics):

* the position-only oracle (``thzcore.optimum``, quadrature objective);
* at that point: the scenario as given (N = 20, 10 mW), power only, size only, both;
* the jointly optimised hover point (``thzcore.joint.joint_optimum``);

every max outage re-evaluated by the quadrature at its default tolerance (1e-3). QoS
counts the topologies that meet ``P_out < P_out,th`` only with the allocation. Then a
design-space figure: the best array size of one link alone against the pointing jitter
sigma_theta and the link distance, with the paper's N = 20 marked.

Writes ``OUT/allocation.json`` (after every topology: a rerun resumes), ``OUT/allocation.md``
and ``OUT/allocation_design_space.png``, and copies them to ``docs/results/`` and
``docs/figures/`` with ``--docs``. ``python scripts/allocation_study.py --docs`` regenerates
the README's numbers (about 30 minutes on the 2-core machine, mostly the joint searches).
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

import thzcore
from thzcore.allocate import Allocation
from thzcore.joint import DEFAULT_JOINT_GRID_XY, DEFAULT_JOINT_GRID_Z, joint_optimum
from thzcore.topology import TopologyProcess

ROOT = Path(__file__).resolve().parents[1]
SIGMAS_DEG = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
DISTANCES_M = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0, 210.0, 240.0)
DESIGN_SIZES = tuple(range(4, 65))
"""Sizes of the design-space figure: wider than the default 8..32 so that the trend is not cut off."""
DESIGN_ELEVATION_DEG = 60.0


def final_max(sc: thzcore.Scenario, a: Allocation, uav: np.ndarray, sbs: np.ndarray) -> float:
    """The allocation's max outage by the quadrature at its default tolerance."""
    return float(thzcore.outage(a.scenario(sc), uav, sbs, method="quadrature").max)


def one_topology(sc: thzcore.Scenario, k: int, grid_xy: int, grid_z: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    sbs = TopologyProcess(sc, np.random.default_rng(k)).active_positions
    oracle = thzcore.optimum(sc, sbs, method="quadrature")
    point = oracle.point
    fixed = float(thzcore.outage(sc, point, sbs, method="quadrature").max)
    levers = {"power": (True, False), "size": (False, True), "joint": (True, True)}
    allocs = {name: thzcore.allocate(sc, point, sbs, power=p, size=s) for name, (p, s) in levers.items()}
    joint = joint_optimum(sc, sbs, grid_xy=grid_xy, grid_z=grid_z, position_only=oracle)
    row: dict[str, Any] = {
        "seed": k,
        "sbs": sbs.tolist(),
        "m_s": len(sbs),
        "oracle_point": point.tolist(),
        "fixed": fixed,
        **{name: final_max(sc, a, point, sbs) for name, a in allocs.items()},
        "joint_position": joint.max,
        "joint_point": joint.point.tolist(),
        "joint_position_n_uav": joint.allocation.n_uav.tolist(),
        "joint_position_pt_w": joint.allocation.pt_w.tolist(),
        "allocations": {
            name: {
                "pt_w": a.pt_w.tolist(),
                "n_uav": a.n_uav.tolist(),
                "lower_bound": a.lower_bound,
                "gap": a.gap,
                "certified": a.certified,
                "stop": a.stop,
                "evaluations": a.evaluations,
                "link_evaluations": a.link_evaluations,
                "wall_time_s": a.wall_time_s,
            }
            for name, a in allocs.items()
        },
        "joint_search": joint.search,
        "wall_s": time.perf_counter() - t0,
    }
    return row


def design_space(sc: thzcore.Scenario) -> dict[str, Any]:
    """Best size of one link alone (no interference, NLoS floor irrelevant to the size) at
    ``DESIGN_ELEVATION_DEG`` elevation, over the jitter and the distance."""
    one = sc.replace(m_u=1, m_s_min=1, m_d_max=0)
    best = np.zeros((len(DISTANCES_M), len(SIGMAS_DEG)), dtype=int)
    at_best = np.zeros_like(best, dtype=float)
    at_20 = np.zeros_like(at_best)
    e = np.radians(DESIGN_ELEVATION_DEG)
    for i, d in enumerate(DISTANCES_M):
        uav = np.array([75.0, 75.0, d * np.sin(e)])
        sbs = np.array([[75.0 + d * np.cos(e), 75.0]])
        for j, s in enumerate(SIGMAS_DEG):
            scj = one.replace(sigma_theta_deg=s)
            a = thzcore.allocate(scj, uav, sbs, power=False, size=True, sizes=DESIGN_SIZES)
            best[i, j] = int(a.n_uav[0])
            at_best[i, j] = a.max
            at_20[i, j] = thzcore.outage(scj, uav, sbs, method="quadrature", rtol=a.rtol).max
    return {
        "sigma_deg": list(SIGMAS_DEG),
        "distance_m": list(DISTANCES_M),
        "elevation_deg": DESIGN_ELEVATION_DEG,
        "sizes": [DESIGN_SIZES[0], DESIGN_SIZES[-1]],
        "best_n": best.tolist(),
        "outage_best": at_best.tolist(),
        "outage_n20": at_20.tolist(),
    }


def plot_design(ds: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sig, dist = np.array(ds["sigma_deg"]), np.array(ds["distance_m"])
    best = np.array(ds["best_n"])
    gain = np.array(ds["outage_n20"]) / np.maximum(np.array(ds["outage_best"]), 1e-12)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    im = ax.pcolormesh(sig, dist, best, shading="nearest", cmap="viridis")
    cs = ax.contour(sig, dist, best, levels=[20], colors="white", linewidths=2)
    ax.clabel(cs, fmt="N = 20", fontsize=8)
    for i in range(len(dist)):
        for j in range(len(sig)):
            ax.text(sig[j], dist[i], str(best[i, j]), ha="center", va="center", fontsize=7, color="w")
    ax.axvline(2.0, color="red", ls="--", lw=1)
    ax.set_xlabel("pointing jitter sigma_theta (deg)")
    ax.set_ylabel("link distance (m)")
    ax.set_title("best UAV array size N (one link, 10 mW)")
    fig.colorbar(im, ax=ax, label="N (elements per side)")
    ax = axes[1]
    im = ax.pcolormesh(sig, dist, np.log10(np.maximum(gain, 1.0)), shading="nearest", cmap="magma")
    ax.axvline(2.0, color="cyan", ls="--", lw=1)
    ax.set_xlabel("pointing jitter sigma_theta (deg)")
    ax.set_ylabel("link distance (m)")
    ax.set_title("outage at N = 20 / outage at the best N")
    fig.colorbar(im, ax=ax, label="log10 ratio")
    fig.suptitle(
        f"Design space at {ds['elevation_deg']:g} deg elevation, sizes {ds['sizes'][0]}-{ds['sizes'][1]}; "
        "dashed: the paper's sigma_theta = 2 deg",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(rows: list[dict[str, Any]], ds: dict[str, Any], th: float, meta: dict[str, Any]) -> str:
    cols = ["fixed", "power", "size", "joint", "joint_position"]
    lines = [
        "| topology | SBSs | fixed (N = 20, 10 mW) | power only | size only | power + size | joint position |"
        " sizes (joint position) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        vals = " | ".join(f"{r[c]:.4f}" for c in cols)
        lines.append(f"| {r['seed']} | {r['m_s']} | {vals} | {','.join(map(str, r['joint_position_n_uav']))} |")
    med = {c: float(np.median([r[c] for r in rows])) for c in cols}
    lines.append("| median | | " + " | ".join(f"{med[c]:.4f}" for c in cols) + " | |")
    ratio = {c: float(np.median([r[c] / r["fixed"] for r in rows])) for c in cols}
    lines.append("| median / fixed | | " + " | ".join(f"{ratio[c]:.3f}" for c in cols) + " | |")
    qos = {c: sum(r[c] < th for r in rows) for c in cols}
    only = sum((r["fixed"] >= th) and (min(r["joint"], r["joint_position"]) < th) for r in rows)
    lines += [
        "",
        f"QoS (max outage < P_out,th = {th:g}) met on: "
        + ", ".join(f"{c} {qos[c]}/{len(rows)}" for c in cols)
        + f"; only with the allocation: {only}.",
        "",
        f"Design space (one link alone, {ds['elevation_deg']:g} deg elevation): best N by sigma_theta (columns, deg) "
        "and distance (rows, m)",
        "",
        "| distance \\ sigma | " + " | ".join(f"{s:g}" for s in ds["sigma_deg"]) + " |",
        "|---|" + "---|" * len(ds["sigma_deg"]),
    ]
    for d, row in zip(ds["distance_m"], ds["best_n"], strict=True):
        lines.append(f"| {d:g} | " + " | ".join(str(v) for v in row) + " |")
    lines += ["", f"Generated by scripts/allocation_study.py ({json.dumps(meta)})."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--topologies", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--out", default="runs/allocation-study")
    ap.add_argument("--joint-grid-xy", type=int, default=DEFAULT_JOINT_GRID_XY)
    ap.add_argument("--joint-grid-z", type=int, default=DEFAULT_JOINT_GRID_Z)
    ap.add_argument("--docs", action="store_true", help="copy the outputs to docs/results and docs/figures")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    store = out / "allocation.json"
    sc = thzcore.Scenario()
    meta = {"topologies": args.topologies, "first_seed": args.first_seed, "joint_grid": [args.joint_grid_xy] * 2}
    meta["joint_grid"].append(args.joint_grid_z)
    state: dict[str, Any] = {"meta": meta, "rows": []}
    if store.exists():
        old = json.loads(store.read_text())
        if old.get("meta") == meta:
            state = old  # resume: the rows already computed are kept
    done = {r["seed"] for r in state["rows"]}
    for k in range(args.first_seed, args.first_seed + args.topologies):
        if k in done:
            continue
        r = one_topology(sc, k, args.joint_grid_xy, args.joint_grid_z)
        state["rows"].append(r)
        tmp = store.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(state, indent=1))
        tmp.replace(store)  # atomic: an interrupted run loses at most the topology in progress
        print(
            f"topology {k}: {r['m_s']} SBSs, fixed {r['fixed']:.4f}, power {r['power']:.4f}, size {r['size']:.4f}, "
            f"both {r['joint']:.4f}, joint position {r['joint_position']:.4f} ({r['wall_s']:.0f} s)",
            flush=True,
        )
    if "design_space" not in state:
        state["design_space"] = design_space(sc)
        store.write_text(json.dumps(state, indent=1))
    rows = sorted(state["rows"], key=lambda r: r["seed"])
    (out / "allocation.md").write_text(markdown(rows, state["design_space"], sc.p_out_th, meta))
    plot_design(state["design_space"], out / "allocation_design_space.png")
    print((out / "allocation.md").read_text())
    if args.docs:
        (ROOT / "docs" / "results").mkdir(parents=True, exist_ok=True)
        (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
        shutil.copy(store, ROOT / "docs" / "results" / "allocation.json")
        shutil.copy(out / "allocation.md", ROOT / "docs" / "results" / "allocation.md")
        shutil.copy(out / "allocation_design_space.png", ROOT / "docs" / "figures" / "allocation_design_space.png")


if __name__ == "__main__":
    main()
