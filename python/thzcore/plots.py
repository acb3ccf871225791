"""The figures of the paper, reproduced (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ._arrays import FloatArray
from ._extras import require
from .scenario import Scenario


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only Agg backend (no display needed); the ``plot`` extra."""
    require("matplotlib", "plot").use("Agg", force=True)
    return require("matplotlib.pyplot", "plot")


def moving_average(values: npt.ArrayLike, window: int) -> FloatArray:
    """Trailing mean over the last ``window`` values (fewer at the start)."""
    v = np.asarray(values, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(v)])
    k = np.arange(1, len(v) + 1)
    lo = np.maximum(0, k - window)
    return np.asarray((c[k] - c[lo]) / (k - lo), dtype=np.float64)


def plot_rewards(rewards: Sequence[float], path: Path, window: int = 40, title: str = "") -> Path:
    """Paper Fig. 2: episode reward and its ``window``-episode moving average."""
    plt = pyplot()
    r = np.asarray(rewards, dtype=float)
    ep = np.arange(1, len(r) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(ep, r, lw=0.8, color="tab:blue", alpha=0.6, label="episode reward")
    ax.plot(ep, moving_average(r, window), lw=2.0, color="tab:red", label=f"{window}-episode average")
    ax.set_xlabel("episode")
    ax.set_ylabel(r"episode reward $\sum_t -\ln P_{out}$")
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_trajectory_3d(
    scenario: Scenario,
    sbs: np.ndarray,
    positions: np.ndarray,
    path: Path,
    optimum: np.ndarray | None = None,
    waypoints: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """Paper Fig. 3: the flown trajectory with the SBSs, start, end and the oracle optimum."""
    plt = pyplot()
    fig = plt.figure(figsize=(6.4, 5.2), dpi=120)
    ax = fig.add_subplot(projection="3d")
    sbs = np.asarray(sbs)
    ax.scatter(sbs[:, 0], sbs[:, 1], np.zeros(len(sbs)), marker="^", s=60, color="tab:green", label="SBS")
    for k, (x, y) in enumerate(sbs):
        ax.text(x, y, 0.0, f" {k}", fontsize=8)
    p = np.asarray(positions)
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", lw=1.8, label="trajectory")
    if waypoints is not None:
        w = np.asarray(waypoints)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], s=10, color="tab:blue", alpha=0.6)
    ax.scatter(*p[0], s=60, color="black", marker="o", label="start")
    ax.scatter(*p[-1], s=80, color="tab:red", marker="X", label="end")
    if optimum is not None:
        ax.scatter(*np.asarray(optimum), s=120, color="gold", edgecolor="black", marker="*", label="oracle optimum")
    side = scenario.area_m
    ax.set_xlim(0, side)
    ax.set_ylim(0, side)
    ax.set_zlim(0, scenario.h_max)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_outage_vs_time(series: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """Paper Fig. 4: max outage vs time along the trajectory, one curve per topology.

    Each entry: ``times`` (s), ``outage`` (network max outage), ``label`` and
    optionally ``oracle`` (the optimum's outage, drawn dashed in the same colour).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for k, s in enumerate(series):
        color = f"C{k}"
        ax.plot(s["times"], s["outage"], color=color, lw=1.8, label=s.get("label", f"topology {k + 1}"))
        if s.get("oracle") is not None:
            ax.axhline(s["oracle"], color=color, ls="--", lw=1.0)
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"$\max_i P_{out,i}$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, title="dashed: oracle optimum", title_fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_dynamic_flights(panels: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """Paper Fig. 4 in the dynamic setting: network max outage against time across the
    topology changes, one curve per pilot, one panel per seed.

    Each panel: ``seed``, ``change_times`` (s, drawn as vertical lines) and ``flights``,
    a list of ``{"name", "times", "outage"}`` (the same names in every panel).
    """
    plt = pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.2, 2.6 * len(panels)), dpi=120, sharex=False, squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for k, f in enumerate(panel["flights"]):
            style = "--" if "oracle" in f["name"] else "-"
            ax.plot(f["times"], f["outage"], style, color=f"C{k}", lw=1.4, label=f["name"])
        for t in panel.get("change_times", []):
            ax.axvline(t, color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        ax.set_ylabel(r"$\max_i P_{out,i}$")
        ax.grid(alpha=0.3, which="both")
        ax.set_title(f"seed {panel['seed']}", fontsize=9)
    axes[-1, 0].set_xlabel("time (s); dotted: topology changes")
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
