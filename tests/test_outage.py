"""Monte Carlo outage: limit cases, a direct integral, reproducibility."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import thzcore


def test_vanishing_fluctuation_leaves_only_the_los_outage(scenario):
    # Links with a positive SNR margin at boresight never fail in LoS when the UAV
    # does not shake, so P_out = 1 - P_LoS exactly.
    sc = scenario.replace(sigma_theta_deg=1e-6)
    uav, sbs = [75.0, 75.0, 100.0], [[60.0, 60.0], [110.0, 95.0], [20.0, 120.0]]
    res = thzcore.outage(sc, uav, sbs, samples=5000, seed=1)
    budget = thzcore.link_budget(sc, uav, sbs)
    assert np.all(budget.snr_db > sc.gamma_th_db)  # precondition of the limit
    np.testing.assert_allclose(res.per_link, 1.0 - budget.p_los, rtol=1e-12)
    np.testing.assert_allclose(res.outage_given_los, 0.0)


def test_single_link_outage_matches_a_direct_2d_integral(scenario):
    # One SBS, threshold chosen so that about a third of the draws fail in LoS.
    sc = scenario.replace(gamma_th_db=13.0)
    uav, sbs = [75.0, 75.0, 90.0], [[100.0, 60.0]]
    s = sc.sigma_theta_rad
    # Integrate 1[gamma < th] against the 2-D Gaussian on a fine grid over +-7 sigma
    # (midpoint rule; the indicator's edge costs O(h) = about 1e-4 here).
    k = 1201
    h = 14 * s / k
    axis = -7 * s + h * (np.arange(k) + 0.5)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    gamma = thzcore.sinr(sc, uav, sbs, gx.ravel(), gy.ravel())[:, 0]
    density = np.exp(-(gx.ravel() ** 2 + gy.ravel() ** 2) / (2 * s * s)) / (2 * math.pi * s * s)
    q = float(np.sum(density * (gamma < sc.gamma_th)) * h * h)
    assert 0.05 < q < 0.95
    p_los = thzcore.link_budget(sc, uav, sbs).p_los[0]
    integral = 1.0 - p_los * (1.0 - q)
    res = thzcore.outage(sc, uav, sbs, samples=400_000, seed=3)
    assert abs(res.per_link[0] - integral) < 4 * res.stderr[0] + 2e-4


def test_stderr_is_the_binomial_standard_error(scenario):
    uav, sbs = [75.0, 75.0, 60.0], thzcore.random_topology(scenario, 5, seed=8)
    res = thzcore.outage(scenario, uav, sbs, samples=50_000, seed=2)
    q, p, n = res.outage_given_los, res.p_los, res.samples
    np.testing.assert_allclose(res.stderr, p * np.sqrt(q * (1 - q) / (n - 1)), rtol=1e-9)


def test_zero_excess_nlos_loss_makes_the_los_state_irrelevant(scenario):
    # NLoS with 0 dB extra loss has the LoS SINR, so P_out = Pr[gamma < th | LoS].
    sc = scenario.replace(nlos_loss_db=0.0)
    uav, sbs = [75.0, 75.0, 70.0], thzcore.random_topology(sc, 4, seed=3)
    res = thzcore.outage(sc, uav, sbs, samples=30_000, seed=4)
    np.testing.assert_allclose(res.per_link, res.outage_given_los, rtol=1e-12)


def test_huge_excess_nlos_loss_tends_to_the_blocked_result(scenario):
    uav, sbs = [75.0, 75.0, 70.0], thzcore.random_topology(scenario, 4, seed=3)
    blocked = thzcore.outage(scenario, uav, sbs, samples=30_000, seed=4)
    lossy = thzcore.outage(scenario.replace(nlos_loss_db=200.0), uav, sbs, samples=30_000, seed=4)
    np.testing.assert_allclose(lossy.per_link, blocked.per_link, rtol=1e-12)


def test_positions_share_draws_so_a_batch_equals_single_calls(scenario):
    sbs = thzcore.random_topology(scenario, 6, seed=1)
    uavs = np.array([[75.0, 75.0, 60.0], [30.0, 100.0, 120.0], [140.0, 10.0, 35.0]])
    batch = thzcore.outage_many(scenario, uavs, sbs, samples=9000, seed=7)
    for k, u in enumerate(uavs):
        single = thzcore.outage(scenario, u, sbs, samples=9000, seed=7)
        np.testing.assert_array_equal(batch.per_link[k], single.per_link)
        np.testing.assert_array_equal(batch.stderr[k], single.stderr)
    jobs = thzcore.outage_jobs(scenario, [(u, sbs) for u in uavs], samples=9000, seed=7)
    np.testing.assert_array_equal(np.array([j.per_link for j in jobs]), batch.per_link)
    np.testing.assert_array_equal(batch.max, batch.per_link.max(axis=1))


def test_different_seeds_give_independent_estimates(scenario):
    uav, sbs = [75.0, 75.0, 60.0], thzcore.random_topology(scenario, 6, seed=1)
    a = thzcore.outage(scenario, uav, sbs, samples=20_000, seed=1)
    b = thzcore.outage(scenario, uav, sbs, samples=20_000, seed=2)
    assert not np.array_equal(a.per_link, b.per_link)
    assert np.all(np.abs(a.per_link - b.per_link) < 5 * np.hypot(a.stderr, b.stderr) + 1e-12)


_THREADS_SCRIPT = """
import thzcore, numpy as np
sc = thzcore.Scenario()
sbs = thzcore.random_topology(sc, 6, seed=11)
r = thzcore.outage(sc, [70.0, 80.0, 75.0], sbs, samples=70_001, seed=5)
b = thzcore.outage_many(sc, [[70.0, 80.0, 75.0], [10.0, 20.0, 40.0]], sbs, samples=10_000, seed=5)
print(r.per_link.tobytes().hex(), r.stderr.tobytes().hex(), b.per_link.tobytes().hex())
# the quadrature: one job (on the calling thread, its rounds split with the pool's workers)
# and a batch (on the pool)
q = thzcore.outage(sc, [70.0, 80.0, 75.0], sbs, method="quadrature", rtol=1e-3)
jobs = thzcore.outage_jobs(sc, [([10.0 + 4 * k, 80.0, 75.0], sbs) for k in range(30)], method="quadrature", rtol=1e-3)
print(q.per_link.tobytes().hex(), *(j.per_link.tobytes().hex() + j.stderr.tobytes().hex() for j in jobs))
"""


@pytest.mark.slow
def test_results_are_bit_identical_whatever_the_thread_count():
    outputs = set()
    for threads in ("1", "2", "3"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        out = subprocess.run(
            [sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True, text=True, check=True
        )
        outputs.add(out.stdout)
    assert len(outputs) == 1


def test_result_reports_max_argmax_and_qos(scenario):
    uav, sbs = [75.0, 75.0, 80.0], thzcore.random_topology(scenario, 4, seed=2)
    res = thzcore.outage(scenario, uav, sbs, samples=10_000, seed=0)
    assert res.max == res.per_link.max() and res.per_link[res.argmax] == res.max
    d = res.to_dict()
    assert d["samples"] == 10_000 and d["geometry"] == "exact3d" and len(d["per_link"]) == 4


def test_paper_geometry_runs_and_agrees_at_nadir(scenario):
    # One SBS straight below: both models see only the fluctuation itself.
    uav, sbs = [75.0, 75.0, 40.0], [[75.0, 75.0]]
    sc = scenario.replace(gamma_th_db=21.5, sigma_theta_deg=3.0)
    e = thzcore.outage(sc, uav, sbs, samples=100_000, seed=1, geometry="exact3d")
    p = thzcore.outage(sc, uav, sbs, samples=100_000, seed=2, geometry="paper")
    assert 0.02 < e.outage_given_los[0] < 0.98
    assert abs(e.per_link[0] - p.per_link[0]) < 4 * math.hypot(e.stderr[0], p.stderr[0])


def test_qos_is_decided_by_the_strict_bound_on_a_known_outage():
    """One SBS below the UAV, no jitter, SNR far above the threshold: no LoS draw is in
    outage, so P_out = 1 - P_LoS exactly (NLoS blocked), P_LoS from the Al-Hourani curve
    at 90 deg. QoS holds for P_out,th above that value and fails at and below it."""
    sc = thzcore.Scenario(sigma_theta_deg=0.0)
    p_los = 1.0 / (1.0 + sc.los_a * math.exp(-sc.los_b * (90.0 - sc.los_a)))
    p_out = 1.0 - p_los
    uav, sbs = [75.0, 75.0, 40.0], [[75.0, 75.0]]
    for th, qos in ((p_out * 1.01, True), (p_out, False), (p_out * 0.99, False)):
        res = thzcore.outage(sc.replace(p_out_th=th), uav, sbs, samples=4096, seed=0)
        assert res.per_link[0] == pytest.approx(p_out, rel=1e-12)
        assert res.qos is qos
