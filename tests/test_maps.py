"""Outage maps and altitude profiles over grids of UAV positions (issue 3)."""

import csv
import json

import numpy as np
import pytest

import thzcore
from thzcore.maps import altitude_profile, evaluate_points, outage_map

SAMPLES = 1024


@pytest.fixture(scope="module")
def scenario():
    return thzcore.Scenario()


@pytest.fixture(scope="module")
def sbs(scenario):
    return thzcore.random_topology(scenario, 3, 5)  # asymmetric, so a transposed grid would show


def test_chunked_evaluation_equals_one_core_call(scenario, sbs):
    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(0, 150, (40, 2)), rng.uniform(30, 130, 40)])
    one = thzcore.outage_many(scenario, pos, sbs, SAMPLES, 4)
    chunked = evaluate_points(scenario, pos, sbs, SAMPLES, 4, chunk=7)
    np.testing.assert_array_equal(chunked.per_link, one.per_link)
    np.testing.assert_array_equal(chunked.max, one.max)
    np.testing.assert_array_equal(chunked.max_stderr, one.max_stderr)


def test_fixed_altitude_map_cells_equal_single_point_outage(scenario, sbs):
    """Cell [iy, ix] holds the outage at (xs[ix], ys[iy], z), checked against thzcore.outage."""
    m = outage_map(scenario, sbs, z=70.0, nx=6, samples=SAMPLES, seed=2, chunk=5)
    assert m.max.shape == (6, 6) and m.mode == "fixed"
    for ix, iy in [(0, 0), (1, 4), (5, 2)]:
        ref = thzcore.outage(scenario, [m.xs[ix], m.ys[iy], 70.0], sbs, SAMPLES, 2)
        assert m.max[iy, ix] == ref.max
        np.testing.assert_array_equal(m.per_link[iy, ix], ref.per_link)
        assert m.max_stderr[iy, ix] == ref.stderr[ref.argmax]
    assert np.all(m.best_z == 70.0)


def test_best_altitude_map_is_the_minimum_over_fixed_altitude_maps(scenario, sbs):
    best = outage_map(scenario, sbs, z=None, nx=5, nz=3, samples=SAMPLES, seed=1)
    layers = [outage_map(scenario, sbs, z=z, nx=5, samples=SAMPLES, seed=1).max for z in best.zs]
    stack = np.stack(layers)
    np.testing.assert_array_equal(best.max, stack.min(axis=0))
    np.testing.assert_array_equal(best.best_z, best.zs[np.argmin(stack, axis=0)])
    np.testing.assert_array_equal(best.zs, np.linspace(scenario.h_min, scenario.h_max, 3))


def test_map_files_round_trip_and_mark_the_grid_minimum(tmp_path, scenario, sbs):
    m = outage_map(scenario, sbs, z=None, nx=5, nz=2, samples=SAMPLES, seed=0)
    cell = m.optimum_cell()
    assert cell["max"] == m.max.min()
    with np.load(m.save_npz(tmp_path / "m.npz")) as npz:  # closed here, not whenever the GC runs
        np.testing.assert_array_equal(npz["max"], m.max)
        iy, ix = np.unravel_index(np.argmin(npz["max"]), npz["max"].shape)
        assert [npz["xs"][ix], npz["ys"][iy], npz["best_z"][iy, ix]] == cell["point"]
        assert json.loads(str(npz["scenario_json"])) == scenario.to_dict()
    with open(m.save_csv(tmp_path / "m.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 25
    assert min(float(r["max_outage"]) for r in rows) == cell["max"]
    png = m.plot(tmp_path / "m.png", optimum_point=cell["point"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_altitude_profile_matches_positions_straight_above_the_point(tmp_path, scenario, sbs):
    prof = altitude_profile(scenario, sbs, (60.0, 80.0), nz=7, samples=SAMPLES, seed=3)
    zs = np.linspace(scenario.h_min, scenario.h_max, 7)
    np.testing.assert_array_equal(prof.zs, zs)
    ref = thzcore.outage_many(scenario, np.column_stack([np.full(7, 60.0), np.full(7, 80.0), zs]), sbs, SAMPLES, 3)
    np.testing.assert_array_equal(prof.max, ref.max)
    assert prof.best()["z"] == zs[np.argmin(ref.max)]
    assert prof.plot(tmp_path / "p.png").stat().st_size > 5000


@pytest.mark.parametrize("z", [10.0, 131.0, float("nan")])
def test_map_rejects_an_altitude_outside_the_feasible_range(scenario, sbs, z):
    with pytest.raises(ValueError, match="h_min, h_max"):
        outage_map(scenario, sbs, z=z, nx=3, samples=SAMPLES)


def test_map_rejects_a_one_point_grid(scenario, sbs):
    with pytest.raises(ValueError, match="nx"):
        outage_map(scenario, sbs, z=60.0, nx=1, samples=SAMPLES)
