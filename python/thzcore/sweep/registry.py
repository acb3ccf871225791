"""The task registry: a sweep task is one function, registered with ``@task``.

A task takes a :class:`TaskContext` (the grid point's Scenario, SBS positions and,
for training tasks, the ``TD3Config``) and keyword-only parameters whose
annotations carry a check from :mod:`.params`::

    @task("outage", "outage of every link at one UAV position")
    def outage_at_point(
        ctx: TaskContext, *, uav: Annotated[list[float], Point(3)], samples: Samples = 100_000
    ) -> dict[str, Any]:
        r = thzcore.outage(ctx.scenario, uav, ctx.sbs, samples)
        return {"max": r.max, "per_link": r.per_link}

The signature is the task's spec: parameter names, defaults (a parameter without
one is required) and allowed ranges are read from it, so a spec is checked before
any task runs. The returned mapping becomes the row's output columns; numpy values
are turned into plain Python (lists, floats) for the table.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import time
import typing
import warnings
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from typing import Any

import numpy as np

from ..scenario import Scenario
from .params import Check

REQUIRED = inspect.Parameter.empty
RESERVED = frozenset(
    {"key", "index", "task", "inputs", "sbs", "n_sbs", "error", "warnings", "wall_time_s", "node_id", "node_ip"}
    | {"finished_at", "rayon_num_threads"}
)
"""Column names of the table that a task's outputs may not take."""


PointCheck = Callable[[Scenario, dict[str, Any], frozenset[str]], None]
"""``check(scenario, params, given)``: the grid point's Scenario, every parameter (defaults
filled in) and the names of those the spec gave; raises ValueError naming the bad one."""


@dataclasses.dataclass(frozen=True)
class TaskContext:
    """What a task computes on besides its own parameters."""

    scenario: Scenario
    sbs: np.ndarray
    """(M_s, 2) SBS ground positions, m."""
    td3: Any = None
    """The ``TD3Config`` of a training task (``td3=True``), else None."""


@dataclasses.dataclass(frozen=True)
class Param:
    name: str
    check: Check
    default: Any
    """``REQUIRED`` when the spec must give it."""


@dataclasses.dataclass(frozen=True)
class TaskDef:
    name: str
    summary: str
    fn: Callable[..., Mapping[str, Any]]
    params: dict[str, Param]
    td3: bool
    """Whether the task trains (takes a ``[td3]`` table and ``td3.*`` axes)."""
    version: int
    """Part of every row's key: bump it when a task's numbers change meaning."""
    check: PointCheck | None = None
    """Checks that need the grid point's Scenario (an altitude inside [h_min, h_max]) or
    several parameters together; run on every point before any task starts."""

    def resolve(self, given: Mapping[str, Any]) -> dict[str, Any]:
        """Every parameter, checked and canonical, with defaults filled in."""
        unknown = sorted(set(given) - set(self.params))
        if unknown:
            raise ValueError(
                f"unknown parameter(s) of task {self.name!r}: {', '.join(unknown)}; known: {', '.join(self.params)}"
            )
        out = {}
        for p in self.params.values():
            if p.name in given:
                out[p.name] = p.check(f"params.{p.name}", given[p.name])
            elif p.default is REQUIRED:
                raise ValueError(f"task {self.name!r} needs params.{p.name} ({p.check.describe()})")
            else:
                out[p.name] = p.default
        return out


TASKS: dict[str, TaskDef] = {}
"""Every registered task by name."""


def task(
    name: str,
    summary: str,
    *,
    td3: bool = False,
    version: int = 1,
    check: PointCheck | None = None,
) -> Callable[[Callable[..., Mapping[str, Any]]], Callable[..., Mapping[str, Any]]]:
    """Registers ``fn`` as the sweep task ``name`` (see the module docstring)."""

    def register(fn: Callable[..., Mapping[str, Any]]) -> Callable[..., Mapping[str, Any]]:
        if name in TASKS:
            raise ValueError(f"sweep task {name!r} is registered twice")
        hints = typing.get_type_hints(fn, include_extras=True)
        params = {}
        for k, p in enumerate(inspect.signature(fn).parameters.values()):
            if k == 0:
                continue  # the TaskContext
            if p.kind is not inspect.Parameter.KEYWORD_ONLY:
                raise TypeError(f"task {name!r}: parameter {p.name} must be keyword-only")
            checks = [m for m in getattr(hints[p.name], "__metadata__", ()) if hasattr(m, "describe")]
            if len(checks) != 1:
                raise TypeError(f"task {name!r}: parameter {p.name} needs one check in Annotated[...]")
            params[p.name] = Param(p.name, checks[0], p.default)
        TASKS[name] = TaskDef(name, summary, fn, params, td3, version, check)
        return fn

    return register


def get_task(name: Any) -> TaskDef:
    from . import tasks  # noqa: F401  (registers the built-in tasks)

    if not isinstance(name, str) or name not in TASKS:
        raise ValueError(f"task = {name!r} is out of range: allowed one of {', '.join(map(repr, sorted(TASKS)))}")
    return TASKS[name]


# -- running one grid point ---------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Job:
    """One grid point as shipped to a worker: small, picklable, self-contained."""

    key: str
    task: str
    scenario: dict[str, Any]
    sbs: list[list[float]]
    params: dict[str, Any]
    td3: dict[str, Any] | None


def plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into Python numbers and lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: " + " ".join((str(exc) or "").split())


def execute(job: Job) -> dict[str, Any]:
    """Runs one job; never raises on a task's failure (fail-soft): the record then holds
    the error and no outputs. The record carries the wall time and the environment's
    RAYON_NUM_THREADS; the Ray backend adds the node."""
    t0 = time.perf_counter()
    outputs: dict[str, Any] = {}
    error = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            spec = get_task(job.task)
            ctx = _context(spec, job)
            outputs = plain(dict(spec.fn(ctx, **job.params)))
            clash = sorted(RESERVED & set(outputs))
            if clash:
                raise RuntimeError(f"task {job.task!r} returned reserved column name(s) {clash}")
        except Exception as exc:  # fail-soft: the sweep records it and goes on
            outputs, error = {}, _one_line(exc)
    threads = os.environ.get("RAYON_NUM_THREADS")
    return {
        "key": job.key,
        "outputs": outputs,
        "error": error,
        "warnings": "; ".join(sorted({str(w.message) for w in caught})) or None,
        "wall_time_s": time.perf_counter() - t0,
        "node_id": None,
        "node_ip": None,
        "rayon_num_threads": int(threads) if threads and threads.isdigit() else None,
        "finished_at": datetime.now(UTC).isoformat(timespec="milliseconds"),
    }


def _context(spec: TaskDef, job: Job) -> TaskContext:
    td3 = None
    if spec.td3:
        from ..train.config import TD3Config

        td3 = TD3Config.from_dict(job.td3 or {})
    return TaskContext(Scenario.from_dict(job.scenario), np.array(job.sbs, dtype=np.float64).reshape(-1, 2), td3)
