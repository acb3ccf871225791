"""What a step of the full env costs with ``allocate=`` (issue 10), against ``allocate=None``
in the same process, on the same seeded episodes and actions.

    python benches/bench_env_allocate.py [--steps 300] [--td3 400]

Prints ms per step, the ratio to the plain step and the all-link quadrature evaluations
per step (the plain step makes one); with ``--td3 N``, also the wall time per step of N
steps of stable-baselines3 TD3 learning on the env (the paper's network sizes and batch,
one gradient step per env step, torch on one thread): what a training step costs.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from thzcore.envs.full import UavThzEnv


def run(allocate: str | None, steps: int) -> tuple[float, float]:
    env = UavThzEnv(allocate=allocate)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    evaluations = []
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, _, truncated, info = env.step(rng.uniform(-1.0, 1.0, 3).astype(np.float32))
        evaluations.append(info.get("allocation_evaluations", 1))
        if truncated:
            env.reset()
    return (time.perf_counter() - t0) / steps, float(np.mean(evaluations))


def td3_step(allocate: str | None, steps: int) -> float:
    """Wall time per step of TD3 learning on the env (gradient updates included)."""
    import torch
    from stable_baselines3 import TD3

    torch.set_num_threads(1)
    env = UavThzEnv(allocate=allocate)
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=1e-4,
        buffer_size=1000,
        learning_starts=steps // 4,
        batch_size=32,
        policy_kwargs={"net_arch": [256, 128]},
        seed=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--td3", type=int, default=0, metavar="N", help="also time N steps of TD3 learning")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.steps} steps each")
    base, _ = run(None, args.steps)
    print(f"{'allocate':<12} {'ms/step':>8} {'x plain':>8} {'evals/step':>11}")
    print(f"{'None':<12} {base * 1e3:>8.2f} {1.0:>8.1f} {1.0:>11.1f}")
    for allocate in ("power", "size", "power,size"):
        t, ev = run(allocate, args.steps)
        print(f"{allocate:<12} {t * 1e3:>8.2f} {t / base:>8.1f} {ev:>11.1f}")
    if args.td3:
        plain = td3_step(None, args.td3)
        print(f"TD3 learning, {args.td3} steps: {'allocate':<12} {'ms/step':>8} {'x plain':>8}")
        print(f"{'':<29} {'None':<12} {plain * 1e3:>8.2f} {1.0:>8.1f}")
        for allocate in ("power", "power,size"):
            t = td3_step(allocate, args.td3)
            print(f"{'':<29} {allocate:<12} {t * 1e3:>8.2f} {t / plain:>8.1f}")


if __name__ == "__main__":
    main()
