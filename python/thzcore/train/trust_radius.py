"""How far the UAV can move from a hover point before the network outage rises by a given
fraction: the size of the warm start's trust region, read from the model itself.

A learner anchored at a near-optimal hover point can only lose by moving, and what a
move costs depends on the topology: on a flat basin several metres cost nothing, next
to a ridge where two links tie, half a metre costs several per cent. So rather than one
distance (or one proximal weight) for every topology, :func:`trust_radius` measures, with
the core's deterministic outage (the quadrature, as the refinement's search), the
distance along each of the compass search's 26 directions at which the outage first
exceeds ``(1 + rise)`` times its value at the point, and returns the smallest: inside
that ball the outage stays within ``rise`` of the anchor's along every probed direction.
A doubling grid brackets the crossing, then bisection narrows every bracket to
``tol_m``, all directions in one core call per round.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..channel import Geometry
from ..optimum import _POLL_DIRECTIONS, _Objective
from ..scenario import Scenario

TRUST_RISE = 0.02
"""Fraction by which the outage may rise at the edge of the warm start's trust region.
The refined anchor is within 1.3 % of the oracle on all 50 held-out topologies (median
1.000, README "Issue 9's targets"), so an allowance of 2 % keeps a warm start within
about 1.013 x 1.02 = 1.033 of the oracle, inside the 5 % target with room for the
directions between the probed ones."""
TRUST_RADIUS_MAX_M = 8.0
"""The largest radius measured (m): past it the proximal term alone holds the actor
(the refinement's own initial step is 4 m)."""
TRUST_RADIUS_TOL_M = 0.02
"""Width (m) to which each direction's crossing is bisected (the radius is the lower
end, so it errs towards the smaller region)."""

DIRECTIONS = _POLL_DIRECTIONS / np.linalg.norm(_POLL_DIRECTIONS, axis=1, keepdims=True)
"""(26, 3) unit vectors: the compass search's poll directions."""


@dataclasses.dataclass(frozen=True)
class TrustRadius:
    """The measured region around ``point``."""

    point: np.ndarray
    """(3,) m, the centre."""
    outage: float
    """Network outage at ``point`` (quadrature)."""
    rise: float
    radius_m: float
    """The smallest of ``per_direction_m``: the ball's radius."""
    per_direction_m: np.ndarray
    """(26,) m along :data:`DIRECTIONS`: the last distance found with the outage within
    ``(1 + rise) * outage``, ``max_m`` where it never crossed."""
    evaluations: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "point": self.point.tolist(),
            "outage": self.outage,
            "rise": self.rise,
            "radius_m": self.radius_m,
            "per_direction_m": self.per_direction_m.tolist(),
            "evaluations": self.evaluations,
        }


def trust_radius(
    scenario: Scenario,
    sbs: Any,
    point: Any,
    rise: float = TRUST_RISE,
    geometry: Geometry = "exact3d",
    max_m: float = TRUST_RADIUS_MAX_M,
    tol_m: float = TRUST_RADIUS_TOL_M,
) -> TrustRadius:
    """The radius (m) around ``point`` (3,) within which the quadrature outage on ``sbs``
    stays within ``(1 + rise)`` of its value at ``point`` along the 26 compass directions
    (module docstring). Probes leaving the flight box are clipped to it (the UAV cannot go
    there), so a direction blocked by a wall crosses only if the wall point does."""
    lo = np.array([0.0, 0.0, scenario.h_min])
    hi = np.array([scenario.area_m, scenario.area_m, scenario.h_max])
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(p < lo) or np.any(p > hi):
        raise ValueError(f"point must be three finite coordinates inside the flight box {lo}..{hi} m, got {point!r}")
    for name, value in (("rise", rise), ("max_m", max_m), ("tol_m", tol_m)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r} is out of range: allowed (0, inf)")
    if tol_m >= max_m:
        raise ValueError(f"tol_m = {tol_m!r} is out of range: allowed (0, max_m = {max_m!r})")
    objective = _Objective(scenario, np.asarray(sbs, dtype=np.float64), 1, 0, geometry, False, method="quadrature")
    f0 = float(objective(p[None, :])[0])
    limit = f0 * (1.0 + rise)

    def over(distances: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        points = np.clip(p + distances[..., None] * dirs, lo, hi)
        return objective(points.reshape(-1, 3)).reshape(distances.shape) > limit

    # the doubling grid, ascending from below tol_m to max_m: every direction's first crossing
    halvings = int(np.ceil(np.log2(max_m / tol_m)))
    grid = max_m * 2.0 ** -np.arange(halvings, -1, -1, dtype=float)
    crossed = over(np.broadcast_to(grid, (len(DIRECTIONS), len(grid))), DIRECTIONS[:, None, :])
    below = np.full(len(DIRECTIONS), max_m)
    above = np.full(len(DIRECTIONS), np.inf)
    for i, row in enumerate(crossed):
        if row.any():
            first = int(np.argmax(row))
            above[i] = grid[first]
            below[i] = grid[first - 1] if first > 0 else 0.0
    # each round halves every open bracket, at most a grid step (max_m / 2) wide: after
    # `halvings` rounds all are below tol_m
    for _ in range(halvings):
        open_ = np.flatnonzero(np.isfinite(above) & (above - below > tol_m))
        if len(open_) == 0:
            break
        mid = 0.5 * (below[open_] + above[open_])
        hit = over(mid, DIRECTIONS[open_])
        above[open_[hit]] = mid[hit]
        below[open_[~hit]] = mid[~hit]
    return TrustRadius(
        point=p.copy(),
        outage=f0,
        rise=float(rise),
        radius_m=float(below.min()),
        per_direction_m=below,
        evaluations=objective.evaluations,
    )
