"""The ``rgb_array`` picture of an env: UAV, SBSs and the path so far, in 3-D.

Uses matplotlib's object API on an Agg canvas (no pyplot state, no display needed).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._extras import require
from ..scenario import Scenario


def render_scene(
    scenario: Scenario, path: np.ndarray, sbs: np.ndarray, width: int, height: int, title: str = ""
) -> np.ndarray:
    """An (height, width, 3) uint8 image.

    ``path``: (K, 3) UAV positions so far (m), the last one is the UAV now;
    ``sbs``: (M, 2) active SBS positions on the ground (m).
    """
    require("matplotlib", "plot")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas: Any = FigureCanvasAgg(fig)  # matplotlib leaves draw() and buffer_rgba() untyped
    ax = fig.add_subplot(projection="3d")
    w = scenario.area_m
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, w)
    ax.set_zlim(0.0, scenario.h_max)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    path = np.asarray(path, dtype=float).reshape(-1, 3)
    if len(sbs):
        ax.scatter(sbs[:, 0], sbs[:, 1], np.zeros(len(sbs)), marker="^", s=40, color="tab:blue", label="SBS")
        uav = path[-1]
        for s in sbs:  # the links the UAV serves
            ax.plot([uav[0], s[0]], [uav[1], s[1]], [uav[2], 0.0], color="tab:blue", lw=0.5, alpha=0.5)
    if len(path) > 1:
        ax.plot(path[:, 0], path[:, 1], path[:, 2], color="tab:orange", lw=1.2, label="path")
    ax.scatter([path[-1, 0]], [path[-1, 1]], [path[-1, 2]], marker="o", s=50, color="tab:red", label="UAV")
    ax.legend(loc="upper left", fontsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return image
