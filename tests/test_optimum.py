"""The optimal hover point search and the minimum-time flight profile (issue 3)."""

import math

import numpy as np
import pytest

import thzcore
from thzcore.optimum import min_time_profile, optimum

# Tiny settings: the checks are about the search logic, not about accuracy.
FAST = dict(grid_xy=7, grid_z=4, search_samples=1024, final_samples=8192, baseline_z_points=11, refine_starts=2)


def hexagon(radius=40.0, centre=(75.0, 75.0), phase=0.3):
    ang = phase + np.arange(6) * np.pi / 3
    return np.column_stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)])


@pytest.fixture(scope="module")
def scenario():
    return thzcore.Scenario()


@pytest.fixture(scope="module")
def asym_result(scenario):
    sbs = thzcore.random_topology(scenario, 4, 7)
    return sbs, optimum(scenario, sbs, seed=3, **FAST)


# -- minimum-time profile --------------------------------------------------------------


@pytest.mark.parametrize("d", [0.5, 4.0, 15.9])
def test_min_time_short_flight_is_triangular_with_closed_form_time(d):
    v, a = 8.0, 4.0  # v^2 / a = 16 m: these never reach v_max
    f = min_time_profile(d, v, a)
    assert f.triangular
    assert f.total_time_s == pytest.approx(2.0 * math.sqrt(d / a), rel=1e-12)
    assert f.peak_speed == pytest.approx(math.sqrt(a * d), rel=1e-12)
    assert f.peak_speed < v
    assert f.phases[1].duration_s == 0.0


@pytest.mark.parametrize("d", [16.0, 50.0, 212.1])
def test_min_time_long_flight_cruises_at_v_max_with_closed_form_time(d):
    v, a = 8.0, 4.0
    f = min_time_profile(d, v, a)
    assert not f.triangular
    assert f.total_time_s == pytest.approx(d / v + v / a, rel=1e-12)
    assert f.peak_speed == v
    assert f.phases[0].duration_s == pytest.approx(v / a)


@pytest.mark.parametrize("d", [3.0, 16.0, 90.0])
def test_min_time_phases_cover_the_distance_by_kinematics(d):
    """Each phase's distance follows from its speeds and duration; together they cover d."""
    f = min_time_profile(d, 5.0, 2.5)
    total = 0.0
    for ph in f.phases:
        assert ph.end_speed == pytest.approx(ph.start_speed + ph.accel * ph.duration_s, abs=1e-12)
        assert ph.distance_m == pytest.approx(
            0.5 * (ph.start_speed + ph.end_speed) * ph.duration_s, rel=1e-12, abs=1e-12
        )
        total += ph.distance_m
    assert total == pytest.approx(d, rel=1e-12)
    assert sum(ph.duration_s for ph in f.phases) == pytest.approx(f.total_time_s, rel=1e-12)


def test_min_time_zero_distance_takes_no_time():
    assert min_time_profile(0.0, 8.0, 4.0).total_time_s == 0.0


@pytest.mark.parametrize("args", [(-1.0, 8.0, 4.0), (float("nan"), 8.0, 4.0), (10.0, 0.0, 4.0), (10.0, 8.0, -1.0)])
def test_min_time_rejects_bad_input(args):
    with pytest.raises(ValueError, match="out of range"):
        min_time_profile(*args)


# -- the search ---------------------------------------------------------------------------


def test_optimum_on_hexagon_lies_at_the_centre(scenario):
    """SBSs on a circle: by symmetry the best hover point is above the circle's centre."""
    r = optimum(scenario, hexagon(), seed=0, **FAST)
    spacing = scenario.area_m / (FAST["grid_xy"] - 1)
    assert np.hypot(r.point[0] - 75.0, r.point[1] - 75.0) < spacing / 2


def test_optimum_of_mirrored_pair_lies_on_the_mirror_axis(scenario):
    """Two SBSs mirrored about x = 75 m: the optimum's x is on the axis."""
    sbs = np.array([[40.0, 30.0], [110.0, 30.0]])
    r = optimum(scenario, sbs, seed=1, **FAST)
    spacing = scenario.area_m / (FAST["grid_xy"] - 1)
    assert abs(r.point[0] - 75.0) < spacing / 2


def test_optimum_is_not_above_any_grid_cell_under_the_same_draws(scenario, asym_result):
    """Re-evaluate the whole coarse grid independently with the search's seed and samples."""
    sbs, r = asym_result
    xs = np.linspace(0, scenario.area_m, FAST["grid_xy"])
    zs = np.linspace(scenario.h_min, scenario.h_max, FAST["grid_z"])
    gx, gy, gz = np.meshgrid(xs, xs, zs, indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    grid_vals = thzcore.outage_many(scenario, grid, sbs, r.search_samples, r.search_seed).max
    at_opt = thzcore.outage_many(scenario, r.point[None, :], sbs, r.search_samples, r.search_seed).max[0]
    assert at_opt == r.search_value
    assert at_opt <= grid_vals.min()
    assert r.grid["best_value"] == grid_vals.min()


def test_optimum_is_not_worse_than_the_baselines(asym_result):
    sbs, r = asym_result
    names = [b.name for b in r.baselines]
    assert names == ["centroid_best_z", "centroid_z60"]
    centroid = sbs.mean(axis=0)
    for b in r.baselines:
        np.testing.assert_allclose(b.point[:2], centroid)
        assert r.search_value <= b.search_value  # baselines also start a refinement
        assert r.max <= b.max + 2.0 * math.hypot(r.max_stderr, b.max_stderr)
    assert r.baseline("centroid_z60").point[2] == 60.0


def test_optimum_is_not_worse_than_the_baselines_even_after_a_very_noisy_search(scenario):
    """16 search draws make the search objective mostly noise; the final-draw guard must
    then replace the search's winner by a candidate that is better on the fresh draws."""
    sbs = thzcore.random_topology(scenario, 5, 3)
    r = optimum(scenario, sbs, seed=3, **{**FAST, "search_samples": 16, "final_samples": 20000})
    # This seeded case is known to trigger the guard (so its code path is exercised here).
    assert r.refinement["switched_on_final"] is not None
    assert r.chosen_from == r.refinement["switched_on_final"]["to"]
    for b in r.baselines:
        assert r.max <= b.max + 2.0 * math.hypot(r.max_stderr, b.max_stderr)
    ref = thzcore.outage(scenario, r.point, sbs, r.samples, r.seed)
    np.testing.assert_array_equal(r.per_link, ref.per_link)


def test_optimum_final_numbers_are_an_independent_outage_estimate(scenario, asym_result):
    """The report equals thzcore.outage at the point with the final (not the search) seed."""
    sbs, r = asym_result
    assert r.seed != r.search_seed
    ref = thzcore.outage(scenario, r.point, sbs, r.samples, r.seed)
    np.testing.assert_array_equal(r.per_link, ref.per_link)
    np.testing.assert_array_equal(r.stderr, ref.stderr)
    np.testing.assert_array_equal(r.p_los, ref.p_los)
    for b in r.baselines:
        np.testing.assert_array_equal(b.per_link, thzcore.outage(scenario, b.point, sbs, r.samples, r.seed).per_link)


def test_optimum_stays_in_the_box_and_flies_from_the_default_start(scenario, asym_result):
    _, r = asym_result
    assert 0 <= r.point[0] <= scenario.area_m and 0 <= r.point[1] <= scenario.area_m
    assert scenario.h_min <= r.point[2] <= scenario.h_max
    assert r.start_is_default
    np.testing.assert_array_equal(r.start, [75.0, 75.0, scenario.h_min])
    d = float(np.linalg.norm(r.point - r.start))
    assert r.flight.distance_m == pytest.approx(d)
    expect = (
        d / scenario.v_max + scenario.v_max / scenario.a_max
        if d >= scenario.v_max**2 / scenario.a_max
        else 2 * math.sqrt(d / scenario.a_max)
    )
    assert r.flight.total_time_s == pytest.approx(expect)


def test_optimum_same_seed_gives_identical_result(scenario, asym_result):
    sbs, r = asym_result
    again = optimum(scenario, sbs, seed=3, **FAST)
    np.testing.assert_array_equal(again.point, r.point)
    np.testing.assert_array_equal(again.per_link, r.per_link)


def test_optimum_respects_an_explicit_start_and_omits_an_infeasible_fixed_baseline():
    sc = thzcore.Scenario(h_min=70.0, h_max=120.0)
    sbs = hexagon()
    r = optimum(sc, sbs, start=(10.0, 20.0, 100.0), seed=2, **FAST)
    assert not r.start_is_default
    assert r.flight.distance_m == pytest.approx(float(np.linalg.norm(r.point - np.array([10.0, 20.0, 100.0]))))
    assert [b.name for b in r.baselines] == ["centroid_best_z"]
    assert "outside" in r.refinement["baselines_omitted"][0]
    assert 70.0 <= r.point[2] <= 120.0


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(start=(75.0, 75.0, 10.0)), "start"),
        (dict(start=(-1.0, 75.0, 50.0)), "start"),
        (dict(grid_xy=1), "grid_xy"),
        (dict(final_seed=0), "final_seed"),
        (dict(tol_m=0.0), "tol_m"),
        (dict(fixed_z=float("nan")), "fixed_z"),
    ],
)
def test_optimum_rejects_bad_settings(scenario, kw, match):
    with pytest.raises(ValueError, match=match):
        optimum(scenario, hexagon(), seed=0, **{**FAST, **kw})


def test_optimum_rejects_sbs_outside_the_area(scenario):
    with pytest.raises(ValueError, match=r"sbs\[1\]"):
        optimum(scenario, [[10.0, 10.0], [160.0, 20.0]], **FAST)


def test_optimum_result_to_dict_is_json_ready(asym_result):
    import json

    _, r = asym_result
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["max"] == r.max and d["point"] == r.point.tolist()
    assert {b["name"] for b in d["baselines"]} == {"centroid_best_z", "centroid_z60"}


@pytest.mark.slow
def test_quadrature_optimum_is_below_every_grid_cell_and_its_own_estimate(scenario):
    # Deterministic objective: the refined optimum can only improve on the best
    # grid cell, and its final value is the core's quadrature at that point.
    sbs = np.array([[30.0, 40.0], [120.0, 50.0], [80.0, 130.0], [60.0, 60.0]])
    r = optimum(scenario, sbs, seed=0, method="quadrature", **FAST)
    xs = np.linspace(0, scenario.area_m, FAST["grid_xy"])
    zs = np.linspace(scenario.h_min, scenario.h_max, FAST["grid_z"])
    grid = np.array(np.meshgrid(xs, xs, zs, indexing="ij")).reshape(3, -1).T
    cells = thzcore.outage_many(scenario, grid, sbs, method="quadrature").max
    assert r.method == "quadrature"
    assert r.search_value <= cells.min() + 1e-12
    direct = thzcore.outage(scenario, r.point, sbs, method="quadrature")
    assert r.max == pytest.approx(direct.max, rel=1e-12)


# -- the grid screen (issue 12) -------------------------------------------------------------


def test_screened_search_never_ends_above_its_starts_and_is_reproducible(scenario):
    """With a screen (fewer draws than the objective), every refinement end is still no
    worse than its start under the search objective, checked by re-evaluating both
    directly; fewer grid points are evaluated under the objective than the grid has."""
    sbs = thzcore.random_topology(scenario, 4, 7)
    kw = {**FAST, "search_samples": 4096, "screen_samples": 256, "screen_keep": 8}
    r = optimum(scenario, sbs, seed=3, **kw)
    assert r.grid["screen_samples"] == 256 and r.grid["evaluated"] < r.grid["points"]
    for st in r.refinement["starts"]:
        pts = np.array([st["point"], st["end"]])
        start, end = thzcore.outage_many(scenario, pts, sbs, r.search_samples, r.search_seed).max
        assert (start, end) == (st["value"], st["end_value"])
        assert end <= start
    assert r.search_value == min(st["end_value"] for st in r.refinement["starts"])
    again = optimum(scenario, sbs, seed=3, **kw)
    np.testing.assert_array_equal(again.point, r.point)
    assert again.max == r.max


@pytest.mark.slow
@pytest.mark.parametrize("topology_seed", [1, 2, 3, 4, 5])
def test_screened_search_matches_the_exhaustive_search(scenario, topology_seed):
    """The default (screened) search against every cell of the default 16 x 16 x 11 grid
    evaluated directly under the search objective, and against the exhaustive search
    (``screen_samples=None``): no worse than any cell, the same point to within the
    grid's resolution, and no worse an outage under the same draws."""
    sbs = thzcore.random_topology(scenario, 6, topology_seed)
    r = optimum(scenario, sbs, seed=0)
    xs = np.linspace(0, scenario.area_m, 16)
    zs = np.linspace(scenario.h_min, scenario.h_max, 11)
    grid = np.array(np.meshgrid(xs, xs, zs, indexing="ij")).reshape(3, -1).T
    cells = thzcore.outage_many(scenario, grid, sbs, r.search_samples, r.search_seed).max
    assert r.search_value <= cells.min()
    exhaustive = optimum(scenario, sbs, seed=0, screen_samples=None)
    spacing = np.array([xs[1] - xs[0], xs[1] - xs[0], zs[1] - zs[0]])
    assert np.all(np.abs(r.point - exhaustive.point) <= spacing)
    assert r.search_value <= exhaustive.search_value
    assert r.max <= exhaustive.max + 2.0 * math.hypot(r.max_stderr, exhaustive.max_stderr)
