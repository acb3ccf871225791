"""Outage of one noise-limited link with its SBS straight below the UAV, computed
without the core's quadrature: an independent reference for tests.

With no interference the link is in outage exactly where the normalised pattern
``G_a(Theta) < c`` (``c = gamma_th / SNR``). Straight below, the pattern separates:

* exact3d: ``u = -e_z``, ``x' = e_x``, ``y' = -e_y``, ``R^T u = (sin ty, -sin tx cos ty, .)``, so
  ``G_a = D^2(pi sin ty) D^2(pi sin tx cos ty)``;
* paper: ``G_a = D^2(pi sin tx) D^2(pi sin ty)``;

with ``D^2(psi) = (sin(N psi / 2) / (N sin(psi / 2)))^2``. For fixed ``ty`` the outage
set in ``tx`` is where ``D^2(pi u) < t``, ``u = s sin tx`` (``s = cos ty`` or 1) and
``t = c / D^2(pi sin ty)``: the complement of one interval per lobe of the 1-D pattern
whose peak exceeds ``t`` (main lobe: ``|u| < u_0(t)``; side lobe k: ``[u_a, u_b]``
around its peak, mirrored for ``u < 0``). Each lobe is unimodal, so its ends come
from bisection on its two monotone halves, and ``Pr_tx`` of an interval is a
difference of normal CDFs. The outer integral over ``ty`` runs by Gauss-Legendre
on pieces between the points where ``t`` equals a lobe peak or 1 (there an interval
appears or the whole line is in outage), with the substitution
``ty = a + (b - a) u^2 (3 - 2 u)`` that turns the square-root behaviour at such a
point into a smooth integrand.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special


def d2(n: int, psi: np.ndarray) -> np.ndarray:
    """``D_N(psi)^2`` from the sine ratio, 1 at ``psi = 0``."""
    psi = np.asarray(psi, dtype=np.float64)
    s = np.sin(psi / 2)
    small = np.abs(s) < 1e-300
    v = np.sin(n * psi / 2) / (n * np.where(small, 1.0, s))
    return np.where(small, 1.0, v * v)


def _bisect(f, lo: np.ndarray, hi: np.ndarray, iterations: int = 64) -> np.ndarray:
    """Root of ``f`` (vectorised, ``f(lo)`` and ``f(hi)`` of opposite signs)."""
    flo = f(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        same = np.sign(fm) == np.sign(flo)
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        flo = np.where(same, fm, flo)
    return 0.5 * (lo + hi)


def lobes(n: int) -> list[tuple[float, float, float, float]]:
    """``(start, peak, end, peak value)`` of every lobe of ``D^2(pi u)`` on ``u in [0, 1]``."""
    edges = [0.0] + [2 * k / n for k in range(1, n // 2 + 1)]
    if edges[-1] < 1.0:
        edges.append(1.0)
    out = [(0.0, 0.0, edges[1], 1.0)]
    for a, b in zip(edges[1:-1], edges[2:], strict=False):
        # peak: zero of the derivative, by bisection on a fine bracket
        u = np.linspace(a, b, 2001)
        k = int(np.argmax(d2(n, np.pi * u)))
        lo, hi = u[max(k - 1, 0)], u[min(k + 1, len(u) - 1)]
        for _ in range(100):
            m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
            if d2(n, np.pi * m1) < d2(n, np.pi * m2):
                lo = m1
            else:
                hi = m2
        peak = 0.5 * (lo + hi)
        out.append((a, peak, b, float(d2(n, np.pi * peak))))
    return out


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * special.erfc(-x / math.sqrt(2))


def _outage_given_ty(n: int, lob, t: np.ndarray, scale: np.ndarray, sigma: float) -> np.ndarray:
    """``Pr_tx[D^2(pi scale sin tx) < t]`` for ``tx ~ N(0, sigma^2)``, vectorised over ``t``."""
    keep = np.zeros_like(t)
    for lo, peak, hi, value in lob:
        on = value > t
        if not np.any(on):
            continue
        tt = np.where(on, t, 0.5 * value)

        def g(u, tt=tt):
            return d2(n, np.pi * u) - tt

        if lo == 0.0:
            ub = _bisect(g, np.zeros_like(tt), np.full_like(tt, hi))
            intervals = [(-ub, ub)]
        else:
            ua = _bisect(g, np.full_like(tt, lo), np.full_like(tt, peak))
            ub = _bisect(g, np.full_like(tt, peak), np.full_like(tt, hi))
            intervals = [(ua, ub), (-ub, -ua)]
        for a, b in intervals:
            a, b = np.maximum(a, -scale), np.minimum(b, scale)
            ta = np.arcsin(np.clip(a / scale, -1, 1))
            tb = np.arcsin(np.clip(b / scale, -1, 1))
            keep += np.where(on & (b > a), _normal_cdf(tb / sigma) - _normal_cdf(ta / sigma), 0.0)
    return np.where(t >= 1.0, 1.0, 1.0 - keep)


def outage_below(n: int, c: float, sigma: float, geometry: str, nodes: int = 64) -> float:
    """``Pr[G_a(Theta) < c]`` for the SBS straight below, ``Theta ~ N(0, sigma^2 I)`` (radians)."""
    lob = lobes(n)
    span = min(12 * sigma, 1.5)
    # breakpoints in ty > 0: where D^2(pi sin ty) equals c or c / (a lobe peak), and lobe edges
    levels = [c] + [c / v for (_, _, _, v) in lob if c / v < 1.0]
    cuts = {0.0}
    lev = np.array(levels)
    for lo, peak, hi, value in lob:
        if lo > 0:
            cuts.add(math.asin(lo))
        on = lev[lev < value]
        if on.size == 0:
            continue

        def g(u, on=on):
            return d2(n, np.pi * u) - on

        pieces = [(0.0, hi)] if lo == 0.0 else [(lo, peak), (peak, hi)]
        for pa, pb in pieces:
            u = _bisect(g, np.full_like(on, pa), np.full_like(on, pb))
            cuts.update(float(x) for x in np.arcsin(np.minimum(u, 1.0)))
    pts = np.array(sorted(p for p in cuts if p < span) + [span])
    x, w = np.polynomial.legendre.leggauss(nodes)
    v = 0.5 * (x + 1.0)  # nodes on [0, 1]
    s = v * v * (3 - 2 * v)
    ds = 6 * v * (1 - v)
    a, b = pts[:-1, None], pts[1:, None]
    ty = (a + (b - a) * s).ravel()
    jac = (0.5 * w * (b - a) * ds).ravel()
    gy = d2(n, np.pi * np.sin(ty))
    t = np.where(gy > 0, c / np.where(gy > 0, gy, 1.0), np.inf)
    scale = np.cos(ty) if geometry == "exact3d" else np.ones_like(ty)
    dens = np.exp(-ty * ty / (2 * sigma * sigma)) / (sigma * math.sqrt(2 * math.pi))
    return 2.0 * float(np.sum(jac * dens * _outage_given_ty(n, lob, t, scale, sigma)))  # even in ty
