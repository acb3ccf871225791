"""``thzcore.sweep.run``: plan the grid, skip what is done, run the rest, keep every row."""

from __future__ import annotations

import dataclasses
import importlib
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .backends import RayBackend, SerialBackend
from .spec import GridPoint, SweepSpec, check_out, load_spec, plan
from .store import ResultStore, csv_path

BACKENDS = ("ray", "serial")
SNAPSHOT_EVERY_S = 10.0
"""Seconds between rewrites of the Parquet table while a sweep runs (the journal has every row at once)."""


@dataclasses.dataclass
class SweepResult:
    """What a sweep did and where its table is."""

    out: Path
    table: Any
    """``pyarrow.Table``: one row per grid point done (earlier runs included), in grid order."""
    points: int
    skipped: int
    """Points already done before this run (not computed again)."""
    computed: int
    failed: int
    """Rows of this run whose task raised (their ``error`` column says why)."""
    interrupted: bool
    backend: str
    wall_time_s: float
    node_addresses: list[str]
    csv: Path | None = None

    def summary(self) -> str:
        stop = "interrupted" if self.interrupted else "done"
        where = ""
        if self.node_addresses:
            where = f" on {len(self.node_addresses)} Ray node(s) ({', '.join(sorted(self.node_addresses))})"
        text = (
            f"sweep {stop}: {self.points} points, {self.skipped} already done, {self.computed} computed "
            f"({self.failed} failed){where} in {self.wall_time_s:.1f} s; table {self.out}"
        )
        return text + (f", {self.csv}" if self.csv else "")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; every finished row was kept (``result``)."""

    def __init__(self, result: SweepResult):
        super().__init__(result.summary())
        self.result = result


class _Progress:
    """A tqdm bar on stderr when enabled and tqdm is installed."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self.bar: Any = None
        if enabled:
            try:
                tqdm = importlib.import_module("tqdm").tqdm
            except ImportError:  # tqdm is optional; the numbers do not depend on it
                return
            self.bar = tqdm(total=total, initial=initial, desc="sweep", unit="task", file=sys.stderr)

    def update(self, failed: int) -> None:
        if self.bar is not None:
            self.bar.update(1)
            if failed:
                self.bar.set_postfix(failed=failed, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(
    spec: str | Path | Mapping[str, Any] | SweepSpec,
    *,
    out: str | Path | None = None,
    backend: str = "ray",
    address: str | None = None,
    num_cpus: int | None = None,
    threads_per_task: int | None = None,
    node_ip_address: str | None = None,
    csv: bool = False,
    progress: bool = False,
) -> SweepResult:
    """Runs the sweep ``spec`` (a TOML path, a mapping of the same keys, or a ``SweepSpec``).

    Rows of points whose inputs hash is already in ``out`` (default: the spec's ``out``,
    else ``<spec stem>.parquet``) are kept and not computed again; every other point is
    computed once. A task that raises records its error and the sweep goes on; a
    failed row runs again on the next call. ``backend``: ``"ray"`` (embedded local Ray
    unless ``address`` is ``"HOST:PORT"`` or ``"auto"``) or ``"serial"`` (this process,
    no Ray). ``threads_per_task``: Ray CPUs and RAYON_NUM_THREADS of each task (default 1).
    ``node_ip_address`` (or env ``THZCORE_RAY_NODE_IP``): the embedded node's address.
    ``address``, ``num_cpus``, ``threads_per_task`` and ``node_ip_address`` are Ray's: with
    the serial backend they are refused (it runs in this process on the core's own threads).
    Ctrl-C raises :class:`SweepInterrupted` after the table is written.
    """
    t0 = time.perf_counter()
    sweep = load_spec(spec)
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is out of range: allowed one of {', '.join(map(repr, BACKENDS))}")
    if backend == "serial":
        ray_only = {"address": address, "num_cpus": num_cpus, "threads_per_task": threads_per_task}
        ray_only["node_ip_address"] = node_ip_address
        given = [name for name, value in ray_only.items() if value is not None]
        if given:
            raise ValueError(
                f"{', '.join(given)} applies to the ray backend only: the serial backend runs every task in "
                "this process on the core's own threads (set RAYON_NUM_THREADS before starting to limit them)"
            )
    # a spec's own out is checked when the spec is read
    out_path = check_out(out) if out is not None else sweep.out
    if out_path is None:
        raise ValueError("no output path: give out= (a spec from a file defaults to <spec stem>.parquet)")
    points = plan(sweep)  # every check before anything runs
    engine = (
        SerialBackend()
        if backend == "serial"
        else RayBackend(
            address=address,
            num_cpus=num_cpus,
            threads=1 if threads_per_task is None else threads_per_task,
            node_ip_address=node_ip_address,
        )
    )
    store = ResultStore(out_path)
    todo = [p for p in points if not store.done(p.job.key)]
    skipped = len(points) - len(todo)
    by_key: dict[str, GridPoint] = {p.job.key: p for p in todo}
    counts = {"computed": 0, "failed": 0}
    bar = _Progress(len(points), skipped, progress)
    last_snapshot = time.monotonic()
    interrupted = False

    def on_record(record: dict[str, Any]) -> None:
        nonlocal last_snapshot
        store.append(record, by_key[record["key"]].inputs)
        counts["computed"] += 1
        counts["failed"] += record["error"] is not None
        bar.update(counts["failed"])
        if time.monotonic() - last_snapshot > SNAPSHOT_EVERY_S:
            store.write(points)
            last_snapshot = time.monotonic()

    nodes: list[str] = []
    try:
        if todo:
            with engine:
                nodes = list(getattr(engine, "node_addresses", []))
                engine.run((p.job for p in todo), on_record)
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:
        bar.close()
        if counts["computed"]:  # keep what finished before the failure
            store.write(points, csv=csv)
        store.close()
        raise
    bar.close()
    table = store.write(points, csv=csv)
    store.close()
    result = SweepResult(
        out=out_path,
        table=table,
        points=len(points),
        skipped=skipped,
        computed=counts["computed"],
        failed=counts["failed"],
        interrupted=interrupted,
        backend=backend,
        wall_time_s=time.perf_counter() - t0,
        node_addresses=nodes,
        csv=csv_path(out_path) if csv else None,
    )
    if interrupted:
        raise SweepInterrupted(result)
    return result
