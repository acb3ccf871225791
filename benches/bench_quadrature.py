"""Quadrature vs Monte Carlo outage (issue 6), in one run.

1. Time to reach 1% relative error on the worst link's conditional outage
   Pr[outage | LoS] for six links, at outages ~1e-2 and ~1e-4: quadrature with
   rtol = 1e-2 (its actual error checked against a rtol = 1e-7 run) against
   Monte Carlo with the n = (1 - p) / (p 0.01^2) draws that give a 1% standard
   error, actually run.
2. Agreement with Monte Carlo at 1e7 draws on the 20 seeded topologies of
   tests/test_quadrature.py: the largest |difference| / standard error.

Usage: .venv/bin/python benches/bench_quadrature.py [--skip-agreement] [--agreement-samples N]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

import thzcore

# The six SBSs of benches/core.rs under a UAV at 80 m.
SBS = np.array([[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]])
UAV = np.array([75.0, 75.0, 80.0])


def worst_q(sigma_deg: float, geometry: str, pt_w: float) -> float:
    sc = thzcore.Scenario(sigma_theta_deg=sigma_deg, pt_w=pt_w)
    return float(thzcore.outage(sc, UAV, SBS, geometry=geometry, method="quadrature", rtol=1e-6).outage_given_los.max())


def sigma_for(target: float, geometry: str, pt_w: float) -> float:
    """Jitter (deg) at which the worst link's conditional outage is ``target`` (bisection)."""
    lo, hi = 0.3, 10.0
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        if worst_q(mid, geometry, pt_w) < target:
            lo = mid
        else:
            hi = mid
    return round(0.5 * (lo + hi), 3)


def best_time(fn, repeats: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def speed(geometry: str, target: float, pt_w: float) -> dict:
    sigma = sigma_for(target, geometry, pt_w)
    sc = thzcore.Scenario(sigma_theta_deg=sigma, pt_w=pt_w)
    ref = thzcore.outage(sc, UAV, SBS, geometry=geometry, method="quadrature", rtol=1e-7)
    i = int(np.argmax(ref.outage_given_los))
    p = float(ref.outage_given_los[i])
    tq, q = best_time(lambda: thzcore.outage(sc, UAV, SBS, geometry=geometry, method="quadrature", rtol=1e-2), 5)
    q_err = abs(q.outage_given_los[i] - p) / p
    n = math.ceil((1 - p) / (p * 0.01**2))
    tm, mc = best_time(lambda: thzcore.outage(sc, UAV, SBS, samples=n, seed=1, geometry=geometry), 1)
    m_err = abs(mc.outage_given_los[i] - p) / p
    return dict(
        geometry=geometry,
        pt_w=pt_w,
        sigma_deg=sigma,
        p=p,
        quad_s=tq,
        quad_evals=q.samples,
        quad_relerr=q_err,
        quad_reported=q.stderr[i] / q.p_los[i] / p,
        mc_samples=n,
        mc_s=tm,
        mc_relerr=m_err,
        speedup=tm / tq,
    )


def agreement(samples: int) -> tuple[float, float, float, int]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_quadrature import _random_cases  # the same seeded cases as the test

    zmax, tq_total, tm_total, links = 0.0, 0.0, 0.0, 0
    worst = []
    for k, (sc, uav, sbs, geometry) in enumerate(_random_cases()):
        t = time.perf_counter()
        q = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature")
        tq_total += time.perf_counter() - t
        t = time.perf_counter()
        mc = thzcore.outage(sc, uav, sbs, samples=samples, seed=k + 1, geometry=geometry)
        tm_total += time.perf_counter() - t
        p = mc.outage_given_los
        se = np.sqrt(np.maximum(p * (1 - p), 1.0 / samples) / samples)
        z = np.abs(q.outage_given_los - p) / se
        zmax = max(zmax, float(z.max()))
        links += len(p)
        worst.append(float(q.outage_given_los.max()))
        print(
            f"  {k:2d} {geometry:7s} sigma={sc.sigma_theta_deg:.3f} M={len(p)} worst q={worst[-1]:.3e} "
            f"max|z|={z.max():.2f}"
        )
    print(f"  worst-link outages span {min(worst):.2e} .. {max(worst):.2e}")
    return zmax, tq_total, tm_total, links


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skip-agreement", action="store_true")
    ap.add_argument("--agreement-samples", type=int, default=10_000_000)
    args = ap.parse_args()

    print("time to 1% relative error, worst of 6 links (quadrature: best of 5; MC: one run at n = (1-p)/(p 1e-4))")
    # 10 mW (the default: main-lobe-limited outage) in both geometries, and 1 W
    # (20 dB more margin: outage at side-lobe nulls and re-entries, the hard case).
    for geometry, pt_w in (("exact3d", 0.01), ("paper", 0.01), ("exact3d", 1.0)):
        for target in (1e-2, 1e-4):
            r = speed(geometry, target, pt_w)
            print(
                f"  {r['geometry']:7s} pt={r['pt_w']:g} W sigma={r['sigma_deg']:.3f} deg p={r['p']:.3e}: "
                f"quadrature {r['quad_s'] * 1e3:.2f} ms ({r['quad_evals']} evals, rel err {r['quad_relerr']:.1e}, "
                f"reported {r['quad_reported']:.1e}); MC {r['mc_s']:.2f} s ({r['mc_samples']:.2e} draws, "
                f"rel err {r['mc_relerr']:.1e}); speed-up {r['speedup']:.0f}x"
            )
    if not args.skip_agreement:
        print(f"agreement with Monte Carlo at {args.agreement_samples:.0e} draws (20 seeded topologies)")
        zmax, tq, tm, links = agreement(args.agreement_samples)
        print(
            f"  {links} links: max |quadrature - MC| / stderr = {zmax:.2f}; time quadrature {tq:.2f} s, MC {tm:.1f} s"
        )


if __name__ == "__main__":
    main()
