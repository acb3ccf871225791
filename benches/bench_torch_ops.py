"""What the torch operations of Algorithm 1's gradient step cost on this machine, and the
alternatives tried for them (issue 12, the fifth pass): the figures behind README's "Tried
and dropped".

Run: ``.venv/bin/python benches/bench_torch_ops.py``.

In one process, CPU time (medians of blocks), one torch thread unless said:

* ``torch.sqrt`` on 70 k positive floats, zeros and subnormals (Adam's denominator), and how
  many of its results differ from numpy's correctly rounded square root;
* a Python float operand against a cached float32 0-dim tensor (``flat_adam.scalar``), and
  whether the bits agree;
* the denominator as ``div_`` then ``add_`` against one ``addcdiv`` (same bits?);
* the critic's forward pass eager, eager with the transposed weights kept, and TorchScript
  (same bits?);
* the matrix products of the step's shapes;
* LeanTD3's gradient step with one and with two torch threads.

The load average is printed: on a shared machine only the ratios within a run mean much.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import torch


def cpu_us(fn: Callable[[], Any], n: int = 200, blocks: int = 15) -> float:
    """Median over blocks of the CPU time of one call, in microseconds."""
    times = []
    for _ in range(blocks):
        c = time.process_time()
        for _ in range(n):
            fn()
        times.append((time.process_time() - c) / n)
    return float(np.median(times)) * 1e6


def sqrt_costs() -> None:
    n = 69664  # the twin critics' flat buffer
    rng = np.random.default_rng(0)
    positive = torch.tensor(rng.uniform(1e-12, 1e-3, n).astype(np.float32))
    out = torch.empty(n)
    for name, x in (
        ("positive", positive),
        ("zeros", torch.zeros(n)),
        ("subnormal", torch.full((n,), 1e-40)),
    ):
        print(f"  torch.sqrt, 70 k {name:9s}: {cpu_us(lambda x=x: torch.sqrt(x, out=out)):7.1f} us")
    differ = np.mean(torch.sqrt(positive).numpy() != np.sqrt(positive.numpy()))
    print(f"  results that differ from numpy's correctly rounded sqrt: {differ:.1%}")


def scalar_costs() -> None:
    from thzcore.train.flat_adam import scalar

    x = torch.rand(69664)
    same = all(
        torch.equal(x.clone().mul_(v), x.clone().mul_(scalar(v)))
        and torch.equal(x.clone().div_(v), x.clone().div_(scalar(v)))
        for v in (0.999, 1 - 0.999**7, 0.995, 1e-8)
    )
    small = torch.rand(32, 1)
    print(
        f"  32 floats times a Python float {cpu_us(lambda: small * 0.99, n=2000):5.2f} us,"
        f" times a cached float32 0-dim tensor {cpu_us(lambda: small * scalar(0.99), n=2000):5.2f} us;"
        f" the same bits: {same}"
    )


def denominator_costs() -> None:
    n = 69664
    v = torch.rand(n) ** 4 * 1e-3
    v[torch.rand(n) < 0.1] = 0
    sq = torch.sqrt(v)
    out = torch.empty(n)
    c, eps = (1 - 0.999**100) ** 0.5, 1e-8
    ct, et = torch.tensor(c), torch.tensor(eps)

    def two() -> torch.Tensor:
        return torch.div(sq, c, out=out).add_(eps)

    def one() -> torch.Tensor:
        return torch.addcdiv(et, sq, ct, out=out)

    same = torch.equal(two().clone(), one().clone())
    print(f"  denominator div_ + add_ {cpu_us(two):6.1f} us, one addcdiv {cpu_us(one):6.1f} us; the same bits: {same}")


def forward_costs() -> None:
    from typing import List  # noqa: UP035 (TorchScript reads the annotation)

    gen = torch.Generator().manual_seed(0)
    weights = [
        torch.randn(256, 6, generator=gen),
        torch.randn(128, 256, generator=gen),
        torch.randn(1, 128, generator=gen),
    ]
    biases = [torch.randn(256, generator=gen), torch.randn(128, generator=gen), torch.randn(1, generator=gen)]
    transposed = [w.t() for w in weights]
    x = torch.randn(32, 6, generator=gen)

    def eager() -> torch.Tensor:
        h = x
        for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
            h = torch.addmm(b, h, w.t())
            if k < 2:
                h = torch.relu(h)
        return h

    def kept() -> torch.Tensor:
        h = x
        for k, (w, b) in enumerate(zip(transposed, biases, strict=True)):
            h = torch.addmm(b, h, w)
            if k < 2:
                h = torch.relu(h)
        return h

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.script is deprecated (FutureWarning)

        @torch.jit.script
        def scripted(h: torch.Tensor, ws: List[torch.Tensor], bs: List[torch.Tensor]) -> torch.Tensor:  # noqa: UP006
            for k in range(len(ws)):
                h = torch.addmm(bs[k], h, ws[k].t())
                if k < 2:
                    h = torch.relu(h)
            return h

    with torch.no_grad():
        for _ in range(5):  # past the profiling executor's first runs
            scripted(x, weights, biases)
        same = torch.equal(eager(), scripted(x, weights, biases))
        print(
            f"  critic forward eager {cpu_us(eager):5.1f} us, transposes kept {cpu_us(kept):5.1f} us,"
            f" TorchScript {cpu_us(lambda: scripted(x, weights, biases)):5.1f} us;"
            f" TorchScript the same bits: {same}"
        )


def product_costs() -> None:
    gen = torch.Generator().manual_seed(1)
    shapes = {
        "32x256 @ 256x128 (layer 2 forward)": (
            torch.randn(32, 256, generator=gen),
            torch.randn(128, 256, generator=gen).t(),
        ),
        "128x32 @ 32x256 (layer 2 weight gradient)": (
            torch.randn(32, 128, generator=gen).t(),
            torch.randn(32, 256, generator=gen),
        ),
        "32x128 @ 128x256 (layer 2 input gradient)": (
            torch.randn(32, 128, generator=gen),
            torch.randn(128, 256, generator=gen),
        ),
        "256x32 @ 32x6 (layer 1 weight gradient)": (
            torch.randn(32, 256, generator=gen).t(),
            torch.randn(32, 6, generator=gen),
        ),
        "32x6 @ 6x256 (layer 1 forward)": (torch.randn(32, 6, generator=gen), torch.randn(256, 6, generator=gen).t()),
    }
    for name, (a, b) in shapes.items():
        print(f"  {name:42s} {cpu_us(lambda a=a, b=b: torch.mm(a, b)):6.1f} us")


def thread_costs() -> None:
    import thzcore
    from thzcore.train import TD3Config
    from thzcore.train.algorithm1 import make_paper_env, make_td3
    from thzcore.train.reward import ShiftedReward

    cfg = TD3Config(outage_method="mc", outage_samples=256)  # the env's reward does not matter here
    sc = thzcore.Scenario()
    env = make_paper_env(sc, thzcore.random_topology(sc, 6, 0), np.array([75.0, 75.0, 80.0]), cfg, 1)
    model = make_td3(ShiftedReward(env), cfg, 0)
    model.learn(total_timesteps=cfg.learning_starts + 50)
    for threads in (1, 2, 1, 2):
        torch.set_num_threads(threads)
        wall, cpu = [], []
        for _ in range(10):
            w, c = time.perf_counter(), time.process_time()
            for _ in range(50):
                model.train(1, cfg.batch_size)
            wall.append((time.perf_counter() - w) / 50)
            cpu.append((time.process_time() - c) / 50)
        print(
            f"  LeanTD3 gradient step, {threads} torch thread(s): wall {np.median(wall) * 1e3:6.2f} ms,"
            f" CPU (all threads) {np.median(cpu) * 1e3:6.2f} ms"
        )
    torch.set_num_threads(1)


def main() -> None:
    torch.set_num_threads(1)
    print(
        f"load average at start {os.getloadavg()[0]:.1f}"
        f" (torch {torch.__version__}, {torch.backends.cpu.get_cpu_capability()})"
    )
    sqrt_costs()
    scalar_costs()
    denominator_costs()
    forward_costs()
    product_costs()
    thread_costs()
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
