"""Power and array-size allocation (issue 10): exhaustive grids, monotone limits, bad input, determinism.

Every reference value comes from ``thzcore.outage`` (the public quadrature) on scenarios
built here, never from the allocator itself.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import thzcore
from thzcore.allocate import DEFAULT_RTOL as RTOL
from thzcore.allocate import DEFAULT_SIZES


def two_antennas(**kw):
    return thzcore.Scenario(m_u=2, m_s_min=1, m_d_max=0, **kw)


def three_antennas(**kw):
    return thzcore.Scenario(m_u=3, m_s_min=1, m_d_max=0, **kw)


# The issue's two cases (UAV at (75, 75, 60)): side-lobe interference between close SBSs,
# and a pair where the smallest arrays are best.
UAV = np.array([75.0, 75.0, 60.0])
CLOSE = np.array([[70.0, 75.0], [82.0, 75.0]])
APART = np.array([[60.0, 75.0], [95.0, 80.0]])
THREE_UAV = np.array([75.0, 75.0, 70.0])
THREE = np.array([[66.0, 70.0], [86.0, 73.0], [74.0, 92.0]])


def worst(scenario, uav, sbs, pt_w, n_uav) -> float:
    """max_i P_out,i by the public quadrature at the search's tolerance."""
    m_u = scenario.m_u
    pt = list(pt_w) + [0.01] * (m_u - len(pt_w))
    n = list(n_uav) + [20] * (m_u - len(n_uav))
    res = thzcore.outage(scenario.replace(pt_w=pt, n_uav=n), uav, sbs, method="quadrature", rtol=RTOL)
    return float(res.max)


def power_grid(scenario, uav, sbs, n_uav, levels: int) -> float:
    """Best max outage over the full grid {k/levels P_max, k = 1..levels}^M."""
    p_max = 0.01
    values = [p_max * k / levels for k in range(1, levels + 1)]
    return min(worst(scenario, uav, sbs, p, n_uav) for p in itertools.product(values, repeat=len(sbs)))


def size_grid(scenario, uav, sbs, sizes, pt_w=None) -> float:
    pt = [0.01] * len(sbs) if pt_w is None else pt_w
    return min(worst(scenario, uav, sbs, pt, n) for n in itertools.product(sizes, repeat=len(sbs)))


# -- agreement with exhaustive grids ----------------------------------------------------------


@pytest.mark.parametrize("sbs", [CLOSE, APART], ids=["close", "apart"])
def test_power_matches_a_full_power_grid_two_links(sbs):
    sc = two_antennas()
    a = thzcore.allocate(sc, UAV, sbs, power=True, size=False)
    best = power_grid(sc, UAV, sbs, [20, 20], levels=20)
    assert a.max <= 1.01 * best
    # the certificate is a true lower bound: no grid point beats it (beyond the quadrature's tolerance)
    assert a.lower_bound is not None and a.lower_bound <= best * (1 + 1e-3)
    assert a.certified and a.gap <= a.tol
    assert np.all(a.pt_w <= a.p_max_w) and np.all(a.pt_w > 0)


@pytest.mark.parametrize("sbs", [CLOSE, APART], ids=["close", "apart"])
def test_size_matches_every_size_combination_two_links(sbs):
    sc = two_antennas()
    a = thzcore.allocate(sc, UAV, sbs, power=False, size=True)
    best = size_grid(sc, UAV, sbs, DEFAULT_SIZES)
    assert a.max <= 1.01 * best
    assert a.lower_bound <= best * (1 + 1e-3)
    assert np.all(a.pt_w == 0.01)


def test_issue_examples_reproduce():
    # N = 20: 0.073 and 0.049; the issue's independent model: best common N = 14 gives 0.013,
    # N = 8 gives 0.0009 (per-antenna sizes may only do better).
    sc = two_antennas()
    close = thzcore.allocate(sc, UAV, CLOSE, power=False, size=True)
    apart = thzcore.allocate(sc, UAV, APART, power=False, size=True)
    assert close.max_before == pytest.approx(0.0748, abs=2e-3)
    assert apart.max_before == pytest.approx(0.0488, abs=2e-3)
    assert close.max <= worst(sc, UAV, CLOSE, [0.01, 0.01], [14, 14]) * (1 + 1e-6)
    assert apart.max <= worst(sc, UAV, APART, [0.01, 0.01], [8, 8]) * (1 + 1e-6)


def test_joint_matches_a_grid_over_sizes_and_powers_two_links():
    sc = two_antennas()
    sizes = [10, 12, 14, 16]
    a = thzcore.allocate(sc, UAV, CLOSE, power=True, size=True, sizes=sizes)
    best = min(power_grid(sc, UAV, CLOSE, n, levels=10) for n in itertools.product(sizes, repeat=2))
    assert a.max <= 1.01 * best
    assert a.lower_bound <= best * (1 + 1e-3)
    # joint is never worse than either lever alone
    assert a.max <= thzcore.allocate(sc, UAV, CLOSE, power=False, size=True, sizes=sizes).max * (1 + 1e-9)


@pytest.mark.slow
def test_power_matches_a_full_power_grid_three_links():
    sc = three_antennas()
    a = thzcore.allocate(sc, THREE_UAV, THREE, power=True, size=False)
    best = power_grid(sc, THREE_UAV, THREE, [20, 20, 20], levels=12)
    assert a.max <= 1.01 * best
    assert a.lower_bound <= best * (1 + 1e-3)


@pytest.mark.slow
def test_size_matches_every_size_combination_three_links():
    sc = three_antennas()
    sizes = [8, 10, 12, 14, 16, 20, 24, 28]
    a = thzcore.allocate(sc, THREE_UAV, THREE, power=False, size=True, sizes=sizes)
    best = size_grid(sc, THREE_UAV, THREE, sizes)
    assert a.max <= 1.01 * best
    assert a.lower_bound <= best * (1 + 1e-3)


@pytest.mark.slow
def test_joint_matches_a_grid_three_links():
    sc = three_antennas()
    sizes = [10, 14, 18]
    a = thzcore.allocate(sc, THREE_UAV, THREE, power=True, size=True, sizes=sizes)
    best = min(power_grid(sc, THREE_UAV, THREE, n, levels=6) for n in itertools.product(sizes, repeat=3))
    assert a.max <= 1.01 * best


def test_total_budget_matches_a_grid_on_the_budget():
    sc = two_antennas()
    total = 0.012
    a = thzcore.allocate(sc, UAV, CLOSE, power=True, size=False, total_power_w=total)
    assert a.pt_w.sum() <= total * (1 + 1e-9)
    xs = np.linspace(0.0005, 0.0115, 23)
    best = min(worst(sc, UAV, CLOSE, [x, min(0.01, total - x)], [20, 20]) for x in xs if total - x > 0)
    assert a.max <= 1.01 * best
    assert a.lower_bound <= best * (1 + 1e-3)


# -- monotone limits ------------------------------------------------------------------------------


def test_one_link_alone_wants_full_power_and_its_best_size():
    sc = thzcore.Scenario(m_u=1, m_s_min=1, m_d_max=0)
    sbs = np.array([[95.0, 80.0]])
    a = thzcore.allocate(sc, UAV, sbs, power=True, size=False)
    assert a.pt_w[0] == 0.01
    assert a.max == a.max_before
    sizes = list(range(8, 33))
    j = thzcore.allocate(sc, UAV, sbs, power=True, size=True)
    by_size = [worst(sc, UAV, sbs, [0.01], [n]) for n in sizes]
    assert j.pt_w[0] == 0.01
    assert j.n_uav[0] == sizes[int(np.argmin(by_size))]
    assert j.certified


def test_a_link_below_the_level_gets_no_more_power_than_it_needs():
    # A far SBS (low elevation: its floor 1 - P_LoS dominates) and a near one.
    sc = two_antennas()
    sbs = np.array([[10.0, 20.0], [80.0, 70.0]])
    uav = np.array([75.0, 75.0, 50.0])
    a = thzcore.allocate(sc, uav, sbs, power=True, size=False)
    far, near = 0, 1
    assert a.argmax == far or a.pt_w[far] == 0.01
    assert a.pt_w[far] == 0.01
    assert a.pt_w[near] < 0.01
    level = a.max
    # the least power that keeps the near link at the level, by bisection on the public quadrature
    lo, hi = 1e-7, 0.01
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        out = thzcore.outage(sc.replace(pt_w=[0.01, mid]), uav, sbs, method="quadrature", rtol=RTOL).per_link
        lo, hi = (mid, hi) if out[near] > level else (lo, mid)
    assert a.pt_w[near] <= hi * 1.05
    assert a.pt_w[near] >= hi * 0.8
    # full power on the near link would not lower the max (the extra power buys nothing)
    assert worst(sc, uav, sbs, [0.01, 0.01], [20, 20]) >= level * (1 - 1e-3)


def test_without_fluctuation_the_powers_solve_the_sinr_equations():
    sc = two_antennas(sigma_theta_deg=0.0)
    a = thzcore.allocate(sc, UAV, CLOSE, power=True, size=False)
    lb = thzcore.link_budget(sc, UAV, CLOSE)
    # every link served in LoS: the outage is exactly the NLoS floor
    np.testing.assert_allclose(a.per_link, 1 - lb.p_los, rtol=1e-12)
    s = thzcore.sinr(a.scenario(sc), UAV, CLOSE, np.zeros(1), np.zeros(1))[0]
    gamma = 10 ** (sc.gamma_th_db / 10)
    np.testing.assert_allclose(s, gamma, rtol=1e-6)  # the least powers: SINR exactly at threshold
    assert a.certified


def test_allocated_scenario_reproduces_the_reported_outage():
    sc = two_antennas()
    a = thzcore.allocate(sc, UAV, CLOSE)
    again = thzcore.outage(a.scenario(sc), UAV, CLOSE, method="quadrature", rtol=RTOL)
    np.testing.assert_array_equal(again.per_link, a.after.per_link)
    before = thzcore.outage(sc, UAV, CLOSE, method="quadrature", rtol=RTOL)
    np.testing.assert_array_equal(before.per_link, a.before.per_link)
    assert len(a.history) == a.evaluations and a.history[0] == a.max_before
    assert a.max == min(a.history) or a.max <= min(a.history) * (1 + a.tol)


def test_warm_start_is_cheaper_and_as_good():
    # a nearby position (a training step away) starting from the last allocation
    sc = thzcore.Scenario()
    warm_evals = cold_evals = 0
    for seed in (1, 2, 3):
        sbs = thzcore.random_topology(sc, 6, seed=seed)
        uav = np.array([75.0, 75.0, 80.0])
        prev = thzcore.allocate(sc, uav, sbs, power=True, size=False)
        moved = uav + [1.5, -1.0, 0.5]
        warm = thzcore.allocate(sc, moved, sbs, power=True, size=False, start=prev)
        cold = thzcore.allocate(sc, moved, sbs, power=True, size=False)
        warm_evals += warm.evaluations
        cold_evals += cold.evaluations
        assert warm.max <= cold.max * (1 + 2 * cold.tol)
    assert warm_evals < cold_evals


def test_json_round_trip():
    sc = two_antennas()
    a = thzcore.allocate(sc, UAV, CLOSE)
    d = json.loads(json.dumps(a.to_dict(), allow_nan=False))
    assert d["max_after"] == a.max and d["n_uav"] == a.n_uav.tolist()
    assert len(d["isolated"]) == 2 and len(d["isolated"][0]) == len(DEFAULT_SIZES)


def test_summary_is_plain_numbers_a_sweep_can_store():
    sc = two_antennas()
    a = thzcore.allocate(sc, UAV, APART, power=True, size=True)
    s = a.summary()
    assert json.loads(json.dumps(s, allow_nan=False)) == s  # only JSON types, nothing lost
    # the outages it reports are what the public quadrature gives for the scenario before and after
    assert s["max_before"] == thzcore.outage(sc, UAV, APART, method="quadrature", rtol=RTOL).max
    assert s["max_after"] == thzcore.outage(a.scenario(sc), UAV, APART, method="quadrature", rtol=RTOL).max
    assert s["n_uav"] == a.n_uav.tolist() and s["pt_w"] == a.pt_w.tolist() and len(s["per_link_after"]) == 2
    assert s["max_after"] < s["max_before"]  # the issue's pair: smaller arrays are better


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"start": {"pt_w": [0.02, 0.01]}}, "start.pt_w[0]"),
        ({"start": {"pt_w": [0.01, -0.001]}}, "start.pt_w[1]"),
        ({"start": {"pt_w": [0.01, float("nan")]}}, "start.pt_w"),
        ({"start": {"pt_w": [0.01]}}, "start.pt_w"),
        ({"total_power_w": 0.0}, "total_power_w"),
        ({"total_power_w": -1.0}, "total_power_w"),
        ({"total_power_w": float("inf")}, "total_power_w"),
        ({"sizes": []}, "sizes"),
        ({"sizes": [0, 8]}, "sizes"),
        ({"sizes": [8, 513]}, "sizes"),
        ({"sizes": [-4]}, "sizes"),
        ({"start": {"n_uav": [9, 33]}, "sizes": [9, 10]}, "start.n_uav[1]"),
        ({"tol": 0.0}, "tol"),
        ({"max_evaluations": 0}, "max_evaluations"),
        ({"rtol": -1.0}, "rtol"),
        ({"start": {"power": [1]}}, "start key"),
    ],
)
def test_bad_input_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        thzcore.allocate(two_antennas(), UAV, CLOSE, **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [{"power": "yes"}, {"size": 1}, {"sizes": [8.5]}, {"sizes": "8,9"}, {"tol": "small"}, {"start": 3}],
)
def test_wrong_types_raise_type_error(kwargs):
    with pytest.raises(TypeError):
        thzcore.allocate(two_antennas(), UAV, CLOSE, **kwargs)


def test_bad_topology_raises_value_error():
    with pytest.raises(ValueError, match="sbs"):
        thzcore.allocate(two_antennas(), UAV, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="uav"):
        thzcore.allocate(two_antennas(), [75.0, 75.0, -1.0], CLOSE)


# -- determinism ----------------------------------------------------------------------------------


def _stable(a) -> dict:
    d = a.to_dict()
    d.pop("wall_time_s")
    return d


def test_same_call_same_result_and_batch_equals_single():
    sc = three_antennas()
    one = thzcore.allocate(sc, THREE_UAV, THREE)
    two = thzcore.allocate(sc, THREE_UAV, THREE)
    assert _stable(one) == _stable(two)
    batch = thzcore.allocate_jobs(sc, [(THREE_UAV, THREE), (UAV, THREE)])
    assert _stable(batch[0]) == _stable(one)


SCRIPT = """
import json, numpy as np, thzcore
sc = thzcore.Scenario()
sbs = thzcore.random_topology(sc, 5, seed=2)
a = thzcore.allocate(sc, [70.0, 80.0, 75.0], sbs)
d = a.to_dict(); d.pop("wall_time_s")
print(json.dumps(d))
"""


def test_result_is_independent_of_the_thread_count():
    out = []
    for threads in ("1", "2"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
        out.append(json.loads(r.stdout))
    assert out[0] == out[1]


@pytest.mark.parametrize("least_power", [True, False])
def test_sizes_always_come_from_the_allowed_set(least_power):
    # the scenario's own N = 20 is not allowed here, even where it would be as good
    sc = two_antennas()
    for sizes in ([8, 9, 10], [24, 28, 32]):
        a = thzcore.allocate(sc, UAV, APART, power=True, size=True, sizes=sizes, least_power=least_power)
        assert set(a.n_uav.tolist()) <= set(sizes)


def test_size_search_is_never_worse_than_the_scenarios_own_sizes():
    # SBSs 0 and 3 are 5 m apart, so are 1 and 5: each link at its own best size (its curve
    # alone) interferes badly, and the scenario's N = 20 everywhere is better than that start
    sc = thzcore.Scenario()
    uav = np.array([90.31, 64.06, 62.81])
    sbs = np.array([[134.58, 116.35], [33.78, 45.02], [131.03, 0.79], [123.18, 119.56], [70.19, 45.45], [41.76, 38.23]])
    own_best = [int(np.nanargmin(row)) for row in thzcore.allocate(sc, uav, sbs, power=False).isolated]
    start = worst(sc, uav, sbs, [0.01] * 6, [DEFAULT_SIZES[k] for k in own_best])
    a = thzcore.allocate(sc, uav, sbs, power=False, size=True)
    assert start > a.max_before  # the case needs the second start
    assert a.max <= a.max_before


def test_a_link_in_certain_outage_does_not_switch_the_others_off():
    """At N = 16 link 5 cannot close at any power, so every allocation's max is 1. The
    least-power tie-break must not then lower the other links' powers into outage too:
    they keep (about) their outage at full power, an independent outage call."""
    sc = thzcore.Scenario()
    uav = [75.0, 75.0, 80.0]
    sbs = [[40.468, 6.146], [2.479, 121.99], [136.91, 90.995], [109.42, 81.54], [140.26, 122.38], [0.41, 128.61]]
    a = thzcore.allocate(sc, uav, sbs, power=True, size=True, sizes=[16])
    assert a.max == pytest.approx(1.0, abs=1e-9)
    full = thzcore.outage(sc.replace(n_uav=16), uav, sbs, method="quadrature", rtol=1e-2)
    alive = full.per_link < 0.5
    assert alive.sum() == 4
    assert np.all(a.per_link[alive] <= 1.02 * full.per_link[alive] + 1e-9), (a.per_link, full.per_link)


def test_options_of_a_lever_that_is_off_are_refused_not_ignored():
    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 2, seed=0)
    uav = [75.0, 75.0, 60.0]
    with pytest.raises(ValueError, match=r"total_power_w = 0.01 is out of range with power=False: allowed None"):
        thzcore.allocate(sc, uav, sbs, power=False, size=True, total_power_w=0.01)
    with pytest.raises(ValueError, match="sizes is out of range with size=False: allowed None"):
        thzcore.allocate(sc, uav, sbs, power=True, size=False, sizes=[12, 16])
    with pytest.raises(ValueError, match="total_power_w = 0.01 is out of range with power=False"):
        thzcore.allocate_jobs(sc, [(uav, sbs)], power=False, size=True, total_power_w=0.01)
    prev = thzcore.allocate(sc, uav, sbs, power=False, size=True, sizes=[12, 16, 20], max_evaluations=6)
    # size_window counts places around a start's sizes: without one (or with size off) it would do nothing
    with pytest.raises(ValueError, match="size_window = 1 is out of range with start has no n_uav: allowed None"):
        thzcore.allocate(sc, uav, sbs, size_window=1)
    with pytest.raises(ValueError, match="size_window = 1 is out of range with start has no n_uav"):
        thzcore.allocate(sc, uav, sbs, size_window=1, start={"pt_w": prev.pt_w.tolist()})
    with pytest.raises(ValueError, match="size_window = 1 is out of range with size=False"):
        thzcore.allocate(sc, uav, sbs, power=True, size=False, start=prev, size_window=1)
    with pytest.raises(ValueError, match="size_window = 1 is out of range with no start has n_uav"):
        thzcore.allocate_jobs(sc, [(uav, sbs)], size_window=1)
    # with a start's sizes the window acts: only sizes within one place of them are searched
    a = thzcore.allocate(sc, uav, sbs, power=False, size=True, sizes=[8, 12, 16, 20, 24], start=prev, size_window=1)
    isolated = np.isfinite(a.isolated)
    for i, n in enumerate(prev.n_uav.tolist()):
        k = a.sizes.index(n)
        assert set(np.flatnonzero(isolated[i]).tolist()) <= {k - 1, k, k + 1}
