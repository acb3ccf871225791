"""Sweep specs: the TOML format, its checks and the grid of jobs it expands to.

A spec names a task, fixed inputs and axes::

    task = "optimum"                  # thz sweep --list-tasks
    combine = "product"               # or "zip" (all axes in lockstep); default product
    zip = [["scenario.n_uav", "scenario.n_sbs"]]   # optional: axes in lockstep inside a product
    out = "study.parquet"             # optional; default <spec stem>.parquet, beside the spec

    [scenario]                        # fixed Scenario fields
    gamma_th_db = 5.0
    [topology]                        # kind = "initial" (default) | "uniform" (with m) | "fixed" (with sbs)
    seed = 1
    [params]                          # fixed task parameters
    method = "mc"
    [td3]                             # fixed TD3Config fields (task "train" only)

    [axes]                            # "<namespace>.<name>" = values
    "scenario.n_uav" = [8, 16, 32]
    "scenario.sigma_theta_deg" = { linspace = [0.5, 5.0, 10] }
    "topology.seed" = { range = [0, 50] }          # 0, 1, ..., 49

Axis values are a non-empty array, ``{ range = [start, stop] }`` or ``{ range = [start,
stop, step] }`` (integers, stop excluded) or ``{ linspace = [first, last, count] }``.
The first axis varies slowest. Every grid point is checked (Scenario and TD3Config
by their own validation, task parameters by the task's signature) before any task
runs; a bad spec raises :class:`SpecError` naming the file, the key and the range.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..outage import initial_topology, random_topology
from ..scenario import Scenario
from .registry import Job, TaskDef, get_task

NAMESPACES = ("scenario", "topology", "params", "td3")
TOP_LEVEL = ("task", "description", "combine", "zip", "out", "axes") + NAMESPACES
COMBINE = ("product", "zip")
TOPOLOGY_KINDS = ("initial", "uniform", "fixed")
TOPOLOGY_KEYS = ("kind", "seed", "m", "sbs")
MAX_POINTS = 10_000_000


class SpecError(ValueError):
    """A spec that cannot run: unknown task or field, empty axis, unequal zip, out of range."""


TABLE_SUFFIX = ".parquet"


def check_out(out: str | Path, field: str = "out", given: str | None = None) -> Path:
    """``out`` as the path of a sweep table: a file name ending in ``.parquet`` (the journal
    and the CSV are named from its stem, so another suffix could name the spec itself or
    another file) that is not a directory. A missing parent directory is created on the
    first row. ``given``: the value as the user wrote it (a spec's ``out`` before it is
    joined to the spec's directory), for the message."""
    path = Path(out)
    shown = str(out) if given is None else given
    if path.suffix != TABLE_SUFFIX or not path.stem:
        raise ValueError(
            f"{field} = {shown!r} is out of range: allowed a file path ending in {TABLE_SUFFIX} "
            "(e.g. results/study.parquet; a missing directory is created)"
        )
    if path.is_dir():
        raise ValueError(f"{field} = {shown!r} is a directory: allowed a file path ending in {TABLE_SUFFIX}")
    return path


@dataclasses.dataclass(frozen=True)
class Axis:
    name: str
    """``namespace.field``."""
    values: tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed spec (structure checked; the values are checked by :func:`plan`)."""

    task: str
    fixed: dict[str, dict[str, Any]]
    """Namespace -> field -> value, as the spec gave them."""
    axes: tuple[Axis, ...]
    combine: str = "product"
    zip_groups: tuple[tuple[str, ...], ...] = ()
    out: Path | None = None
    description: str = ""
    source: str = "<spec>"
    """Where the spec came from, for messages."""

    @classmethod
    def from_toml(cls, path: str | Path) -> SweepSpec:
        import tomllib

        path = Path(path)
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise SpecError(f"{path}: {exc}") from None
        return cls.from_dict(data, source=str(path), base_dir=path.parent, default_out=path.with_suffix(".parquet"))

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        source: str = "<spec>",
        base_dir: Path | None = None,
        default_out: Path | None = None,
    ) -> SweepSpec:
        def fail(msg: str) -> SpecError:
            return SpecError(f"{source}: {msg}")

        if not isinstance(data, Mapping):
            raise fail("a spec is a table of keys")
        unknown = [k for k in data if k not in TOP_LEVEL]
        if unknown:
            raise fail(f"unknown key(s) {', '.join(map(repr, unknown))}; known: {', '.join(TOP_LEVEL)}")
        if "task" not in data:
            raise fail('no task given (task = "...")')
        try:
            taskdef = get_task(data["task"])
        except ValueError as exc:
            raise fail(str(exc)) from None
        fixed: dict[str, dict[str, Any]] = {}
        for ns in NAMESPACES:
            table = data.get(ns, {})
            if not isinstance(table, Mapping):
                raise fail(f"[{ns}] must be a table")
            for k in table:
                _check_name(taskdef, ns, k, fail)
            fixed[ns] = dict(table)
        axes = _parse_axes(data.get("axes", {}), taskdef, fail)
        if base_dir is not None:  # relative paths of a spec file are its directory's, as `out` is
            fixed["params"] = {k: _rebase(taskdef, k, v, base_dir) for k, v in fixed["params"].items()}
            axes = tuple(
                Axis(a.name, tuple(_rebase(taskdef, a.name[len("params.") :], v, base_dir) for v in a.values))
                if a.name.startswith("params.")
                else a
                for a in axes
            )
        for a in axes:
            ns, field = a.name.split(".", 1)
            if field in fixed[ns]:
                raise fail(f"{a.name} is given both in [{ns}] and as an axis")
        combine = data.get("combine", "product")
        if combine not in COMBINE:
            raise fail(f"combine = {combine!r} is out of range: allowed one of {', '.join(map(repr, COMBINE))}")
        zip_groups = _parse_zip(data.get("zip", []), axes, combine, fail)
        out = data.get("out")
        if out is not None and not isinstance(out, str):
            raise fail(f"out must be a path string, got {out!r}")
        out_path = (base_dir / out if base_dir is not None else Path(out)) if out is not None else default_out
        if out_path is not None:
            try:
                check_out(out_path, "out", given=out)
            except ValueError as exc:
                raise fail(str(exc)) from None
        description = data.get("description", "")
        if not isinstance(description, str):
            raise fail("description must be a string")
        return cls(taskdef.name, fixed, axes, combine, zip_groups, out_path, description, source)


def load_spec(spec: str | Path | Mapping[str, Any] | SweepSpec) -> SweepSpec:
    """A :class:`SweepSpec` from a TOML path, a mapping of the same structure, or itself."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, Mapping):
        return SweepSpec.from_dict(spec)
    if isinstance(spec, (str, Path)):
        return SweepSpec.from_toml(spec)
    raise TypeError(f"spec must be a path, a mapping or a SweepSpec, got {type(spec).__name__}")


def _rebase(taskdef: TaskDef, param: str, value: Any, base_dir: Path) -> Any:
    """A parameter value with its relative path resolved against ``base_dir`` (for checks
    that take paths: ``rebase``)."""
    rebase = getattr(taskdef.params[param].check, "rebase", None)
    return value if rebase is None else rebase(value, base_dir)


def _check_name(taskdef: TaskDef, ns: str, name: str, fail: Any) -> None:
    if ns == "scenario" and name not in Scenario.field_names():
        raise fail(f"unknown Scenario field scenario.{name}; known: {', '.join(Scenario.field_names())}")
    if ns == "topology" and name not in TOPOLOGY_KEYS:
        raise fail(f"unknown key topology.{name}; known: {', '.join(TOPOLOGY_KEYS)}")
    if ns == "params" and name not in taskdef.params:
        known = ", ".join(taskdef.params) or "none"
        raise fail(f"unknown parameter params.{name} of task {taskdef.name!r}; known: {known}")
    if ns == "td3":
        if not taskdef.td3:
            raise fail(f"td3.{name}: task {taskdef.name!r} does not train (no [td3] table or td3.* axes)")
        from ..train.config import TD3Config

        if name not in TD3Config.field_names():
            raise fail(f"unknown TD3Config field td3.{name}; known: {', '.join(TD3Config.field_names())}")


def _axis_values(name: str, spec: Any, fail: Any) -> tuple[Any, ...]:
    if isinstance(spec, list):
        values = tuple(spec)
    elif isinstance(spec, Mapping) and len(spec) == 1 and "range" in spec:
        r = spec["range"]
        if (
            not isinstance(r, list)
            or len(r) not in (2, 3)
            or any(isinstance(v, bool) or not isinstance(v, int) for v in r)
        ):
            raise fail(f"axes.{name}: range takes [start, stop] or [start, stop, step] integers, got {r!r}")
        if len(r) == 3 and r[2] == 0:
            raise fail(f"axes.{name}: range step must not be 0")
        values = tuple(range(*r))
    elif isinstance(spec, Mapping) and len(spec) == 1 and "linspace" in spec:
        r = spec["linspace"]
        if not (
            isinstance(r, list)
            and len(r) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)
            and isinstance(r[2], int)
        ):
            raise fail(f"axes.{name}: linspace takes [first, last, count] (count an integer), got {r!r}")
        values = tuple(float(v) for v in np.linspace(r[0], r[1], max(r[2], 0)))
    else:
        raise fail(f"axes.{name}: values are an array, {{ range = [start, stop] }} or {{ linspace = [a, b, n] }}")
    if not values:
        raise fail(f"axes.{name} is empty")
    return values


def _parse_axes(table: Any, taskdef: TaskDef, fail: Any) -> tuple[Axis, ...]:
    if not isinstance(table, Mapping):
        raise fail("[axes] must be a table")
    flat: list[tuple[str, Any]] = []
    for key, value in table.items():
        if "." in key:
            flat.append((key, value))
        elif key in NAMESPACES and isinstance(value, Mapping):
            flat.extend((f"{key}.{k}", v) for k, v in value.items())  # [axes.scenario] or scenario.n_uav = ...
        else:
            raise fail(f"axis {key!r} needs a namespace: one of {', '.join(n + '.<name>' for n in NAMESPACES)}")
    axes = []
    for name, spec in flat:
        ns, field = name.split(".", 1)
        if ns not in NAMESPACES:
            raise fail(f"axis {name!r}: unknown namespace {ns!r}; known: {', '.join(NAMESPACES)}")
        _check_name(taskdef, ns, field, fail)
        axes.append(Axis(name, _axis_values(name, spec, fail)))
    return tuple(axes)


def _parse_zip(groups: Any, axes: tuple[Axis, ...], combine: str, fail: Any) -> tuple[tuple[str, ...], ...]:
    names = [a.name for a in axes]
    if combine == "zip":
        if groups:
            raise fail("zip groups apply only to combine = 'product' (combine = 'zip' zips every axis)")
        groups = [names] if names else []
    if not isinstance(groups, list) or not all(isinstance(g, list) for g in groups):
        raise fail("zip must be an array of arrays of axis names")
    seen: set[str] = set()
    lengths = {a.name: len(a.values) for a in axes}
    for g in groups:
        for n in g:
            if n not in lengths:
                raise fail(f"zip names {n!r}, which is not an axis")
            if n in seen:
                raise fail(f"axis {n!r} is in more than one zip group")
            seen.add(n)
        if len({lengths[n] for n in g}) > 1:
            sizes = ", ".join(f"{n} has {lengths[n]}" for n in g)
            raise fail(f"zipped axes must have equal lengths: {sizes}")
    return tuple(tuple(g) for g in groups)


# -- the grid --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GridPoint:
    index: int
    """Position in the grid (the first axis varies slowest)."""
    given: dict[str, Any]
    """``namespace.name`` -> canonical value of every input the spec names (fixed and axes)."""
    inputs: dict[str, Any]
    """Every input, canonical and with defaults: the preimage of ``job.key``."""
    job: Job


def _canonical_scenario(sc: Scenario) -> dict[str, Any]:
    """Scenario fields as plain JSON values; a float field given as an integer becomes a float,
    so ``2`` and ``2.0`` give the same key."""
    defaults = Scenario()
    out = {}
    for name, value in sc.to_dict().items():
        is_float = isinstance(getattr(defaults, name), float) or name == "nlos_loss_db"
        if is_float and value is not None:
            value = [float(v) for v in value] if isinstance(value, list) else float(value)
        out[name] = value
    return out


def _canonical_td3(cfg: Any) -> dict[str, Any]:
    defaults = type(cfg)()
    d = cfg.to_dict()
    return {k: float(v) if isinstance(getattr(defaults, k), float) else v for k, v in d.items()}


def _topology(scenario: Scenario, given: Mapping[str, Any]) -> tuple[dict[str, Any], np.ndarray]:
    """The topology description (canonical) and the SBS positions it gives."""
    kind = given.get("kind", "fixed" if "sbs" in given else "initial")
    if kind not in TOPOLOGY_KINDS:
        raise ValueError(f"topology.kind = {kind!r} is out of range: allowed one of {TOPOLOGY_KINDS}")
    if kind == "fixed":
        if "sbs" not in given or any(k in given for k in ("seed", "m")):
            raise ValueError("topology kind 'fixed' takes topology.sbs = [[x, y], ...] and no seed or m")
        sbs = np.asarray(given["sbs"], dtype=np.float64) if isinstance(given["sbs"], list) else np.empty(0)
        if sbs.ndim != 2 or sbs.shape[1] != 2 or not 1 <= len(sbs) <= scenario.m_u or not np.all(np.isfinite(sbs)):
            raise ValueError(
                f"topology.sbs = {given['sbs']!r} is out of range: allowed 1 to m_u = {scenario.m_u} pairs [x, y] in m"
            )
        return {"kind": kind}, sbs
    if "sbs" in given:
        raise ValueError(f"topology.sbs applies only to kind 'fixed', not {kind!r}")
    seed = given.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ValueError(f"topology.seed = {seed!r} is out of range: allowed an integer in [0, 2^63 - 1]")
    if kind == "uniform":
        m = given.get("m")
        if isinstance(m, bool) or not isinstance(m, int) or not 1 <= m <= scenario.m_u:
            raise ValueError(f"topology.m = {m!r} is out of range: allowed an integer in [1, m_u = {scenario.m_u}]")
        return {"kind": kind, "seed": seed, "m": m}, random_topology(scenario, m, seed)
    if "m" in given:
        raise ValueError("topology.m applies only to kind 'uniform' (kind 'initial' draws M_s itself)")
    return {"kind": kind, "seed": seed}, initial_topology(scenario, np.random.default_rng(seed))


def inputs_key(inputs: Mapping[str, Any]) -> str:
    """The row key: a hash of every input of a job."""
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _point_groups(spec: SweepSpec) -> list[list[Axis]]:
    by_name = {a.name: a for a in spec.axes}
    grouped = {n: g for g in spec.zip_groups for n in g}
    groups: list[list[Axis]] = []
    done: set[str] = set()
    for a in spec.axes:
        if a.name in done:
            continue
        members = grouped.get(a.name, (a.name,))
        groups.append([by_name[n] for n in members])
        done.update(members)
    return groups


def grid_size(spec: SweepSpec) -> int:
    size = 1
    for g in _point_groups(spec):
        size *= len(g[0].values)
    return size


def plan(spec: SweepSpec) -> list[GridPoint]:
    """Every grid point, checked; raises :class:`SpecError` at the first bad one."""
    taskdef = get_task(spec.task)
    size = grid_size(spec)
    if size > MAX_POINTS:
        raise SpecError(f"{spec.source}: the grid has {size} points; allowed at most {MAX_POINTS}")
    groups = _point_groups(spec)
    points: list[GridPoint] = []
    seen: dict[str, int] = {}
    combos = itertools.product(*[range(len(g[0].values)) for g in groups])
    for index, combo in enumerate(combos):
        values = {a.name: a.values[i] for g, i in zip(groups, combo, strict=True) for a in g}
        given = {f"{ns}.{k}": v for ns in NAMESPACES for k, v in spec.fixed[ns].items()} | values
        try:
            point = _resolve(taskdef, index, given)
        except (ValueError, TypeError) as exc:
            where = ", ".join(f"{k}={_short(v)}" for k, v in values.items())
            raise SpecError(f"{spec.source}: point {index}{f' ({where})' if where else ''}: {exc}") from None
        if point.job.key in seen:
            raise SpecError(
                f"{spec.source}: points {seen[point.job.key]} and {index} have the same inputs (a repeated axis value?)"
            )
        seen[point.job.key] = index
        points.append(point)
    return points


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 40 else text[:37] + "..."


def _resolve(taskdef: TaskDef, index: int, given: Mapping[str, Any]) -> GridPoint:
    by_ns: dict[str, dict[str, Any]] = {ns: {} for ns in NAMESPACES}
    for name, value in given.items():
        ns, field = name.split(".", 1)
        by_ns[ns][field] = value
    sc_given = dict(by_ns["scenario"])
    if sc_given.get("nlos_loss_db") == "blocked":  # TOML has no null: the word Scenario files use
        sc_given["nlos_loss_db"] = None
    scenario = Scenario.from_dict(sc_given)
    topology, sbs = _topology(scenario, by_ns["topology"])
    params = taskdef.resolve(by_ns["params"])
    if taskdef.check is not None:
        taskdef.check(scenario, params, frozenset(by_ns["params"]))
    td3 = None
    if taskdef.td3:
        from ..train.config import TD3Config

        td3 = _canonical_td3(TD3Config.from_dict(by_ns["td3"]))
    canon = _canonical_scenario(scenario)
    sbs_list = sbs.tolist()
    inputs = {
        "task": taskdef.name,
        "version": taskdef.version,
        "scenario": canon,
        "topology": topology,
        "sbs": sbs_list,
        "params": params,
        "td3": td3,
    }
    key = inputs_key(inputs)
    job = Job(key, taskdef.name, canon, sbs_list, params, td3)
    resolved = {"scenario": canon, "topology": {**topology, "sbs": sbs_list}, "params": params, "td3": td3 or {}}
    columns = {name: resolved[name.split(".", 1)[0]][name.split(".", 1)[1]] for name in given}
    return GridPoint(index, columns, inputs, job)


def describe_tasks() -> str:
    """Every task with its parameters, defaults and ranges (``thz sweep --list-tasks``)."""
    from .registry import REQUIRED, TASKS

    get_task("outage")  # loads the built-in tasks
    lines = []
    for t in sorted(TASKS.values(), key=lambda t: t.name):
        lines.append(f"{t.name}: {t.summary}{' (takes [td3] and td3.* axes)' if t.td3 else ''}")
        for p in t.params.values():
            if p.default is REQUIRED:
                default = "required"
            else:
                default = "default: not given" if p.default is None else f"default {json.dumps(p.default)}"
            lines.append(f"    params.{p.name}: {p.check.describe()}; {default}")
    return "\n".join(lines)


__all__ = [
    "Axis",
    "GridPoint",
    "SpecError",
    "SweepSpec",
    "check_out",
    "describe_tasks",
    "grid_size",
    "load_spec",
    "plan",
]
