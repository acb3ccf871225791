"""method="quadrature": the deterministic polar quadrature outage estimator (issue 6).

Checked against Monte Carlo on seeded random topologies, against an independent
computation of a single noise-limited link whose outage region is the outside of
the main-lobe contour (outages 1e-6..1e-9 that Monte Carlo cannot see), against
the exact boresight indicator when there is no fluctuation, and against a tight
run of itself for the honesty of its error estimate.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import integrate, optimize

import thzcore
from single_link_reference import outage_below
from thzcore.outage import METHODS

MC_SAMPLES = 2_000_000


def test_the_default_estimator_is_monte_carlo_and_quadrature_is_deterministic():
    sc, uav, sbs = thzcore.Scenario(), [70.0, 80.0, 60.0], [[30.0, 40.0], [120.0, 50.0]]
    default = thzcore.outage(sc, uav, sbs, samples=4096, seed=5)
    mc = thzcore.outage(sc, uav, sbs, samples=4096, seed=5, method="mc")
    assert default.method == "mc" and np.array_equal(default.per_link, mc.per_link)
    other_seed = thzcore.outage(sc, uav, sbs, samples=4096, seed=6)
    assert not np.array_equal(default.per_link, other_seed.per_link)  # MC draws depend on the seed
    q = [thzcore.outage(sc, uav, sbs, samples=4096, seed=s, method="quadrature").per_link for s in (5, 6)]
    assert np.array_equal(q[0], q[1]) and not np.array_equal(q[0], mc.per_link)
    assert set(METHODS) == {"mc", "quadrature"}


def _random_cases():
    """20 seeded topologies: both geometries, NLoS blocked or 10 dB excess loss,
    1-6 SBSs, and a jitter chosen so that the worst link spans ~1e-1..1e-4."""
    rng = np.random.default_rng(20261212)
    sigmas = np.geomspace(2.6, 0.85, 20)
    cases = []
    for k in range(20):
        nlos = None if k % 3 else 10.0
        sc = thzcore.Scenario(sigma_theta_deg=float(sigmas[k]), nlos_loss_db=nlos)
        m = int(rng.integers(1, 7))
        sbs = thzcore.random_topology(sc, m, seed=100 + k)
        uav = np.array([rng.uniform(30, 120), rng.uniform(30, 120), rng.uniform(40, 120)])
        cases.append((sc, uav, sbs, ("exact3d", "paper")[k % 2]))
    return cases


@pytest.mark.slow
def test_quadrature_agrees_with_monte_carlo_on_20_random_topologies():
    worst = []
    for k, (sc, uav, sbs, geometry) in enumerate(_random_cases()):
        q = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature")
        mc = thzcore.outage(sc, uav, sbs, samples=MC_SAMPLES, seed=k + 1, geometry=geometry)
        np.testing.assert_array_equal(q.p_los, mc.p_los)
        # Conditional LoS outage: binomial standard error, floored at one count.
        p = mc.outage_given_los
        se = np.sqrt(np.maximum(p * (1 - p), 1.0 / MC_SAMPLES) / MC_SAMPLES)
        gap = np.abs(q.outage_given_los - p)
        assert np.all(gap <= 4 * se + q.stderr), (k, geometry, q.outage_given_los, p, se)
        # Mixed per-link outage (exercises the NLoS branch): Monte Carlo's own stderr.
        se_mix = np.maximum(mc.stderr, 1.0 / MC_SAMPLES)
        assert np.all(np.abs(q.per_link - mc.per_link) <= 4 * se_mix + q.stderr), (k, geometry)
        worst.append(q.outage_given_los.max())
    # the cases cover the requested range of outages
    assert min(worst) < 3e-4 and max(worst) > 5e-2, worst


def _single_link_case(geometry: str, c: float, target: float):
    """One SBS straight below a UAV at 60 m, NLoS blocked, no interference.

    The core's outage test is ``S < gamma_th N``, i.e. ``G_a(Theta) < c`` with
    ``c = gamma_th / SNR_boresight``; ``gamma_th`` is chosen to give the wanted ``c``.
    The pattern toward the SBS, derived from docs/model.md#geometry by hand:
    * exact3d: u = -e_z, x' = e_x, y' = z' x x' = -e_y, R = R_y(ty) R_x(tx), so
      R^T u = (sin ty, -sin tx cos ty, -cos tx cos ty) and
      G_a = D(pi sin ty)^2 D(pi sin tx cos ty)^2;
    * paper: theta_ii = 0, G_a = D(pi sin tx)^2 D(pi sin ty)^2.
    With c = 0.5 or 0.3 (far above the -13 dB side lobes) and a jitter of a fraction
    of a degree the outage region is the outside of the main-lobe contour, which is
    star-shaped: along each direction w the gain falls monotonically to the first
    null. sigma is chosen to put the outage near ``target``.
    """
    n = 20
    uav, sbs = np.array([75.0, 75.0, 60.0]), np.array([[75.0, 75.0]])

    def d2(psi):
        s = np.sin(psi / 2)
        return 1.0 if abs(s) < 1e-300 else (np.sin(n * psi / 2) / (n * s)) ** 2

    def gain(tx, ty):
        if geometry == "exact3d":
            return d2(np.pi * np.sin(ty)) * d2(np.pi * np.sin(tx) * np.cos(ty))
        return d2(np.pi * np.sin(tx)) * d2(np.pi * np.sin(ty))

    base = thzcore.Scenario(n_uav=n, n_sbs=n)
    snr = thzcore.link_budget(base, uav, sbs).snr[0]
    sc = base.replace(gamma_th_db=10 * math.log10(c * snr))
    c_exact = sc.gamma_th / snr

    def r0(w):
        # first radius along w where G_a falls to c (main lobe ends well before 0.09 rad)
        return optimize.brentq(
            lambda r: gain(r * np.cos(w), r * np.sin(w)) - c_exact, 0.0, 0.09, xtol=1e-15, rtol=1e-15
        )

    sigma = r0(0.3) / math.sqrt(2 * math.log(1 / target))
    sc = sc.replace(sigma_theta_deg=math.degrees(sigma))
    sigma = sc.sigma_theta_rad

    def integrand(w):
        return math.exp(-(r0(w) ** 2) / (2 * sigma**2)) / (2 * math.pi)

    ref, abserr = integrate.quad(integrand, 0.0, 2 * math.pi, epsabs=0.0, epsrel=1e-13, limit=200)
    assert abserr < 1e-11 * ref
    return sc, uav, sbs, ref


@pytest.mark.parametrize("geometry,c", [("exact3d", 0.5), ("paper", 0.3)])
@pytest.mark.parametrize("target", [1e-6, 1e-7, 1e-8, 1e-9])
def test_rare_outage_of_a_single_link_matches_the_main_lobe_contour(geometry, c, target):
    sc, uav, sbs, ref = _single_link_case(geometry, c, target)
    assert target / 5 < ref < target * 5
    res = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature", rtol=1e-8, atol=1e-15)
    q = res.outage_given_los[0]
    assert abs(q - ref) <= 1e-7 * ref, (q, ref)
    # the reported error (stderr / p_los: NLoS blocked) covers the actual one
    assert res.stderr[0] / res.p_los[0] <= 1e-8 * ref + 1e-15
    # P_out mixes in the blocked NLoS state analytically
    assert res.per_link[0] == pytest.approx(1 - res.p_los[0] * (1 - q), rel=1e-15)
    # at 2e6 draws Monte Carlo sees nothing
    assert thzcore.outage(sc, uav, sbs, samples=MC_SAMPLES, seed=3, geometry=geometry).outage_given_los[0] == 0.0


# Issue 12: one SBS straight below the UAV at 60 m, 10 W, gamma_th = -10 dB. The margin
# at boresight is about 59 dB, so the link is in outage only in narrow bands around the
# nulls of its pattern (a few 1e-4 rad wide, against a scan step of 6e-3 rad).
NULL_BAND_UAV, NULL_BAND_SBS = [75.0, 75.0, 60.0], [[75.0, 75.0]]


def _null_band_case(sigma_deg: float, geometry: str) -> tuple[thzcore.Scenario, float]:
    sc = thzcore.Scenario(sigma_theta_deg=sigma_deg, pt_w=10.0, gamma_th_db=-10.0)
    c = sc.gamma_th / thzcore.link_budget(sc, NULL_BAND_UAV, NULL_BAND_SBS).snr[0]
    return sc, outage_below(20, c, sc.sigma_theta_rad, geometry)


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
@pytest.mark.parametrize("sigma_deg", [2.0, 3.0, 5.0])
def test_null_bands_of_a_high_margin_link_match_an_independent_integral(sigma_deg, geometry):
    """The quadrature against a 1-D integral of closed-form conditional outages
    (tests/single_link_reference.py): within its tolerance, and its error estimate
    covers the actual error. Before issue 12 the quadrature gave 2.09e-4 at 2 deg
    (15 % low) with an estimate 200x below the error."""
    sc, ref = _null_band_case(sigma_deg, geometry)
    if (sigma_deg, geometry) == (2.0, "exact3d"):
        # the references: 1e8-draw Monte Carlo 2.46e-4, a fine polar grid 2.48e-4
        assert 2.46e-4 < ref < 2.49e-4, ref
    for rtol in (1e-2, 1e-3):
        res = thzcore.outage(sc, NULL_BAND_UAV, NULL_BAND_SBS, geometry=geometry, method="quadrature", rtol=rtol)
        q, reported = res.outage_given_los[0], res.stderr[0] / res.p_los[0]
        assert abs(q - ref) <= rtol * ref, (rtol, q, ref)
        assert abs(q - ref) <= reported, (rtol, q, ref, reported)


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
def test_null_band_reference_agrees_with_monte_carlo(geometry):
    # the reference itself against 4e6 draws (5 deg: outage ~1.2e-2, 0.5 % standard error)
    sc, ref = _null_band_case(5.0, geometry)
    n = 4_000_000
    mc = thzcore.outage(sc, NULL_BAND_UAV, NULL_BAND_SBS, samples=n, seed=12, geometry=geometry)
    p = mc.outage_given_los[0]
    assert abs(p - ref) < 4 * math.sqrt(ref * (1 - ref) / n), (p, ref)


def _threshold_between(sinr_values) -> float:
    """gamma_th in dB halfway (in dB) between the 3rd and 4th smallest SINR, so both states occur."""
    v = np.sort(10 * np.log10(sinr_values))
    return float(0.5 * (v[2] + v[3]))


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
def test_without_fluctuation_the_outage_is_the_boresight_indicator(geometry):
    base = thzcore.Scenario(sigma_theta_deg=0.0, nlos_loss_db=3.0)
    uav, sbs = [75.0, 75.0, 120.0], thzcore.random_topology(base, 6, seed=9)
    zero = np.zeros(1)
    gamma_db = _threshold_between(thzcore.sinr(base, uav, sbs, zero, zero, geometry=geometry)[0])
    sc = base.replace(gamma_th_db=gamma_db)
    res = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature")
    los = thzcore.sinr(sc, uav, sbs, zero, zero, geometry=geometry, los=True)[0]
    nlos = thzcore.sinr(sc, uav, sbs, zero, zero, geometry=geometry, los=False)[0]
    q_los = (los < sc.gamma_th).astype(float)
    q_nlos = (nlos < sc.gamma_th).astype(float)
    assert q_los.sum() == 3
    np.testing.assert_array_equal(res.outage_given_los, q_los)
    np.testing.assert_array_equal(res.per_link, res.p_los * q_los + (1 - res.p_los) * q_nlos)
    np.testing.assert_array_equal(res.stderr, 0.0)


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
def test_isotropic_elements_give_an_outage_of_exactly_zero_or_one(geometry):
    # N = 1: the pattern is 1 in every direction, so a 2 deg jitter changes nothing
    # and the outage is the boresight indicator.
    base = thzcore.Scenario(n_uav=1, n_sbs=1, pt_w=[1.0, 0.5, 0.2, 0.1, 0.05, 0.02])
    uav, sbs = [75.0, 75.0, 50.0], thzcore.random_topology(base, 6, seed=5)
    zero = np.zeros(1)
    sc = base.replace(gamma_th_db=_threshold_between(thzcore.sinr(base, uav, sbs, zero, zero, geometry=geometry)[0]))
    boresight = thzcore.sinr(sc, uav, sbs, zero, zero, geometry=geometry)[0]
    res = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature")
    np.testing.assert_array_equal(res.outage_given_los, (boresight < sc.gamma_th).astype(float))


def test_error_estimate_is_honest_where_side_lobes_matter():
    """High power and a wide jitter: outage intervals at side-lobe nulls and
    re-entries. The rtol = 1e-2 and 1e-3 answers must lie within their tolerance
    of a converged 1e-5 reference and within their own reported error (the
    estimate bounds the error: an estimate 20x too small fails here)."""
    for k, geometry in enumerate(["exact3d", "paper"]):
        sc = thzcore.Scenario(sigma_theta_deg=3.0, pt_w=1.0, nlos_loss_db=6.0)
        sbs = thzcore.random_topology(sc, 4, seed=31 + k)
        uav = [70.0, 80.0, 70.0]
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the reference must converge
            ref = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature", rtol=1e-5)
        for rtol in (1e-2, 1e-3):
            res = thzcore.outage(sc, uav, sbs, geometry=geometry, method="quadrature", rtol=rtol)
            assert np.all(np.abs(res.outage_given_los - ref.outage_given_los) <= rtol * ref.outage_given_los + 1e-12)
            assert np.all(np.abs(res.per_link - ref.per_link) <= rtol * ref.per_link + 1e-12)
            assert np.all(res.stderr > 0)
            reported = res.stderr / res.p_los
            assert np.all(np.abs(res.outage_given_los - ref.outage_given_los) <= reported)


def test_quadrature_is_deterministic_and_batches_equal_single_calls():
    sc = thzcore.Scenario(nlos_loss_db=15.0)
    sbs = thzcore.random_topology(sc, 5, seed=4)
    uavs = np.array([[75.0, 75.0, 80.0], [40.0, 100.0, 55.0]])
    singles = [thzcore.outage(sc, u, sbs, method="quadrature") for u in uavs]
    again = thzcore.outage(sc, uavs[0], sbs, method="quadrature")
    np.testing.assert_array_equal(singles[0].per_link, again.per_link)
    batch = thzcore.outage_many(sc, uavs, sbs, method="quadrature")
    assert batch.method == "quadrature"
    jobs = thzcore.outage_jobs(sc, [(u, sbs) for u in uavs], method="quadrature")
    for k, s in enumerate(singles):
        np.testing.assert_array_equal(batch.per_link[k], s.per_link)
        np.testing.assert_array_equal(batch.stderr[k], s.stderr)
        np.testing.assert_array_equal(jobs[k].per_link, s.per_link)
        assert jobs[k].method == "quadrature"


def test_quadrature_positions_entry_point_equals_single_calls_field_by_field():
    # The one-call entry point for K positions against K single calls: every field.
    sc = thzcore.Scenario(nlos_loss_db=10.0)
    sbs = thzcore.random_topology(sc, 3, seed=8)
    uavs = np.array([[60.0, 70.0, 50.0], [100.0, 30.0, 90.0], [20.0, 120.0, 70.0]])
    d = thzcore._core.outage_quadrature_positions(sc.core, uavs, sbs, rtol=1e-2)
    assert d["per_link"].shape == (3, 3) and d["converged"].shape == (3,)
    total = 0
    for k, u in enumerate(uavs):
        one = thzcore._core.outage_quadrature(sc.core, u, sbs, rtol=1e-2)
        for key in ("per_link", "stderr", "p_los", "outage_given_los", "error_given_los", "error_given_nlos"):
            np.testing.assert_array_equal(d[key][k], one[key], err_msg=key)
        np.testing.assert_array_equal(d["outage_given_nlos"][k], one["outage_given_nlos"])
        assert (d["converged"][k], d["levels"][k], d["directions"][k]) == (
            one["converged"],
            one["levels"],
            one["directions"],
        )
        total += one["samples"]
    assert d["samples"] == total


@pytest.mark.parametrize(
    "uavs,match",
    [
        (np.zeros(3), r"uavs"),
        (np.zeros((2, 2)), r"uavs"),
        (np.array([[75.0, 75.0, 80.0], [75.0, 75.0, float("nan")]]), r"uavs"),
        (np.array([[75.0, 75.0, 80.0], [77.0, 76.9, 0.0]]), r"uavs\[1\]"),
    ],
)
def test_quadrature_positions_reject_bad_positions_by_name(uavs, match):
    sc = thzcore.Scenario()
    sbs = np.array([[77.0, 76.9], [142.3, 45.9]])
    with pytest.raises(ValueError, match=match):
        thzcore.outage_many(sc, uavs, sbs, method="quadrature")


def test_unconverged_quadrature_warns():
    # An unreachable tolerance at the level cap: the estimate comes back with a warning.
    sc = thzcore.Scenario(sigma_theta_deg=5.0, pt_w=1.0)
    sbs = thzcore.random_topology(sc, 2, seed=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = thzcore.outage(sc, [75, 75, 60], sbs, method="quadrature", rtol=0.0, atol=1e-15)
    assert any(issubclass(w.category, RuntimeWarning) and "tolerance" in str(w.message) for w in caught)
    assert np.all(np.isfinite(res.per_link)) and np.all(res.stderr > 0)


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        (dict(method="quadrature", rtol=-0.1), ValueError, r"rtol = -0.1 is out of range: allowed \[0, 0.5\]"),
        (dict(method="quadrature", rtol=0.9), ValueError, "rtol"),
        (dict(method="quadrature", rtol=float("nan")), ValueError, "rtol"),
        (dict(method="quadrature", atol=0.0), ValueError, r"atol = 0 is out of range: allowed \[1e-15, 0.5\]"),
        (dict(method="quadrature", atol=float("inf")), ValueError, "atol"),
        (dict(method="quadrature", rtol="1e-3"), TypeError, "rtol"),
        (dict(method="quadrature", atol=True), TypeError, "atol"),
        (dict(rtol=1e-3), ValueError, "rtol applies only to method='quadrature'"),
        (dict(method="quadrature", geometry="flat"), ValueError, "geometry"),
    ],
)
def test_bad_quadrature_arguments_are_rejected(kwargs, exc, match):
    sc = thzcore.Scenario()
    with pytest.raises(exc, match=match):
        thzcore.outage(sc, [75.0, 75.0, 80.0], [[70.0, 70.0]], **kwargs)
