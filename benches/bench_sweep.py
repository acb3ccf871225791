"""Throughput and per-task overhead of ``thzcore.sweep`` against a plain serial loop (issue 11).

Run: ``.venv/bin/python benches/bench_sweep.py [--cheap 400] [--heavy 8]``.

Two tasks, each over ``topology.seed`` (6 SBSs, uniform):

* cheap: outage at one point by quadrature (default tolerance), about a millisecond;
* heavy: ``thzcore.optimum`` with its defaults, seconds;
* training (``--train N``, default 4): Algorithm 1 with 40 episodes and no oracle, one
  training seed per task; Python- and torch-bound (one torch thread), seconds.

For each, in one process and in this order: a plain Python loop over the same calls
(the baseline; the Rust core uses every core), ``run(..., backend="serial")``, and
``run(..., backend="ray")`` on an embedded local Ray with one task per core and
RAYON_NUM_THREADS = 1 (warm: Ray started, its workers spawned and, for training, torch imported in them
before the clock starts; the start-up is timed apart), and for the heavy task also one task at a time
with 2 threads. Overhead per task = (backend wall - loop wall) / tasks; a negative
value means the backend finished sooner than the loop. Ray binds 127.0.0.2 unless
THZCORE_RAY_NODE_IP says otherwise; the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import importlib
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import thzcore
from thzcore.sweep import run


def spec(task: str, n: int, params: dict[str, Any]) -> dict[str, Any]:
    return {
        "task": task,
        "topology": {"kind": "uniform", "m": 6},
        "params": params,
        "axes": {"topology.seed": {"range": [0, n]}},
    }


TRAIN_EPISODES = 40


def train_spec(n: int, episodes: int = TRAIN_EPISODES) -> dict[str, Any]:
    return {
        "task": "train",
        "topology": {"kind": "uniform", "m": 6, "seed": 1},
        "params": {"oracle": False},
        "td3": {"episodes": episodes},
        "axes": {"params.seed": {"range": [0, n]}},
    }


def loop(task: str, n: int, params: dict[str, Any]) -> float:
    sc = thzcore.Scenario()
    t0 = time.perf_counter()
    for seed in range(n):
        if task == "train":
            from thzcore.train import TD3Config, run_paper

            sbs = thzcore.random_topology(sc, 6, 1)
            run_paper(sc, sbs, TD3Config(episodes=TRAIN_EPISODES), seed, None, oracle=False, progress=False)
            continue
        sbs = thzcore.random_topology(sc, 6, seed)
        if task == "outage":
            thzcore.outage(sc, params["uav"], sbs, method=params["method"])
        else:
            thzcore.optimum(sc, sbs)
    return time.perf_counter() - t0


def timed_sweep(s: dict[str, Any], out: Path, **kw: Any) -> float:
    t0 = time.perf_counter()
    r = run(s, out=out, **kw)
    assert r.computed == r.points and r.failed == 0, r.summary()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cheap", type=int, default=400, help="cheap tasks (default 400; 0 skips them)")
    ap.add_argument("--heavy", type=int, default=8, help="heavy tasks (default 8; 0 skips them)")
    ap.add_argument("--train", type=int, default=4, help="training tasks (default 4; 0 skips them)")
    args = ap.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("THZCORE_RAY_NODE_IP", "127.0.0.2")
    ray = importlib.import_module("ray")
    cores = len(os.sched_getaffinity(0))
    print(f"{cores} cores, load average at start {os.getloadavg()[0]:.1f}")

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as d:
        bench(Path(d), args, cores, ray)
    print(f"load average at end {os.getloadavg()[0]:.1f}")


def bench(tmp: Path, args: argparse.Namespace, cores: int, ray: Any) -> None:
    t0 = time.perf_counter()
    ray.init(
        address="local",
        num_cpus=cores,
        include_dashboard=False,
        _node_ip_address=os.environ["THZCORE_RAY_NODE_IP"],
        log_to_driver=False,
        logging_level="warning",
    )
    # Spawn the workers (with the sweep's runtime env) before any clock runs.
    warm = spec("outage", 2 * cores, {"uav": [75, 75, 80], "method": "quadrature"})
    timed_sweep(warm, tmp / "warm.parquet", backend="ray")
    startup = time.perf_counter() - t0
    print(f"embedded Ray start-up and first tasks (workers spawned): {startup:.1f} s")

    cases = [
        ("outage at a point (quadrature)", "outage", args.cheap, {"uav": [75.0, 75.0, 80.0], "method": "quadrature"}),
        ("optimum (defaults)", "optimum", args.heavy, {}),
    ]
    if args.train:
        cases.append((f"train ({TRAIN_EPISODES} episodes)", "train", args.train, {}))
    print(f"{'task':<32} {'backend':<22} {'tasks':>5} {'wall s':>8} {'tasks/s':>9} {'per task':>10} {'overhead':>10}")
    for label, task, n, params in cases:
        if n == 0:
            continue
        if task == "train":  # torch and SB3 imported in this process before the clock starts
            loop(task, 1, params)
        base = loop(task, n, params)
        rows = [("plain loop", base)]
        s = train_spec(n) if task == "train" else spec(task, n, params)
        rows.append(("sweep serial", timed_sweep(s, tmp / f"{task}-serial.parquet", backend="serial")))
        for threads in [1] + ([cores] if task != "outage" and cores > 1 else []):
            # Each threads-per-task setting has its own worker pool (its runtime env), and Ray
            # retires idle workers beyond its CPU count: warm this pool just before timing it.
            if task == "train":
                warm_out = tmp / f"warm-train-{threads}.parquet"
                timed_sweep(train_spec(cores // threads, episodes=2), warm_out, backend="ray", threads_per_task=threads)
            name = f"sweep ray {cores}x1 thread" if threads == 1 else f"sweep ray 1x{cores} threads"
            rows.append(
                (name, timed_sweep(s, tmp / f"{task}-ray{threads}.parquet", backend="ray", threads_per_task=threads))
            )
        for name, wall in rows:
            per = wall / n
            over = (wall - base) / n
            unit, scale = ("ms", 1e3) if per < 1 else ("s", 1.0)
            print(
                f"{label:<32} {name:<22} {n:>5} {wall:>8.2f} {n / wall:>9.1f} "
                f"{per * scale:>8.2f}{unit:>2} {over * scale:>8.2f}{unit:>2}"
            )
    ray.shutdown()


if __name__ == "__main__":
    main()
