"""Array pattern and G0: limits and an independent identity."""

import math

import numpy as np
import pytest

import thzcore


def test_g0_lattice_sum_matches_sphere_quadrature_for_n_1_to_32():
    for n in range(1, 33):
        quad, _ = thzcore.g0_quadrature(n, rtol=1e-12)
        exact = thzcore.g0(n)
        assert abs(quad - exact) / exact < 1e-9, n


def test_g0_of_a_single_element_is_one():
    assert thzcore.g0(1) == pytest.approx(1.0, abs=1e-15)


def test_g0_of_20_is_the_reference_27_85_dbi():
    assert thzcore.g0(20) == pytest.approx(609.988, abs=1e-3)
    assert 10 * math.log10(thzcore.g0(20)) == pytest.approx(27.85, abs=0.005)


def test_g0_matches_an_independent_numpy_lattice_sum():
    import numpy_reference as ref

    for n in (2, 7, 20, 31):
        assert thzcore.g0(n) == pytest.approx(ref.g0_lattice(n), rel=1e-12)


def test_gain_is_one_at_boresight_and_zero_at_the_first_null():
    n = 20
    assert thzcore.array_gain(n, 0.0, 0.0) == pytest.approx(1.0, abs=1e-15)
    # d = lambda/2: psi = pi sin(theta); first null at sin(theta) = 2/N -> psi = 2 pi / N
    null = math.pi * 2.0 / n
    assert thzcore.array_gain(n, null, 0.0) < 1e-28
    assert thzcore.array_gain(n, 0.0, -null) < 1e-28


def test_gain_is_finite_at_the_removable_singularities():
    n = 20
    psi = np.array([0.0, 1e-300, 1e-12, 2 * math.pi, -2 * math.pi, 4 * math.pi])
    g = thzcore.array_gain(n, psi, np.zeros_like(psi))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, 1.0, atol=1e-12)


def test_gain_matches_the_sine_ratio_away_from_singularities():
    n = 13
    rng = np.random.default_rng(0)
    px, py = rng.uniform(-3, 3, (2, 1000))

    def d(p):
        return np.sin(n * p / 2) / (n * np.sin(p / 2))

    np.testing.assert_allclose(thzcore.array_gain(n, px, py), (d(px) * d(py)) ** 2, atol=1e-13)


def test_gain_broadcasts_and_stays_in_unit_interval():
    g = thzcore.array_gain(20, np.linspace(-7, 7, 101)[:, None], np.linspace(-7, 7, 51)[None, :])
    assert g.shape == (101, 51)
    assert np.all((g >= 0) & (g <= 1 + 1e-15))


def test_half_power_beamwidth_is_about_5_1_degrees():
    n = 20
    # Bisect the -3 dB point of the principal cut G_a(pi sin t, 0) = 1/2.
    lo, hi = 0.0, math.asin(2 / n)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if thzcore.array_gain(n, math.pi * math.sin(mid), 0.0) > 0.5:
            lo = mid
        else:
            hi = mid
    assert math.degrees(2 * lo) == pytest.approx(5.1, abs=0.05)
