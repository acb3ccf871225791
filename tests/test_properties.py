"""Property-based tests (hypothesis) over the public API and the CLI parser (issue 13).

For random in-range and out-of-range values of every Scenario field, every array argument
(dtype, shape, memory order, NaN, inf) and every count: the only exceptions are ValueError
and TypeError (MemoryError only beyond the machine, never here); every outage is a
probability; no call takes more than TIME_BUDGET_S or raises the process's peak memory by
more than MEMORY_BUDGET_MB. Example counts are bounded for CI (profile "ci", derandomized);
``THZ_HYPOTHESIS_PROFILE=thorough`` explores ten times as many.
"""

from __future__ import annotations

import contextlib
import io
import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import thzcore

settings.register_profile(
    "ci", max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("thorough", max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("THZ_HYPOTHESIS_PROFILE", "ci"))

TIME_BUDGET_S = 10.0
"""Largest wall time of one call (the quadrature caps its own work at about 3 s idle)."""
MEMORY_BUDGET_MB = 512
"""Largest rise of the process's peak resident memory in one call."""
ALLOWED = (ValueError, TypeError)

SC = thzcore.Scenario()
SBS = np.array([[30.0, 40.0], [120.0, 50.0]])
UAV = np.array([75.0, 75.0, 80.0])


def _peak_kib() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            return int(next(line.split()[1] for line in fh if line.startswith("VmHWM:")))
    except (OSError, StopIteration):
        return None


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # resets VmHWM to the current resident size
        return True
    except OSError:
        return False


def within_budget(call: Callable[[], Any]) -> Any:
    """``call()`` under the invariants: returns its value, or None when it raised an allowed
    exception; fails on any other exception, on the time budget and on the memory budget."""
    measured = _reset_peak()
    before = _peak_kib() if measured else None
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an unconverged quadrature says so
            result = call()
    except ALLOWED:
        result = None
    elapsed = time.perf_counter() - t0
    assert elapsed < TIME_BUDGET_S, f"{elapsed:.1f} s"
    if before is not None:
        after = _peak_kib()
        assert after is not None and (after - before) / 1024 < MEMORY_BUDGET_MB, f"{(after - before) / 1024:.0f} MiB"
    return result


def assert_probabilities(*arrays: Any) -> None:
    for a in arrays:
        a = np.asarray(a, dtype=float)
        assert np.all((a >= 0.0) & (a <= 1.0)), a


# -- values ----------------------------------------------------------------------------------------

ANY_NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.sampled_from([0, -0.0, 1e-300, 1e300, 2**63, -(2**63) - 1]),
)
WRONG_TYPES = st.one_of(
    st.none(), st.booleans(), st.text(max_size=3), st.binary(max_size=3), st.just([1, "a"]), st.just({"a": 1})
)


def near(default: float) -> st.SearchStrategy[float]:
    """Within a factor of about two of ``default`` (in range for every float field)."""
    return st.floats(-0.3, 0.3).map(lambda e: default * 10.0**e)


def field_value(field: Any) -> st.SearchStrategy[Any]:
    """In range about two times in three (a value near the default), else anything."""
    default = field.default
    if field.metadata.get("per_antenna"):
        if isinstance(default, int):
            valid: st.SearchStrategy[Any] = st.integers(1, 40)
            one: st.SearchStrategy[Any] = st.one_of(st.integers(-3, 600), ANY_NUMBER)
        else:
            valid, one = near(default), st.one_of(near(default), ANY_NUMBER)
        anything = st.one_of(
            one, st.lists(one, min_size=0, max_size=70), hnp.arrays(np.float64, st.integers(0, 8)), WRONG_TYPES
        )
    elif isinstance(default, int):
        valid = st.integers(max(0, default - 2), default + 2)
        anything = st.one_of(st.integers(-3, 70), st.integers(-(2**80), 2**80), st.floats(), WRONG_TYPES)
    elif default is None:
        valid = st.one_of(st.none(), st.floats(0, 200))
        anything = st.one_of(ANY_NUMBER, WRONG_TYPES)
    else:
        valid = near(default)
        anything = st.one_of(ANY_NUMBER, WRONG_TYPES)
    return st.one_of(valid, valid, anything)


SCENARIO_CHANGES = st.lists(
    st.sampled_from(thzcore.Scenario.fields()), min_size=1, max_size=3, unique_by=lambda f: f.name
).flatmap(lambda fields: st.fixed_dictionaries({f.name: field_value(f) for f in fields}))


def test_any_scenario_field_value_is_a_scenario_or_a_value_or_type_error():
    reached = []

    @given(changes=SCENARIO_CHANGES, method=st.sampled_from(["mc", "quadrature"]), seed=st.integers(0, 2**63 - 1))
    def prop(changes, method, seed):
        sc = within_budget(lambda: thzcore.Scenario(**changes))
        if sc is None:
            return
        m = min(2, sc.m_u)
        sbs = SBS[:m] * (sc.area_m / 150.0)
        uav = np.array([sc.area_m / 2, sc.area_m / 2, 0.5 * (sc.h_min + sc.h_max)])
        kw = {"samples": 512, "seed": seed} if method == "mc" else {"rtol": 1e-2}
        res = within_budget(lambda: thzcore.outage(sc, uav, sbs, method=method, **kw))
        if res is not None:
            reached.append(1)
            assert_probabilities(res.per_link, res.p_los, res.outage_given_los)
            assert np.all(np.isfinite(res.stderr)) and np.all(res.stderr >= 0)
        lb = within_budget(lambda: thzcore.link_budget(sc, uav, sbs))
        if lb is not None:
            assert_probabilities(lb.p_los)
            assert np.all(lb.path_gain >= 0) and np.all(lb.snr >= 0)

    prop()
    # the generator is not vacuous: a good share of the scenarios reaches the outage
    assert len(reached) >= settings().max_examples // 5, len(reached)


# -- arrays ----------------------------------------------------------------------------------------

DTYPES = st.sampled_from(
    [np.float64, np.float32, np.float16, np.int64, np.int8, np.uint8, np.bool_, np.complex128, np.dtype("U3")]
)


def arrays(shape: st.SearchStrategy[tuple[int, ...]]) -> st.SearchStrategy[Any]:
    """Arrays of any dtype and a given or random shape, C or Fortran order or strided, NaN and inf included."""

    def build(dtype: Any, shp: tuple[int, ...]) -> st.SearchStrategy[Any]:
        return hnp.arrays(dtype, shp)

    base = st.tuples(DTYPES, shape).flatmap(lambda t: build(*t))
    layout = st.sampled_from(["c", "f", "strided", "list"])

    def arrange(a: np.ndarray, how: str) -> Any:
        if how == "f":
            return np.asfortranarray(a)
        if how == "strided" and a.ndim >= 1:
            return np.repeat(a, 2, axis=0)[::2]
        if how == "list":
            return a.tolist()
        return a

    return st.tuples(base, layout).map(lambda t: arrange(*t))


SHAPES = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)
POINT = st.one_of(arrays(st.just((3,))), arrays(SHAPES))
GROUND = st.one_of(arrays(st.tuples(st.integers(0, 8), st.just(2))), arrays(SHAPES))
FINITE_POINT = hnp.arrays(np.float64, (3,), elements=st.floats(-200, 300))
FINITE_GROUND = hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.just(2)), elements=st.floats(-50, 200))


@given(
    uav=st.one_of(POINT, FINITE_POINT),
    sbs=st.one_of(GROUND, FINITE_GROUND),
    method=st.sampled_from(["mc", "quadrature"]),
)
def test_any_position_arrays_give_a_probability_or_a_value_or_type_error(uav, sbs, method):
    kw = {"samples": 256} if method == "mc" else {"rtol": 1e-2}
    res = within_budget(lambda: thzcore.outage(SC, uav, sbs, method=method, **kw))
    if res is not None:
        assert_probabilities(res.per_link, res.p_los)
    for call in (
        lambda: thzcore.link_budget(SC, uav, sbs),
        lambda: thzcore.spatial_angles(uav, sbs),
    ):
        within_budget(call)


@given(
    uavs=st.one_of(arrays(st.tuples(st.integers(0, 6), st.just(3))), arrays(SHAPES),
                   hnp.arrays(np.float64, st.tuples(st.integers(1, 5), st.just(3)), elements=st.floats(0, 150))),
    sbs=st.one_of(GROUND, FINITE_GROUND),
    method=st.sampled_from(["mc", "quadrature"]),
)  # fmt: skip
def test_outage_many_of_any_positions_is_probabilities_or_a_value_or_type_error(uavs, sbs, method):
    kw = {"samples": 256} if method == "mc" else {"rtol": 1e-2}
    res = within_budget(lambda: thzcore.outage_many(SC, uavs, sbs, method=method, **kw))
    if res is not None:
        assert_probabilities(res.per_link, res.max)


ANGLES = st.one_of(
    arrays(st.tuples(st.integers(0, 40))),
    arrays(SHAPES),
    hnp.arrays(np.float64, st.integers(0, 40), elements=st.floats(-1, 1)),
)


@given(tx=ANGLES, ty=ANGLES, los=st.booleans(), geometry=st.sampled_from(["exact3d", "paper", "flat", 3]))
def test_sinr_of_any_angle_arrays_is_non_negative_or_a_value_or_type_error(tx, ty, los, geometry):
    out = within_budget(lambda: thzcore.sinr(SC, UAV, SBS, tx, ty, geometry=geometry, los=los))
    if out is not None:
        assert out.ndim == 2 and out.shape[1] == 2 and np.all(np.isfinite(out)) and np.all(out >= 0)


@given(
    n=st.one_of(st.integers(-3, 600), st.integers(-(2**80), 2**80), WRONG_TYPES, st.floats()),
    psi=st.one_of(arrays(SHAPES), hnp.arrays(np.float64, SHAPES, elements=st.floats(-100, 100))),
    other=st.one_of(arrays(SHAPES), st.floats(allow_nan=True)),
)
def test_array_gain_of_any_input_is_in_zero_one_or_a_value_or_type_error(n, psi, other):
    g = within_budget(lambda: thzcore.array_gain(n, psi, other))
    if g is not None:
        assert np.all((g >= 0) & (g <= 1 + 1e-12))


# -- counts ------------------------------------------------------------------------------------------

COUNT = st.one_of(st.integers(-5, 5000), st.integers(-(2**80), 2**80), st.floats(), WRONG_TYPES)


@given(samples=COUNT, seed=COUNT)
def test_any_sample_count_and_seed_are_taken_or_refused(samples, seed):
    if isinstance(samples, int) and not isinstance(samples, bool) and samples > 200_000:
        assume(False)  # in range but long: the time budget is for the checks, not for big work
    res = within_budget(lambda: thzcore.outage(SC, UAV, SBS, samples=samples, seed=seed))
    if res is not None:
        assert_probabilities(res.per_link)
        assert res.samples == int(samples)
    draws = within_budget(lambda: thzcore.fluctuation_samples(SC, samples, seed))
    if draws is not None:
        assert len(draws[0]) == len(draws[1]) == int(samples)


@given(m=COUNT, seed=COUNT)
def test_any_random_topology_size_and_seed_are_taken_or_refused(m, seed):
    sbs = within_budget(lambda: thzcore.random_topology(SC, m, seed))
    if sbs is not None:
        assert sbs.shape == (int(m), 2) and np.all((sbs >= 0) & (sbs <= SC.area_m))


@given(
    nx=st.one_of(st.integers(-2, 6), COUNT),
    nz=st.one_of(st.integers(-2, 5), COUNT),
    z=st.one_of(st.none(), st.floats(0, 200), st.floats(allow_nan=True)),
    chunk=st.one_of(st.integers(-2, 50), COUNT),
)
def test_any_map_grid_is_a_map_or_a_value_or_type_error(nx, nz, z, chunk):
    for v in (nx, nz):
        if isinstance(v, int) and not isinstance(v, bool) and 6 < v:
            assume(v > 10**6)  # small grids run; large ones must be refused by the memory bound
    m = within_budget(lambda: thzcore.outage_map(SC, SBS, z=z, nx=nx, nz=nz, samples=64, chunk=chunk))
    if m is not None:
        assert_probabilities(m.max, m.per_link)


@given(
    grid_xy=st.one_of(st.integers(-1, 4), COUNT),
    grid_z=st.one_of(st.integers(-1, 3), COUNT),
    refine=st.one_of(st.integers(-1, 3), COUNT),
    max_iter=st.one_of(st.integers(-1, 5), WRONG_TYPES),
)
def test_any_optimum_settings_give_an_optimum_or_a_value_or_type_error(grid_xy, grid_z, refine, max_iter):
    for v in (grid_xy, grid_z, refine):
        if isinstance(v, int) and not isinstance(v, bool) and 4 < v:
            assume(v > 10**6)
    r = within_budget(
        lambda: thzcore.optimum(
            SC, SBS, grid_xy=grid_xy, grid_z=grid_z, refine_starts=refine, max_iter=max_iter,
            search_samples=64, final_samples=256, baseline_z_points=3,
        )
    )  # fmt: skip
    if r is not None:
        assert_probabilities(r.per_link)


@given(antennas=st.one_of(st.lists(st.integers(-3, 70), max_size=8), st.lists(st.integers(-(2**80), 2**80), max_size=3),
                          arrays(SHAPES), WRONG_TYPES))  # fmt: skip
def test_any_antenna_assignment_is_taken_or_refused(antennas):
    res = within_budget(lambda: thzcore.outage(SC, UAV, SBS, samples=128, antennas=antennas))
    if res is not None:
        assert_probabilities(res.per_link)


# -- the command line --------------------------------------------------------------------------------


def _option_strings() -> list[str]:
    import argparse

    from thzcore.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    opts = {o for p in sub.choices.values() for a in p._actions for o in a.option_strings}
    return sorted(opts - {"-h", "--help"})


OPTIONS = _option_strings()
TOKENS = st.one_of(
    st.sampled_from(OPTIONS),
    st.sampled_from(["outage", "map", "optimum", "train", "fly", "nan", "inf", "-inf", "", ",", "1,2", "-1,75,80",
                     "blocked", "mc", "quadrature", "paper", "1e400", "10**30", "0x10", "\ufeff1"]),
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True).map(repr),
    st.text(max_size=4),
)  # fmt: skip


@settings(max_examples=200)
@given(argv=st.lists(TOKENS, max_size=8))
def test_the_parser_takes_any_argv_or_reports_one_usage_error(argv):
    from thzcore.cli import build_parser
    from thzcore.cli.common import CliError

    try:
        build_parser().parse_args(argv)
    except CliError as exc:
        assert str(exc)


CLI_VALUES = st.one_of(
    st.integers(-3, 3000).map(str), st.floats(-1e3, 1e3).map(repr), st.sampled_from(["nan", "inf", "-1", "1e400", "x"])
)
OUTAGE_OPTIONS = [o for o in OPTIONS if o not in {"--json", "--overwrite", "--resume", "--samples", "--final-samples"}]


@given(
    pairs=st.lists(st.tuples(st.sampled_from(OUTAGE_OPTIONS), CLI_VALUES), max_size=3),
    samples=st.integers(1, 2000),
    method=st.sampled_from(["mc", "quadrature"]),
)
def test_thz_outage_with_any_options_exits_0_or_2_with_one_line(pairs, samples, method):
    from thzcore.cli import main

    argv = ["outage", "--uav", "75,75,80", "--sbs", "30,40", "--sbs", "120,50", "--method", method]
    if method == "mc":
        argv += ["--samples", str(samples)]
    for option, value in pairs:
        argv += [option, value]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = within_budget(lambda: main(argv))
    text = err.getvalue()
    assert code in (0, 2), (argv, code, text)
    if code == 2:
        assert text.count("\n") == 1 and text.startswith("thz: error: "), text
    else:
        assert not text or text.startswith("thz: warning: "), text


def test_the_budget_helper_catches_an_overrun():
    """The budget check itself must be able to fail (a mutant of the layer's own harness)."""
    with pytest.raises(AssertionError):
        within_budget(lambda: np.ones(int(MEMORY_BUDGET_MB * 1.5 * 2**20 / 8)).sum())
    with pytest.raises(KeyError):  # only ValueError and TypeError are allowed outcomes
        within_budget(lambda: {}["missing"])
