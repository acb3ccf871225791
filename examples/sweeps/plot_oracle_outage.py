"""The figure of the study ``oracle_outage_n_sigma.toml``: the oracle's network outage
(median over the topologies, with the interquartile range) against the array size N and
the orientation fluctuation sigma_theta; the paper's N = 20, sigma = 2 deg marked.

Run: ``python examples/sweeps/plot_oracle_outage.py [TABLE.parquet] [--out FIGURE.png]``.
Also prints the medians as a Markdown table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pyarrow.parquet as pq
from matplotlib.colors import LogNorm

HERE = Path(__file__).resolve().parent
PAPER = (20, 2.0)
FLOOR = 1e-6
"""Outages below this are drawn at it (a log scale has no 0); the table keeps the raw values."""


def medians(table_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    t = pq.read_table(table_path, columns=["scenario.n_uav", "scenario.sigma_theta_deg", "max", "error"])
    rows = [r for r in t.to_pylist() if r["error"] is None]
    ns = np.array(sorted({r["scenario.n_uav"] for r in rows}))
    sigmas = np.array(sorted({r["scenario.sigma_theta_deg"] for r in rows}))
    med = np.full((len(sigmas), len(ns)), np.nan)
    q25, q75 = med.copy(), med.copy()
    counts = set()
    for i, s in enumerate(sigmas):
        for j, n in enumerate(ns):
            v = [r["max"] for r in rows if r["scenario.n_uav"] == n and r["scenario.sigma_theta_deg"] == s]
            if v:
                med[i, j], q25[i, j], q75[i, j] = np.median(v), np.quantile(v, 0.25), np.quantile(v, 0.75)
                counts.add(len(v))
    if len(counts) != 1:
        raise SystemExit(f"{table_path}: unequal topology counts per grid point {sorted(counts)}: is the sweep done?")
    return ns, sigmas, med, q25, q75, counts.pop()


def plot(table_path: Path, out: Path, p_out_th: float = 0.1) -> str:
    ns, sigmas, med, q25, q75, count = medians(table_path)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12.5, 4.8), gridspec_kw={"width_ratios": [1, 1.15]})
    vals = np.maximum(med, FLOOR)
    # Categorical axes: one cell per grid value, however the values are spaced.
    mesh = ax0.pcolormesh(vals, cmap="viridis", norm=LogNorm(vmin=vals.min(), vmax=1.0))
    fig.colorbar(mesh, ax=ax0, label="median oracle outage max_i P_out,i")
    for i in range(len(sigmas)):
        for j in range(len(ns)):
            met = med[i, j] < p_out_th
            ax0.text(
                j + 0.5,
                i + 0.5,
                f"{med[i, j]:.2g}",
                ha="center",
                va="center",
                fontsize=8,
                fontweight="bold" if met else "normal",
                color="white" if vals[i, j] < 0.05 else "black",
            )
    pi, pj = list(sigmas).index(PAPER[1]), list(ns).index(PAPER[0])
    ax0.add_patch(plt.Rectangle((pj, pi), 1, 1, fill=False, ec="red", lw=2.5, label="paper: N = 20, sigma = 2 deg"))
    ax0.set_xticks(np.arange(len(ns)) + 0.5, [str(n) for n in ns])
    ax0.set_yticks(np.arange(len(sigmas)) + 0.5, [f"{s:g}" for s in sigmas])
    ax0.set_xlabel("array size N (N x N elements, UAV and SBS)")
    ax0.set_ylabel("sigma_theta [deg]")
    ax0.set_title(f"median over {count} topologies (bold: below P_out,th = {p_out_th:g})", fontsize=10)
    ax0.legend(loc="upper left", bbox_to_anchor=(0.0, -0.12), fontsize=8, frameon=False)

    colors = plt.cm.plasma(np.linspace(0, 0.85, len(sigmas)))
    for i, s in enumerate(sigmas):
        ax1.plot(ns, np.maximum(med[i], FLOOR), "o-", color=colors[i], label=f"sigma = {s:g} deg")
        ax1.fill_between(ns, np.maximum(q25[i], FLOOR), np.maximum(q75[i], FLOOR), color=colors[i], alpha=0.15)
    ax1.plot(PAPER[0], med[pi, pj], marker="*", ms=18, color="red", zorder=5, label=f"paper point: {med[pi, pj]:.3f}")
    ax1.axhline(p_out_th, color="0.4", ls="--", lw=1, label=f"P_out,th = {p_out_th:g}")
    ax1.set_yscale("log")
    ax1.set_xticks(ns)
    ax1.set_xlabel("array size N")
    ax1.set_ylabel("oracle outage (median, band: 25-75 %)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8, loc="lower left")
    fig.suptitle("Best hover point's network outage vs array size and UAV vibration", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)

    lines = ["| sigma_theta \\ N | " + " | ".join(str(n) for n in ns) + " |", "|---" * (len(ns) + 1) + "|"]
    for i, s in enumerate(sigmas):
        lines.append(f"| {s:g} deg | " + " | ".join(f"{v:.3g}" for v in med[i]) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("table", nargs="?", default=str(HERE / "oracle_outage_n_sigma.parquet"))
    ap.add_argument("--out", default=str(HERE / "oracle_outage_n_sigma.png"))
    args = ap.parse_args()
    print(plot(Path(args.table), Path(args.out)))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
