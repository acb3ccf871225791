"""Link budget, SINR and geometry against hand computations and a second implementation."""

import math

import numpy as np
import pytest

import thzcore

C = 299_792_458.0
K_B = 1.380649e-23


def friis_snr(sc, distance):
    lam = C / sc.fc_hz
    g0 = thzcore.g0(20)
    path = (lam / (4 * math.pi * distance)) ** 2 * math.exp(-sc.k_abs * distance)
    noise = K_B * sc.temperature_k * sc.bandwidth_hz * 10 ** (sc.noise_figure_db / 10)
    return sc.pt_w * g0 * g0 * path / noise


def test_noise_floor_is_minus_64_dbm(scenario):
    assert scenario.noise_power_dbm == pytest.approx(-63.975, abs=0.01)


def test_single_link_without_fluctuation_gives_the_friis_snr(scenario):
    uav, sbs = [40.0, 50.0, 70.0], [[100.0, 20.0]]
    dist = math.dist(uav, [100.0, 20.0, 0.0])
    want = friis_snr(scenario, dist)
    got = thzcore.sinr(scenario, uav, sbs, [0.0], [0.0])[0, 0]
    assert got == pytest.approx(want, rel=1e-12)
    budget = thzcore.link_budget(scenario, uav, sbs)
    assert budget.distance_m[0] == pytest.approx(dist, rel=1e-14)
    assert budget.snr[0] == pytest.approx(want, rel=1e-12)
    assert budget.elevation_deg[0] == pytest.approx(math.degrees(math.atan2(70.0, math.hypot(60.0, 30.0))))


def test_los_probability_is_al_hourani(scenario):
    uav, sbs = [0.0, 0.0, 50.0], [[50.0, 0.0], [10.0, 0.0]]
    b = thzcore.link_budget(scenario, uav, sbs)
    for k, horiz in enumerate([50.0, 10.0]):
        elev = math.degrees(math.atan(50.0 / horiz))
        want = 1 / (1 + 9.61 * math.exp(-0.16 * (elev - 9.61)))
        assert b.p_los[k] == pytest.approx(want, rel=1e-13)


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
@pytest.mark.parametrize("los, nlos_loss_db", [(True, None), (False, 10.0), (False, None)])
def test_sinr_equals_the_numpy_reference_on_the_same_draws(scenario, geometry, los, nlos_loss_db):
    import numpy_reference as ref

    sc = scenario.replace(nlos_loss_db=nlos_loss_db)
    sbs = thzcore.random_topology(sc, 6, seed=5)
    uav = np.array([70.0, 80.0, 90.0])
    tx, ty = thzcore.fluctuation_samples(sc, 3000, seed=2)
    ours = thzcore.sinr(sc, uav, sbs, tx, ty, geometry=geometry, los=los)
    theirs = ref.sinr(uav, sbs, tx, ty, geometry=geometry, los=los, nlos_loss_db=nlos_loss_db)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)


@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
@pytest.mark.parametrize("nlos_loss_db", [None, 6.0])
def test_monte_carlo_counts_the_same_outages_as_the_numpy_reference(scenario, geometry, nlos_loss_db):
    """On the same draws both implementations count the same outage events: equal to round-off,
    with NLoS blocked or mixed in, in both geometries, on the paper's geometry of a 150 m area."""
    import numpy_reference as ref

    sc = scenario.replace(nlos_loss_db=nlos_loss_db)
    for seed in range(3):
        sbs = thzcore.random_topology(sc, 6, seed=10 + seed)
        uav = np.array([60.0 + 10 * seed, 75.0, 60.0 + 20 * seed])
        res = thzcore.outage(sc, uav, sbs, samples=20_000, seed=seed, geometry=geometry)
        tx, ty = thzcore.fluctuation_samples(sc, 20_000, seed=seed)
        want = ref.outage(uav, sbs, tx, ty, geometry=geometry, nlos_loss_db=nlos_loss_db)
        np.testing.assert_allclose(res.per_link, want, atol=1e-12)
        assert 0.0 < want.min() and want.max() < 1.0  # a case where counting matters


def test_nlos_sinr_is_zero_when_blocked_and_scaled_by_the_excess_loss(scenario):
    uav, sbs = [75.0, 75.0, 80.0], [[60.0, 70.0], [100.0, 90.0]]
    tx, ty = [0.01, -0.02], [0.0, 0.03]
    assert np.all(thzcore.sinr(scenario, uav, sbs, tx, ty, los=False) == 0.0)
    lossy = scenario.replace(nlos_loss_db=10.0)
    los = thzcore.sinr(lossy, uav, sbs, tx, ty, los=True)
    nlos = thzcore.sinr(lossy, uav, sbs, tx, ty, los=False)
    # gamma = S / (I + N). NLoS scales S and I by eta = 10^(-L/10), so
    # 1/gamma_nlos - 1/gamma_los = (1/eta - 1) N / S: for two losses the ratio of these
    # differences is (10^(L2/10) - 1) / (10^(L1/10) - 1), whatever S, I and N are.
    deeper = scenario.replace(nlos_loss_db=20.0)
    nlos2 = thzcore.sinr(deeper, uav, sbs, tx, ty, los=False)
    np.testing.assert_allclose((1 / nlos2 - 1 / los) / (1 / nlos - 1 / los), (100 - 1) / (10 - 1), rtol=1e-9)
    # One link has no interference: gamma = S / N, so NLoS is exactly eta times LoS.
    alone = [[60.0, 70.0]]
    ratio = thzcore.sinr(lossy, uav, alone, tx, ty, los=False) / thzcore.sinr(lossy, uav, alone, tx, ty, los=True)
    np.testing.assert_allclose(ratio, 0.1, rtol=1e-12)
    # no excess loss: NLoS is LoS
    flat = scenario.replace(nlos_loss_db=0.0)
    np.testing.assert_array_equal(thzcore.sinr(flat, uav, sbs, tx, ty, los=False), thzcore.sinr(flat, uav, sbs, tx, ty))


def test_exact3d_equals_paper_geometry_for_collinear_sbs_without_fluctuation(scenario):
    # SBSs on a line parallel to x through the UAV's footprint: both geometries see
    # the same true angle between the links, so the interference gains coincide.
    uav, sbs = [75.0, 75.0, 100.0], [[40.0, 75.0], [70.0, 75.0], [120.0, 75.0]]
    exact = thzcore.sinr(scenario, uav, sbs, [0.0], [0.0], geometry="exact3d")
    paper = thzcore.sinr(scenario, uav, sbs, [0.0], [0.0], geometry="paper")
    np.testing.assert_allclose(exact, paper, rtol=1e-9)


def test_paper_geometry_adds_the_fluctuation_with_one_sign_for_both_links(scenario):
    # Two SBSs on a line parallel to x: the in-plane angles add exactly in both
    # models. A body rotation about y by t moves one link's interference angle by
    # +t and the other's by -t; the paper adds +Theta_x to theta_ij and theta_ji
    # alike, so each link matches the exact model under its own sign.
    uav, sbs = [75.0, 75.0, 130.0], [[75.0, 75.0], [78.0, 75.0]]
    rng = np.random.default_rng(3)
    t1, t2 = rng.normal(0, math.radians(0.5), (2, 200))
    exact = thzcore.sinr(scenario, uav, sbs, t1, t2, geometry="exact3d")
    plus = thzcore.sinr(scenario, uav, sbs, t2, -t1, geometry="paper")
    minus = thzcore.sinr(scenario, uav, sbs, -t2, t1, geometry="paper")
    # Residual is second order (the out-of-plane rotation), measured below 1e-3 dB.
    np.testing.assert_allclose(10 * np.log10(exact[:, 1] / plus[:, 1]), 0.0, atol=1e-3)
    np.testing.assert_allclose(10 * np.log10(exact[:, 0] / minus[:, 0]), 0.0, atol=1e-3)


def test_exact3d_and_paper_outage_agree_for_small_axis_aligned_angles(scenario):
    # Per-link outage is a marginal over a symmetric fluctuation, so the sign
    # convention above does not matter. For a cluster whose links are separated
    # by up to 10 deg along the x and y axes the two models agree within Monte
    # Carlo noise (measured: |difference| <= 0.0016 at 4e5 draws, about 2 standard
    # errors). Off-axis layouts differ more (0.03-0.04 at 11-17 deg), because the
    # exact panels roll with the azimuth of their SBS and the paper's separable
    # angles do not; the README states this.
    uav, sbs = [75.0, 75.0, 130.0], [[75.0, 75.0], [90.0, 75.0], [75.0, 92.0]]
    assert np.degrees(thzcore.spatial_angles(uav, sbs).separation).max() < 10.0
    e = thzcore.outage(scenario, uav, sbs, samples=200_000, seed=4, geometry="exact3d")
    p = thzcore.outage(scenario, uav, sbs, samples=200_000, seed=5, geometry="paper")
    se = np.hypot(e.stderr, p.stderr)
    assert np.all(np.abs(e.per_link - p.per_link) < 4 * se)


def test_spatial_angles_follow_the_law_of_cosines():
    uav, sbs = [50.0, 40.0, 80.0], [[20.0, 10.0], [90.0, 60.0]]
    a = thzcore.spatial_angles(uav, sbs)
    ax = math.atan2(50.0 - 20.0, 80.0) + math.atan2(90.0 - 50.0, 80.0)
    ay = math.atan2(40.0 - 10.0, 80.0) + math.atan2(60.0 - 40.0, 80.0)
    assert a.theta_x[0, 1] == pytest.approx(ax, rel=1e-12)
    assert a.theta_y[1, 0] == pytest.approx(ay, rel=1e-12)
    u1 = np.array([-30.0, -30.0, -80.0]) / np.linalg.norm([30.0, 30.0, 80.0])
    u2 = np.array([40.0, 20.0, -80.0]) / np.linalg.norm([40.0, 20.0, 80.0])
    assert a.separation[0, 1] == pytest.approx(math.acos(u1 @ u2), rel=1e-12)
    assert np.all(np.diag(a.theta_x) == 0)


def test_per_antenna_powers_enter_signal_and_interference(scenario):
    uav, sbs = [75.0, 75.0, 80.0], [[60.0, 70.0], [100.0, 90.0]]
    base = thzcore.sinr(scenario, uav, sbs, [0.0], [0.0])[0]
    louder = scenario.replace(pt_w=[0.02, 0.01, 0.01, 0.01, 0.01, 0.01])
    both = thzcore.sinr(louder, uav, sbs, [0.0], [0.0])[0]
    assert both[0] > base[0]  # more signal on link 0
    assert both[1] < base[1]  # more interference on link 1
    # Antenna 5 (not 0) serving SBS 0 keeps the default power: same SINR as the base.
    swapped = thzcore.sinr(louder, uav, sbs, [0.0], [0.0], antennas=[5, 1])[0]
    np.testing.assert_allclose(swapped, base, rtol=1e-12)
