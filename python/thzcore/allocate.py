"""Per-antenna transmit power and UAV array size that minimise the worst link's outage.

The paper's problem [opt2] chooses the trajectory, the UAV array sizes ``N'_u`` and
the transmit powers ``P'_t``; :func:`allocate` solves the last two at one UAV
position, with the deterministic quadrature as the objective (``rust/allocate.rs``):

* **power**: outage balancing. Every allocation on the boundary of the feasible set
  (an antenna at ``P_max`` or the total budget spent) certifies ``min_i P_out,i`` as a
  lower bound on the optimum (monotonicity of the SINR in the powers), and a boundary
  allocation where every link has the same outage is optimal, its powers the least that
  reach that level. Newton steps with a Broyden Jacobian solve that balanced system;
  the search stops when the best max outage is within ``tol`` of the certificate.
* **size**: each link alone at ``P_max`` gives a capability curve over the allowed
  sizes and the bound ``max_i min_N C_i(N)``; a first-improvement local search starts
  from every link at its best size (and again from the scenario's own sizes, the better
  end wins) and moves the worst link's size, all sizes together (where side lobes
  dominate), and the sizes of the antennas that interfere most.

``allocate`` is a pure function of its arguments and returns JSON-ready results
(:meth:`Allocation.to_dict`), so sweeps can run it as a task.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Union

import numpy as np
import numpy.typing as npt

from . import _core
from ._arrays import FloatArray, as_antennas, as_float_array
from ._checks import check_int
from .channel import DEFAULT_GEOMETRY, Geometry
from .outage import Job, OutageResult, PerLinkSummary, _result
from .scenario import Scenario

if TYPE_CHECKING:
    from ._core import _Allocation

DEFAULT_SIZES: tuple[int, ...] = tuple(range(_core.ALLOC_DEFAULT_SIZE_MIN, _core.ALLOC_DEFAULT_SIZE_MAX + 1))
"""Allowed UAV array sizes (elements per side, square arrays): 8..32."""
DEFAULT_TOL: float = _core.ALLOC_DEFAULT_TOL
"""Relative optimality gap at which the search stops."""
DEFAULT_RTOL: float = _core.ALLOC_DEFAULT_RTOL
"""Relative tolerance of the objective's quadrature (as in the environments' reward)."""
DEFAULT_MAX_EVALUATIONS: int = _core.ALLOC_DEFAULT_MAX_EVALUATIONS
"""Budget of all-link quadrature evaluations per allocation."""

StartLike = Union["Allocation", Mapping[str, Any], None]
"""A warm start: a previous :class:`Allocation`, or a mapping with ``pt_w`` / ``n_uav`` / ``jacobian``."""
IntArray = npt.NDArray[np.int64]


@dataclasses.dataclass(frozen=True)
class Allocation(PerLinkSummary):
    """Powers and sizes of the serving antennas at one UAV position, and the evidence for them.

    ``per_link``/``stderr``/``max``/``qos`` refer to the outage after the allocation.
    """

    antennas: IntArray
    """Serving UAV antenna of each SBS."""
    pt_w: FloatArray
    """Allocated transmit power of each link, W (in (0, p_max_w])."""
    n_uav: IntArray
    """Allocated UAV array size of each link (elements per side)."""
    p_max_w: FloatArray
    """Per-antenna power limit of each link: the scenario's ``pt_w``, W."""
    before: OutageResult
    """Outage at the scenario's own powers and sizes."""
    after: OutageResult
    """Outage at the allocation."""
    lower_bound: float | None
    """Certified lower bound on the optimum max outage of the problem solved (None if unknown:
    power and size off, or a size window)."""
    power_lower_bound: float | None
    """Certified lower bound of the power problem at the final sizes (power on)."""
    gap: float | None
    """``(max after - lower_bound) / max after``."""
    certified: bool
    """Whether ``gap <= tol``."""
    stop: str
    """Why the search stopped: certified, local_optimum, budget, stalled, pass_limit or fixed."""
    evaluations: int
    """All-link quadrature evaluations (objective evaluations), ``before`` included."""
    link_evaluations: int
    """Single-link quadrature evaluations (capability curves)."""
    unconverged_evaluations: int
    """Quadrature evaluations that did not reach their tolerance."""
    history: FloatArray
    """Max outage of every all-link evaluation, in order (the convergence trace)."""
    jacobian: FloatArray
    """(M, M) Broyden estimate of ``d ln(P_out,i - floor_i) / d ln p_j`` (a warm start)."""
    sizes: tuple[int, ...]
    """The allowed sizes searched (sorted)."""
    isolated: FloatArray
    """(M, len(sizes)) outage of each link alone at ``p_max_w`` for each size (NaN where not
    evaluated); (0, 0) when ``size`` is off."""
    floor: FloatArray
    """Power-independent outage of each link: ``1 - P_LoS`` when NLoS is blocked, else 0."""
    power: bool
    size: bool
    total_power_w: float | None
    tol: float
    rtol: float
    geometry: Geometry
    p_out_th: float
    wall_time_s: float
    per_link: FloatArray
    """``after.per_link``: P_out,i at the allocation."""
    stderr: FloatArray
    """``after.stderr``."""

    @property
    def max_before(self) -> float:
        return self.before.max

    @property
    def improvement(self) -> float:
        """Relative reduction of the max outage, ``1 - max after / max before``."""
        return 1.0 - self.max / self.max_before if self.max_before > 0 else 0.0

    def scenario(self, base: Scenario) -> Scenario:
        """``base`` with the serving antennas' ``pt_w`` and ``n_uav`` set to the allocation
        (to evaluate it with any estimator, e.g. ``thzcore.outage(alloc.scenario(sc), ...)``)."""
        pt = [float(v) for v in base._per_antenna("pt_w", float)]
        n = [int(v) for v in base._per_antenna("n_uav", int)]
        for i, a in enumerate(self.antennas.tolist()):
            pt[a] = float(self.pt_w[i])
            n[a] = int(self.n_uav[i])
        return base.replace(pt_w=pt, n_uav=n)

    def warm_start(self) -> dict[str, Any]:
        """The ``start=`` of a nearby allocation: powers, sizes and Jacobian."""
        return {"pt_w": self.pt_w.tolist(), "n_uav": self.n_uav.tolist(), "jacobian": self.jacobian.tolist()}

    def summary(self) -> dict[str, Any]:
        """The result as plain Python numbers and lists (a sweep task's row): max outage and
        per-link outage before and after, powers, sizes, the certificate and the cost.
        :meth:`to_dict` adds the evidence (history, Jacobian, capability curves)."""
        return {
            "max_before": float(self.max_before),
            "max_after": float(self.max),
            "improvement": float(self.improvement),
            "per_link_before": self.before.per_link.tolist(),
            "per_link_after": self.per_link.tolist(),
            "pt_w": self.pt_w.tolist(),
            "n_uav": self.n_uav.tolist(),
            "p_max_w": self.p_max_w.tolist(),
            "qos_after": bool(self.qos),
            "lower_bound": None if self.lower_bound is None else float(self.lower_bound),
            "certified": self.certified,
            "stop": self.stop,
            "evaluations": self.evaluations,
            "link_evaluations": self.link_evaluations,
            "wall_time_s": self.wall_time_s,
        }

    def to_dict(self) -> dict[str, Any]:
        def opt(v: float | None) -> float | None:
            return None if v is None else float(v)

        return {
            "antennas": self.antennas.tolist(),
            "pt_w": self.pt_w.tolist(),
            "n_uav": self.n_uav.tolist(),
            "p_max_w": self.p_max_w.tolist(),
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "max_before": self.max_before,
            "max_after": self.max,
            "improvement": self.improvement,
            "lower_bound": opt(self.lower_bound),
            "power_lower_bound": opt(self.power_lower_bound),
            "gap": opt(self.gap),
            "certified": self.certified,
            "stop": self.stop,
            "evaluations": self.evaluations,
            "link_evaluations": self.link_evaluations,
            "unconverged_evaluations": self.unconverged_evaluations,
            "history": self.history.tolist(),
            "jacobian": self.jacobian.tolist(),
            "sizes": list(self.sizes),
            # JSON has no NaN: sizes not evaluated are null
            "isolated": [[None if math.isnan(v) else v for v in row] for row in self.isolated.tolist()],
            "floor": self.floor.tolist(),
            "power": self.power,
            "size": self.size,
            "total_power_w": self.total_power_w,
            "tol": self.tol,
            "rtol": self.rtol,
            "geometry": self.geometry,
            "wall_time_s": self.wall_time_s,
        }


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _real(name: str, value: Any, default: float) -> float:
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return float(value)


def _sizes(sizes: Any) -> list[int]:
    if sizes is None:
        return list(DEFAULT_SIZES)
    if isinstance(sizes, (str, bytes)) or not isinstance(sizes, (Sequence, np.ndarray, range)):
        raise TypeError(f"sizes must be a sequence of integers, got {sizes!r}")
    out = []
    for v in sizes:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"sizes must hold integers, got {v!r}")
        # checked here, so a huge integer is out of range (ValueError), not the binding's OverflowError
        out.append(check_int("sizes", v, 1, _core.MAX_ELEMENTS))
    if not out:
        raise ValueError("sizes is empty: allowed a non-empty set of integers in [1, 512]")
    return out


def _size_window(size_window: Any, size: bool, anchored: bool, why_not: str) -> int:
    """``size_window`` in [0, 512]; it narrows the size search around a warm start's sizes, so
    without ``size=True`` and such a start it would do nothing: refused."""
    window = check_int("size_window", size_window, 0, _core.MAX_ELEMENTS)
    if not size or not anchored:
        reason = "size=False" if not size else why_not
        raise ValueError(
            f"size_window = {window} is out of range with {reason}: allowed None (the window is counted "
            "around a start's sizes: give start= a previous Allocation, or a mapping with n_uav, and size=True)"
        )
    return window


def _start(start: StartLike) -> tuple[list[float] | None, list[int] | None, list[float] | None]:
    """(pt_w, n_uav, flat jacobian) of a warm start given as an Allocation or a mapping."""
    if start is None:
        return None, None, None
    data = start.warm_start() if isinstance(start, Allocation) else start
    if not isinstance(data, Mapping):
        raise TypeError(f"start must be an Allocation or a mapping with pt_w / n_uav / jacobian, got {start!r}")
    unknown = set(data) - {"pt_w", "n_uav", "jacobian"}
    if unknown:
        raise ValueError(f"unknown start key(s): {', '.join(sorted(unknown))}; allowed pt_w, n_uav, jacobian")
    pt = data.get("pt_w")
    n = data.get("n_uav")
    jac = data.get("jacobian")
    pt_list = None if pt is None else as_float_array("start.pt_w", pt).ravel().tolist()
    n_list = None if n is None else [int(v) for v in np.asarray(n).ravel()]
    jac_list = None if jac is None else as_float_array("start.jacobian", jac).ravel().tolist()
    return pt_list, n_list, jac_list


def _options(
    power: Any,
    size: Any,
    sizes: Any,
    total_power_w: Any,
    geometry: Geometry,
    rtol: Any,
    tol: Any,
    max_evaluations: Any,
    least_power: Any,
) -> dict[str, Any]:
    """The keyword arguments every core allocation call takes, checked for type (the core checks
    ranges); an option of a lever that is off is refused, not ignored."""
    total = None if total_power_w is None else _real("total_power_w", total_power_w, 0.0)
    power, size = _flag("power", power), _flag("size", size)
    if total is not None and not power:
        raise ValueError(
            f"total_power_w = {total_power_w!r} is out of range with power=False: allowed None "
            "(the budget limits the allocated powers; without power allocation they stay at pt_w)"
        )
    if sizes is not None and not size:
        raise ValueError(
            "sizes is out of range with size=False: allowed None (the allowed sizes are searched only with size=True)"
        )
    return {
        "power": power,
        "size": size,
        "sizes": _sizes(sizes),
        "total_power_w": total,
        "geometry": geometry,
        "rtol": _real("rtol", rtol, DEFAULT_RTOL),
        "tol": _real("tol", tol, DEFAULT_TOL),
        "max_evaluations": check_int(
            "max_evaluations",
            DEFAULT_MAX_EVALUATIONS if max_evaluations is None else max_evaluations,
            1,
            _core.ALLOC_MAX_EVALUATIONS,
        ),
        "least_power": _flag("least_power", least_power),
    }


def _allocation(d: _Allocation, scenario: Scenario, options: dict[str, Any], wall_time_s: float) -> Allocation:
    geometry = options["geometry"]
    before = _result(d["before"], scenario, 0, geometry, "quadrature")
    after = _result(d["after"], scenario, 0, geometry, "quadrature")
    for name, est in (("before", d["before"]), ("after", d["after"])):
        if not est["converged"]:
            warnings.warn(
                f"allocation: the quadrature of the outage {name} did not reach its tolerance; "
                "its error estimate is in stderr",
                RuntimeWarning,
                stacklevel=3,
            )
    return Allocation(
        antennas=np.asarray(d["antennas"], dtype=np.int64),
        pt_w=np.asarray(d["pt_w"], dtype=np.float64),
        n_uav=np.asarray(d["n_uav"], dtype=np.int64),
        p_max_w=np.asarray(d["p_max_w"], dtype=np.float64),
        before=before,
        after=after,
        lower_bound=d["lower_bound"],
        power_lower_bound=d["power_lower_bound"],
        gap=d["gap"],
        certified=bool(d["certified"]),
        stop=str(d["stop"]),
        evaluations=int(d["evaluations"]),
        link_evaluations=int(d["link_evaluations"]),
        unconverged_evaluations=int(d["unconverged_evaluations"]),
        history=np.asarray(d["history"], dtype=np.float64),
        jacobian=np.asarray(d["jacobian"], dtype=np.float64),
        sizes=tuple(int(v) for v in d["sizes"]),
        isolated=np.asarray(d["isolated"], dtype=np.float64),
        floor=np.asarray(d["floor"], dtype=np.float64),
        power=options["power"],
        size=options["size"],
        total_power_w=options["total_power_w"],
        tol=options["tol"],
        rtol=options["rtol"],
        geometry=geometry,
        p_out_th=scenario.p_out_th,
        wall_time_s=wall_time_s,
        per_link=after.per_link,
        stderr=after.stderr,
    )


def allocate(
    scenario: Scenario,
    uav: Any,
    sbs: Any,
    power: bool = True,
    size: bool = True,
    *,
    sizes: Sequence[int] | None = None,
    total_power_w: float | None = None,
    antennas: Sequence[int] | None = None,
    geometry: Geometry = DEFAULT_GEOMETRY,
    rtol: float | None = None,
    tol: float | None = None,
    max_evaluations: int | None = None,
    least_power: bool = True,
    start: StartLike = None,
    size_window: int | None = None,
) -> Allocation:
    """Powers and/or array sizes of the antennas serving ``sbs`` (M, 2) from ``uav`` (3,)
    that minimise ``max_i P_out,i`` (deterministic quadrature objective).

    ``power``: each ``P_t,i`` in ``(0, P_max,i]``, ``P_max`` the scenario's ``pt_w``;
    ``total_power_w`` adds ``sum_i P_t,i <= P_tot``. ``size``: each ``N_u,i`` from
    ``sizes`` (default 8..32, each in [1, 512]); with ``size`` alone the powers stay at
    ``P_max``. ``rtol``: the quadrature's tolerance in [0, 0.5] (default 1e-2; 0 leaves the
    absolute tolerance 1e-12 alone, about 1000 times the work); ``tol``: the
    optimality gap at which the search stops (default 1e-3); ``max_evaluations``: the
    budget of all-link evaluations (default 40; with ``power`` and ``size`` the powers get
    16 more, and trimming the spare power 20 more). ``least_power`` (default True): balance
    until every link below ``P_max`` sits at the optimum level, i.e. return the least
    powers that reach it; False stops as soon as the max outage is certified.
    ``start``: a previous :class:`Allocation` (or ``{"pt_w", "n_uav", "jacobian"}``)
    to start from; ``size_window``: with a start's sizes, search only sizes within that
    many places of them in ``sizes``. Bad values raise ``ValueError`` naming the argument, and
    so does an option that would do nothing: ``total_power_w`` without ``power``, ``sizes``
    without ``size``, ``size_window`` without ``size`` and a start's sizes.
    """
    options = _options(power, size, sizes, total_power_w, geometry, rtol, tol, max_evaluations, least_power)
    start_pt, start_n, start_jac = _start(start)
    if size_window is not None:
        size_window = _size_window(size_window, options["size"], start_n is not None, "start has no n_uav")
    t0 = time.perf_counter()
    d = _core.allocate(
        scenario.core,
        as_float_array("uav", uav),
        as_float_array("sbs", sbs),
        as_antennas(antennas),
        start_pt_w=start_pt,
        start_n_uav=start_n,
        start_jacobian=start_jac,
        size_window=size_window,
        **options,
    )
    return _allocation(d, scenario, options, time.perf_counter() - t0)


def allocate_jobs(
    scenario: Scenario,
    jobs: Sequence[Job],
    power: bool = True,
    size: bool = True,
    *,
    sizes: Sequence[int] | None = None,
    total_power_w: float | None = None,
    geometry: Geometry = DEFAULT_GEOMETRY,
    rtol: float | None = None,
    tol: float | None = None,
    max_evaluations: int | None = None,
    least_power: bool = True,
    starts: Sequence[StartLike] | None = None,
    size_window: int | None = None,
) -> list[Allocation]:
    """:func:`allocate` for independent ``(uav, sbs)`` or ``(uav, sbs, antennas)`` jobs in one
    parallel core call (each result is what ``allocate`` returns for that job alone, with
    ``start=starts[k]``; ``size_window`` applies to the jobs with a start)."""
    options = _options(power, size, sizes, total_power_w, geometry, rtol, tol, max_evaluations, least_power)
    if size_window is not None:
        anchored = starts is not None and any(s is not None and _start(s)[1] is not None for s in starts)
        size_window = _size_window(size_window, options["size"], anchored, "no start has n_uav")
    core_starts = None
    if starts is not None:
        if len(starts) != len(jobs):
            raise ValueError(f"starts has {len(starts)} entries, expected one per job ({len(jobs)})")
        core_starts = [None if s is None else _start(s) for s in starts]
    prepared = []
    for k, job in enumerate(jobs):
        if len(job) not in (2, 3):
            raise ValueError(f"jobs[{k}] must be (uav, sbs) or (uav, sbs, antennas)")
        antennas = as_antennas(job[2]) if len(job) == 3 else None
        prepared.append((as_float_array(f"jobs[{k}].uav", job[0]), as_float_array(f"jobs[{k}].sbs", job[1]), antennas))
    t0 = time.perf_counter()
    out = _core.allocate_jobs(scenario.core, prepared, **options, starts=core_starts, size_window=size_window)
    wall = (time.perf_counter() - t0) / max(1, len(out))
    return [_allocation(d, scenario, options, wall) for d in out]


__all__ = ["DEFAULT_SIZES", "Allocation", "allocate", "allocate_jobs"]
