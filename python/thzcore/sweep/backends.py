"""Where jobs run: in this process one after another (``serial``) or as Ray tasks (``ray``).

Both call :func:`.registry.execute` on the same :class:`.registry.Job`, and the
core's numbers do not depend on the thread count, so both give the same outputs
bit for bit. The Ray backend starts an embedded local Ray (``address=None``: this
machine's cores, nothing to set up) or joins a running cluster (``"HOST:PORT"`` or
``"auto"``). Each job is one Ray task that asks for ``threads`` CPUs and runs with
``RAYON_NUM_THREADS = threads`` in its runtime environment, so on every node
tasks x threads <= the CPUs Ray was given there.
"""

from __future__ import annotations

import importlib
import ipaddress
import logging
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from .registry import Job, execute

NODE_IP_ENV = "THZCORE_RAY_NODE_IP"
"""Environment variable: the address the embedded Ray node binds and advertises
(the tests pin it to 127.0.0.2). Unset: Ray's own choice."""
TEMP_DIR_ENV = "THZCORE_RAY_TEMP_DIR"
"""Environment variable: the embedded Ray's session directory root (default Ray's own)."""

OnRecord = Callable[[dict[str, Any]], None]


def machine_cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class SerialBackend:
    """Every job in this process, in grid order. Needs no Ray."""

    name = "serial"

    def __enter__(self) -> SerialBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def run(self, jobs: Iterable[Job], on_record: OnRecord) -> None:
        for job in jobs:
            on_record(execute(job))


def _ray() -> Any:
    """The ``ray`` module (imported only by this backend; its API is untyped here)."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise ImportError(
            "the ray backend needs Ray: pip install 'thzcore[sweep]' (or run with --backend serial)"
        ) from None


def _ray_execute(job: Job) -> dict[str, Any]:
    """``execute`` on a Ray worker, with the node it ran on."""
    ray = _ray()
    record = execute(job)
    record["node_id"] = ray.get_runtime_context().get_node_id()
    record["node_ip"] = ray.util.get_node_ip_address()
    return record


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: " + " ".join(str(exc).split())[:2000]


class RayBackend:
    """Jobs as Ray tasks; results are handed on as they finish (any order)."""

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        threads: int = 1,
        node_ip_address: str | None = None,
    ):
        if threads < 1:
            raise ValueError(f"threads per task = {threads} is out of range: allowed [1, cores]")
        if address is not None and (num_cpus is not None or node_ip_address is not None):
            raise ValueError("--num-cpus and --node-ip-address apply to the embedded Ray, not with --address")
        self.address = address
        self.num_cpus = num_cpus
        self.threads = threads
        self.node_ip_address = node_ip_address or os.environ.get(NODE_IP_ENV) or None
        if self.node_ip_address is not None:
            ipaddress.ip_address(self.node_ip_address)  # ValueError names the bad text
        self._owned = False
        self.nodes: list[dict[str, Any]] = []

    def __enter__(self) -> RayBackend:
        ray = _ray()
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
            if self.address is None:
                cores = machine_cores()
                cpus = cores if self.num_cpus is None else self.num_cpus
                if not 1 <= cpus <= cores:
                    raise ValueError(f"num_cpus = {cpus} is out of range: allowed [1, {cores}] (this machine's cores)")
                kwargs.update(address="local", num_cpus=cpus, include_dashboard=False)
                if self.node_ip_address is not None:
                    kwargs["_node_ip_address"] = self.node_ip_address
                temp_dir = os.environ.get(TEMP_DIR_ENV)
                if temp_dir:
                    kwargs["_temp_dir"] = str(Path(temp_dir).resolve())
            else:
                kwargs["address"] = self.address
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ConnectionError(f"cannot reach the Ray cluster at {self.address}: {_one_line(exc)}") from None
            self._owned = True
        self.nodes = [n for n in ray.nodes() if n.get("Alive")]
        biggest = max((n.get("Resources", {}).get("CPU", 0.0) for n in self.nodes), default=0.0)
        if self.threads > biggest:
            self.__exit__(None, None, None)
            raise ValueError(
                f"threads per task = {self.threads} is out of range: the largest Ray node has {biggest:g} CPUs"
            )
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owned:
            _ray().shutdown()
            self._owned = False

    @property
    def node_addresses(self) -> list[str]:
        return [str(n["NodeManagerAddress"]) for n in self.nodes]

    @property
    def total_cpus(self) -> float:
        return float(sum(n.get("Resources", {}).get("CPU", 0.0) for n in self.nodes))

    def run(self, jobs: Iterable[Job], on_record: OnRecord) -> None:
        ray = _ray()
        remote = ray.remote(_ray_execute).options(
            num_cpus=self.threads,
            runtime_env={"env_vars": {"RAYON_NUM_THREADS": str(self.threads)}},
        )
        slots = max(1, int(self.total_cpus // self.threads))
        window = 2 * slots + 4  # enough queued to keep every slot busy, few left running on Ctrl-C
        pending = iter(jobs)
        inflight: dict[Any, Job] = {}
        # Ctrl-C propagates without ray.cancel: force-cancelling a task that is completing at
        # that moment trips a check in Ray's core and kills the driver (seen with Ray 2.61).
        # In-flight tasks end with the job: an embedded Ray is shut down on exit, and a
        # cluster kills a job's workers when its driver disconnects.
        while True:
            for job in pending:
                inflight[remote.remote(job)] = job
                if len(inflight) >= window:
                    break
            if not inflight:
                return
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                job = inflight.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as exc:  # the worker or its node died: recorded, the sweep goes on
                    record = execute_failed(job, exc)
                on_record(record)


def execute_failed(job: Job, exc: BaseException) -> dict[str, Any]:
    """The record of a job whose Ray task failed outside the task function."""
    from datetime import UTC, datetime

    return {
        "key": job.key,
        "outputs": {},
        "error": _one_line(exc),
        "warnings": None,
        "wall_time_s": None,
        "node_id": None,
        "node_ip": None,
        "rayon_num_threads": None,
        "finished_at": datetime.now(UTC).isoformat(timespec="milliseconds"),
    }
