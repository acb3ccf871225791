"""Wall time of one Algorithm 1 run (150 episodes, no oracle): the current model against the
reference construction (SB3's "MlpPolicy" with torch's Adam), issue 12.

Run: ``.venv/bin/python benches/bench_algorithm1.py [--rounds 2] [--seed 0]``.

Each round runs five fresh processes back to back (alternating, so all see the same load):
the reference, the current build with SB3's ``TD3`` instead of ``LeanTD3``, the current
build with LeanTD3's autograd path (no written-out passes, SB3's ``predict``), the current
build with SB3's learn loop (no env steps beside the gradient steps,
``thzcore.train.lean_collect``), and the current build. A process imports torch, stable-baselines3 and
thzcore.train (timed apart: what ``thz train`` imports before it starts), then times
``run_paper(Scenario(), sbs, TD3Config(), seed, None, oracle=False, progress=False)`` on
the topology ``thz train --seed S`` uses, split into model construction, SB3 gradient
steps (``TD3.train``), outage calls (the env's core calls, counted; those on the env-step
worker beside a gradient step are counted apart and cost the run only the wait for them
after the gradient step), the rest of the
training (collection: SB3's loop, ``predict``, the env's Python, callbacks) and what
``run_paper`` does after it (the greedy rollout, three 500 000-draw evaluations, the outage
along the flown path). The reference is the same code with ``FlatAdam``,
``PaperTD3Policy``, ``LeanTD3`` and ``CopyFreeVecEnv`` replaced by torch's ``Adam``, SB3's
``TD3Policy``, SB3's ``TD3`` and ``DummyVecEnv``, and the paper env evaluating the start
point at every reset (what ``make_td3`` and the env did before). All runs must give the
same episode rewards bit for bit, the same convergence episode and hover point; the script
says so.

``--child interleaved`` runs one current run with the overlap on in even episodes and off
in odd ones and prints the wall and main-thread CPU time per step of each mode, the
comparison of the two under the same load.

Then, in one process, one SB3 gradient step (``TD3.train(model, 1, 32)``), one of
``LeanTD3`` with autograd and one of ``LeanTD3`` (``model.train(1, 32)``, the written-out
passes), fastest of 400, interleaved, against
the same update written in plain torch on the same networks (batch from preallocated
tensors, no logger, ``torch._foreach`` Polyak), and the forward and backward passes alone:
what SB3 adds per step and what is left for torch; then their CPU time per step. The load
average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from typing import Any


def child(variant: str, seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    import numpy as np
    import stable_baselines3
    import torch

    import thzcore
    from thzcore.envs._common import UavThzBase
    from thzcore.topology import TopologyProcess
    from thzcore.train import TD3Config, algorithm1, run_paper

    imports = time.perf_counter() - t0
    if variant == "sb3-td3":  # the current construction with SB3's TD3 instead of LeanTD3
        from thzcore.train import lean_td3

        lean_td3.LeanTD3 = stable_baselines3.TD3  # type: ignore[misc]
    if variant == "autograd":  # LeanTD3 with autograd and SB3's predict (no written-out passes)
        from thzcore.train import lean_td3

        lean_td3.LeanTD3._written_out = lambda self: None  # type: ignore[method-assign]
    if variant == "reference":
        from stable_baselines3.common.vec_env import DummyVecEnv
        from stable_baselines3.td3.policies import TD3Policy

        from thzcore.envs.paper import UavThzPaperEnv
        from thzcore.train import flat_adam, lean_td3, lean_vec_env, policy

        flat_adam.FlatAdam = torch.optim.Adam  # type: ignore[misc]
        policy.PaperTD3Policy = TD3Policy  # type: ignore[misc]
        lean_td3.LeanTD3 = stable_baselines3.TD3  # type: ignore[misc]
        lean_vec_env.CopyFreeVecEnv = DummyVecEnv  # type: ignore[misc]
        # every reset evaluates the start point again
        UavThzPaperEnv._outage_at_start = lambda self: self.evaluate(self._pos, self.sbs, self.slots)  # type: ignore[method-assign]

    if variant == "sequential":  # the current build without env steps beside gradient steps
        from thzcore.train import lean_collect

        lean_collect.applies = lambda model: False  # type: ignore[assignment]

    spent = {"construction": 0.0, "gradient_steps": 0.0, "outage": 0.0, "outage_beside": 0.0, "training": 0.0}
    cpu = {k: 0.0 for k in spent}
    calls = {k: 0 for k in spent}
    first_step = [0.0]
    models: list[Any] = []

    def timed(owner: Any, name: str, key: str) -> None:
        fn = getattr(owner, name)

        def wrapper(*a: Any, **k: Any) -> Any:
            # an outage call on the env-step worker (beside a gradient step) is counted apart
            where = key if threading.current_thread() is threading.main_thread() else key + "_beside"
            calls[where] += 1
            s, c = time.perf_counter(), time.thread_time()
            try:
                result = fn(*a, **k)
                if key == "construction":
                    models.append(result)
                return result
            finally:
                dt = time.perf_counter() - s
                if key == "gradient_steps" and first_step[0] == 0.0:
                    first_step[0] = dt
                spent[where] += dt
                cpu[where] += time.thread_time() - c

        setattr(owner, name, wrapper)

    from thzcore.train import lean_td3

    for cls in {stable_baselines3.TD3, lean_td3.LeanTD3}:  # one class in the reference
        timed(cls, "train", "gradient_steps")
    timed(UavThzBase, "evaluate", "outage")
    timed(algorithm1, "make_td3", "construction")
    timed(algorithm1.PaperTrainer, "train", "training")
    sc = thzcore.Scenario()
    sbs = TopologyProcess(sc, np.random.default_rng(seed)).active_positions
    t1, c1, m1 = time.perf_counter(), time.process_time(), time.thread_time()
    r = run_paper(sc, sbs, TD3Config(), seed, None, oracle=False, progress=False)
    wall, cpu_all, main_cpu = time.perf_counter() - t1, time.process_time() - c1, time.thread_time() - m1
    stats = getattr(models[0], "overlap_stats", None) if models else None
    return {
        "variant": variant,
        "imports_s": imports,
        "run_s": wall,
        "cpu_s": cpu_all,
        "main_cpu_s": main_cpu,  # the main thread's CPU time: the run's Python, torch, the waits' spins
        **{f"{k}_s": v for k, v in spent.items()},
        # the main thread's CPU time in the gradient steps (the outage calls' is in the core's threads)
        "gradient_steps_cpu_s": cpu["gradient_steps"],
        "waited_s": stats.waited_s if stats is not None else 0.0,
        "first_gradient_step_s": first_step[0],
        "outage_calls": calls["outage"],
        "outage_calls_beside": calls["outage_beside"],
        "compiler_imported": "torch._dynamo" in sys.modules,
        "rewards": r["episode_rewards"],
        "convergence_episode": r["convergence_episode"],
        "hover_point": r["hover_point"],
        "hover_outage": r["hover"]["max"],
        "load": os.getloadavg()[0],
    }


def interleaved(seed: int) -> dict[str, Any]:
    """One current run with the overlap on in even episodes and off in odd ones (an odd
    episode's steps are run as if each ended it, which keeps them in SB3's order): the wall
    and main-thread CPU time of each env step plus gradient step (from one gradient step's
    start to the next's), by mode, so that both modes see the same load within one process.
    The learning is the same either way (the rewards are compared with a plain run's)."""
    import numpy as np

    import thzcore
    from thzcore.envs.paper import UavThzPaperEnv
    from thzcore.topology import TopologyProcess
    from thzcore.train import TD3Config, lean_td3, run_paper

    plain_ends = UavThzPaperEnv.ends_after_next_step
    episode = [0]

    def ends(self: Any) -> bool:
        return plain_ends(self) or episode[0] % 2 == 1

    UavThzPaperEnv.ends_after_next_step = ends  # type: ignore[method-assign]
    plain_reset = UavThzPaperEnv.reset

    def reset(self: Any, **kwargs: Any) -> Any:
        episode[0] += 1
        return plain_reset(self, **kwargs)

    UavThzPaperEnv.reset = reset  # type: ignore[method-assign]
    marks: list[tuple[float, float, int]] = []
    train = lean_td3.LeanTD3.train

    def timed_train(self: Any, *a: Any, **k: Any) -> None:
        marks.append((time.perf_counter(), time.thread_time(), episode[0]))
        train(self, *a, **k)

    lean_td3.LeanTD3.train = timed_train  # type: ignore[method-assign]
    sc = thzcore.Scenario()
    sbs = TopologyProcess(sc, np.random.default_rng(seed)).active_positions
    r = run_paper(sc, sbs, TD3Config(), seed, None, oracle=False, progress=False)
    by_mode: dict[str, list[tuple[float, float]]] = {"overlap": [], "sequential": []}
    for (t0, c0, e0), (t1, c1, e1) in zip(marks, marks[1:], strict=False):
        if e0 == e1:  # both gradient steps in one episode: no reset between them
            by_mode["sequential" if e0 % 2 == 1 else "overlap"].append((t1 - t0, c1 - c0))
    out: dict[str, Any] = {"rewards": r["episode_rewards"], "load": os.getloadavg()[0]}
    for mode, steps in by_mode.items():
        walls, cpus = np.array([w for w, _ in steps]), np.array([c for _, c in steps])
        out[mode] = {
            "steps": len(steps),
            "mean_wall_ms": 1e3 * walls.mean(),
            "median_wall_ms": 1e3 * float(np.median(walls)),
            "mean_main_cpu_ms": 1e3 * cpus.mean(),
        }
    return out


def step_costs(repeats: int) -> dict[str, float]:
    import numpy as np
    import torch
    import torch.nn.functional as F

    import thzcore
    from thzcore.train import TD3Config
    from thzcore.train.algorithm1 import make_paper_env, make_td3
    from thzcore.train.reward import ShiftedReward

    cfg = TD3Config()
    sc = thzcore.Scenario()
    env = make_paper_env(sc, thzcore.random_topology(sc, 6, 0), np.array([75.0, 75.0, 80.0]), cfg, 1)
    model = make_td3(ShiftedReward(env), cfg, 0)
    model.learn(total_timesteps=cfg.learning_starts + 50)  # a filled buffer, the logger set up

    from stable_baselines3 import TD3

    def sb3() -> None:
        TD3.train(model, 1, cfg.batch_size)

    def lean() -> None:
        model.train(1, cfg.batch_size)

    def autograd() -> None:  # LeanTD3 without the written-out passes
        model._written_out = lambda: None
        try:
            model.train(1, cfg.batch_size)
        finally:
            del model._written_out

    buf = model.replay_buffer
    n = buf.size()
    obs = torch.as_tensor(buf.observations[:n, 0])
    nxt = torch.as_tensor(buf.next_observations[:n, 0])
    act = torch.as_tensor(buf.actions[:n, 0])
    rew = torch.as_tensor(buf.rewards[:n, 0:1])
    gen = torch.Generator().manual_seed(0)
    actor, critic, actor_t, critic_t = model.actor, model.critic, model.actor_target, model.critic_target
    online = list(critic.parameters()) + list(actor.parameters())
    target = list(critic_t.parameters()) + list(actor_t.parameters())
    count = [0]

    def plain() -> None:
        idx = torch.randint(0, n, (cfg.batch_size,), generator=gen)
        o, a, r, o2 = obs[idx], act[idx], rew[idx], nxt[idx]
        with torch.no_grad():
            noise = (torch.randn(a.shape, generator=gen) * cfg.target_policy_noise).clamp(
                -cfg.target_noise_clip, cfg.target_noise_clip
            )
            a2 = (actor_t(o2) + noise).clamp(-1, 1)
            q_next = torch.min(*critic_t(o2, a2))
            y = r + cfg.gamma * q_next
        loss = sum(F.mse_loss(q, y) for q in critic(o, a))
        critic.optimizer.zero_grad()
        loss.backward()  # type: ignore[union-attr]
        critic.optimizer.step()
        count[0] += 1
        if count[0] % cfg.policy_delay == 0:
            actor_loss = -critic.q1_forward(o, actor(o)).mean()
            actor.optimizer.zero_grad()
            actor_loss.backward()
            actor.optimizer.step()
            with torch.no_grad():
                torch._foreach_mul_(target, 1 - cfg.tau)
                torch._foreach_add_(target, online, alpha=cfg.tau)

    o, a = obs[: cfg.batch_size], act[: cfg.batch_size]

    def passes() -> None:
        # forward and backward of the same nets, no optimizer, no sampling
        with torch.no_grad():
            critic_t(o, actor_t(o))
        loss = sum(q.mean() for q in critic(o, a))
        loss.backward()  # type: ignore[union-attr]
        count[0] += 1
        if count[0] % cfg.policy_delay == 0:
            critic.q1_forward(o, actor(o)).mean().backward()

    # interleaved, so that they see the same load, in a shuffled order each round (a fixed
    # order can lock onto the scheduler's time slices on a saturated machine)
    fns = {
        "sb3_ms": sb3,
        "autograd_ms": autograd,
        "lean_ms": lean,
        "plain_torch_ms": plain,
        "forward_backward_ms": passes,
    }
    times: dict[str, list[float]] = {k: [] for k in fns}
    order = np.random.default_rng(0)
    names = list(fns)
    for k in range(repeats + 20):
        for name in order.permutation(names):
            s = time.perf_counter()
            fns[name]()
            if k >= 20:
                times[name].append(time.perf_counter() - s)
    # SB3's step against LeanTD3's by CPU time, in alternating blocks of 50 steps: the median
    # block (the minimum of single steps above misses what contention does to each)
    block_fns = {"sb3_cpu_ms": sb3, "autograd_cpu_ms": autograd, "lean_cpu_ms": lean}
    blocks: dict[str, list[float]] = {k: [] for k in block_fns}
    for b in range(40):
        for name in list(block_fns)[:: 1 if b % 2 else -1]:
            fn = block_fns[name]
            c0 = time.process_time()
            for _ in range(50):
                fn()
            blocks[name].append((time.process_time() - c0) / 50)
    medians = {k: float(np.median(v)) * 1e3 for k, v in blocks.items()}
    # the minimum: on a shared machine most samples include time the process was not running
    return {**{k: min(v) * 1e3 for k, v in times.items()}, **medians, "load": os.getloadavg()[0]}


def run_child(variant: str, seed: int) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, __file__, "--child", variant, "--seed", str(seed)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=400, help="gradient steps timed per variant of the step bench")
    ap.add_argument(
        "--child",
        choices=("reference", "sb3-td3", "autograd", "sequential", "current", "step", "interleaved"),
        help=argparse.SUPPRESS,
    )
    args = ap.parse_args()
    if args.child == "step":
        print(json.dumps(step_costs(args.repeats)))
        return
    if args.child == "interleaved":
        print(json.dumps(interleaved(args.seed)))
        return
    if args.child:
        print(json.dumps(child(args.child, args.seed)))
        return

    print(f"load average at start {os.getloadavg()[0]:.1f} (2 cores here; 1 torch thread)")
    variants = ("reference", "sb3-td3", "autograd", "sequential", "current")
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    for _ in range(args.rounds):
        for variant in variants:
            r = run_child(variant, args.seed)
            runs[variant].append(r)
            after = r["run_s"] - r["training_s"] - r["construction_s"]
            # the outage calls beside gradient steps cost the run only the wait after the step
            rest = r["training_s"] - r["gradient_steps_s"] - r["outage_s"] - r["waited_s"]
            print(
                f"  {variant:10s} run {r['run_s']:6.2f} s = construction {r['construction_s']:5.2f}"
                f" + gradient steps {r['gradient_steps_s']:5.2f} + outage calls {r['outage_s']:5.2f}"
                f" ({r['outage_calls']}) + wait for the env steps beside the gradient steps {r['waited_s']:5.2f}"
                f" + rest of training {rest:5.2f} + after training {after:5.2f}"
                f"  (outage calls beside gradient steps: {r['outage_calls_beside']}, {r['outage_beside_s']:.2f} s;"
                f" gradient steps' CPU time {r['gradient_steps_cpu_s']:.2f} s;"
                f" CPU time {r['cpu_s']:.2f} s, every thread, {r['main_cpu_s']:.2f} s the main thread's;"
                f" imports before it {r['imports_s']:.2f} s,"
                f" first gradient step {r['first_gradient_step_s'] * 1e3:.1f} ms,"
                f" torch._dynamo imported: {r['compiler_imported']}, load {r['load']:.1f})"
            )
    ref, cur = runs["reference"], runs["current"]
    best = {v: min(r["run_s"] for r in runs[v]) for v in variants}
    print(
        f"best of {args.rounds}: reference {best['reference']:.2f} s, current with SB3's TD3 {best['sb3-td3']:.2f} s,"
        f" current without the overlap {best['sequential']:.2f} s,"
        f" current {best['current']:.2f} s: {best['reference'] / best['current']:.2f}x the reference"
    )
    same = all(r["rewards"] == ref[0]["rewards"] for v in variants for r in runs[v])
    same_hover = all(
        (r["convergence_episode"], r["hover_point"], r["hover_outage"])
        == (ref[0]["convergence_episode"], ref[0]["hover_point"], ref[0]["hover_outage"])
        for v in variants[1:]
        for r in runs[v]
    )
    print(
        f"episode rewards bit-identical in every run: {same}; convergence episode {cur[0]['convergence_episode']},"
        f" hover point {[round(v, 2) for v in cur[0]['hover_point']]}, hover outage {cur[0]['hover_outage']:.6f}"
        f" (same in all: {same_hover})"
    )
    s = json.loads(
        subprocess.run(
            [sys.executable, __file__, "--child", "step", "--repeats", str(args.repeats)],
            check=True,
            capture_output=True,
            text=True,
        )
        .stdout.strip()
        .splitlines()[-1]
    )
    print(
        f"one gradient step, fastest of {args.repeats}: SB3 {s['sb3_ms']:.2f} ms, LeanTD3 with autograd"
        f" {s['autograd_ms']:.2f} ms, LeanTD3 {s['lean_ms']:.2f} ms,"
        f" the same update in plain torch"
        f" {s['plain_torch_ms']:.2f} ms, forward + backward passes alone {s['forward_backward_ms']:.2f} ms"
        f" (load {s['load']:.1f})"
    )
    print(
        f"CPU time per gradient step, median of 40 alternating blocks of 50: SB3 {s['sb3_cpu_ms']:.3f} ms,"
        f" LeanTD3 with autograd {s['autograd_cpu_ms']:.3f} ms, LeanTD3 {s['lean_cpu_ms']:.3f} ms"
        f" ({1 - s['lean_cpu_ms'] / s['sb3_cpu_ms']:.1%} less than SB3)"
    )
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
