"""``thz sweep`` / ``thzcore.sweep.run`` on the serial backend: the grid, the checks of a
spec, the outputs against direct API calls, resuming, fail-soft, Ctrl-C (issue 11).
The Ray backend is tested in test_sweep_ray.py."""

import itertools
import json
from typing import Annotated

import numpy as np
import pytest

pytest.importorskip("pyarrow")
import pyarrow.parquet as pq

import thzcore
from thzcore.allocate import DEFAULT_RTOL as ALLOC_DEFAULT_RTOL
from thzcore.cli import main
from thzcore.outage import initial_topology
from thzcore.sweep import SpecError, SweepInterrupted, TaskContext, load_spec, plan, run, task
from thzcore.sweep.params import Count
from thzcore.sweep.store import journal_path

OUTAGE = {
    "task": "outage",
    "params": {"uav": [75, 75, 80], "samples": 3000},
    "topology": {"kind": "uniform", "m": 3},
}


def spec(**changes):
    d = json.loads(json.dumps(OUTAGE))
    for k, v in changes.items():
        d[k] = v
    return d


def serial(s, out, **kw):
    return run(s, out=out, backend="serial", **kw)


# -- the grid ------------------------------------------------------------------------------


def test_product_grid_order_and_values():
    s = load_spec(
        spec(
            axes={
                "scenario.sigma_theta_deg": [1, 2.5],
                "topology.seed": {"range": [3, 9, 2]},
                "params.seed": {"linspace": [0, 4, 3]},
            }
        )
    )
    pts = plan(s)
    expected = list(itertools.product([1.0, 2.5], [3, 5, 7], [0, 2, 4]))
    got = [(p.given["scenario.sigma_theta_deg"], p.given["topology.seed"], p.given["params.seed"]) for p in pts]
    assert got == expected  # the first axis varies slowest
    assert [p.index for p in pts] == list(range(18))
    assert all(isinstance(p.given["params.seed"], int) for p in pts)  # linspace 0.0, 2.0 -> integer seeds


def test_zip_and_zip_groups():
    z = plan(load_spec(spec(combine="zip", axes={"scenario.n_uav": [8, 16], "scenario.n_sbs": [10, 20]})))
    assert [(p.given["scenario.n_uav"], p.given["scenario.n_sbs"]) for p in z] == [(8, 10), (16, 20)]
    g = plan(
        load_spec(
            spec(
                zip=[["scenario.n_uav", "scenario.n_sbs"]],
                axes={"scenario.n_uav": [8, 16], "topology.seed": [0, 1, 2], "scenario.n_sbs": [10, 20]},
            )
        )
    )
    got = [(p.given["scenario.n_uav"], p.given["scenario.n_sbs"], p.given["topology.seed"]) for p in g]
    assert got == [(8, 10, 0), (8, 10, 1), (8, 10, 2), (16, 20, 0), (16, 20, 1), (16, 20, 2)]


def test_topologies_are_the_library_draws():
    pts = plan(load_spec(spec(topology={"seed": 4})))  # kind "initial": the topology process's first draw
    sc = thzcore.Scenario()
    assert pts[0].job.sbs == initial_topology(sc, np.random.default_rng(4)).tolist()
    pts = plan(load_spec(spec(topology={"kind": "uniform", "m": 5, "seed": 4})))
    assert pts[0].job.sbs == thzcore.random_topology(sc, 5, 4).tolist()
    pts = plan(load_spec(spec(topology={"sbs": [[1, 2], [3, 4]]})))
    assert pts[0].job.sbs == [[1.0, 2.0], [3.0, 4.0]]


def test_key_is_a_hash_of_every_input():
    base = plan(load_spec(spec()))[0].job.key
    # The same inputs written differently: a float field as an integer, a default given explicitly.
    assert plan(load_spec(spec(scenario={"sigma_theta_deg": 2})))[0].job.key == base
    assert plan(load_spec(spec(params={**OUTAGE["params"], "seed": 0, "method": "mc"})))[0].job.key == base
    changed = [
        spec(scenario={"sigma_theta_deg": 2.5}),
        spec(params={**OUTAGE["params"], "seed": 1}),
        spec(topology={"kind": "uniform", "m": 3, "seed": 1}),
        spec(params={**OUTAGE["params"], "uav": [75, 75, 81]}),
    ]
    keys = {plan(load_spec(s))[0].job.key for s in changed}
    assert len(keys) == 4 and base not in keys


# -- bad specs ------------------------------------------------------------------------------

BAD = [
    (spec(task="nope"), "task = 'nope' is out of range"),
    (spec(scenario={"n_uavs": 20}), "unknown Scenario field scenario.n_uavs"),
    (spec(params={"uav": [1, 2, 3], "sample": 5}), "unknown parameter params.sample"),
    (spec(td3={"gamma": 0.5}), "does not train"),
    (spec(topology={"kind": "uniform", "m": 3, "count": 2}), "unknown key topology.count"),
    (spec(axes={"scenario.n_uav": []}), "axes.scenario.n_uav is empty"),
    (spec(axes={"n_uav": [1]}), "needs a namespace"),
    (spec(combine="zip", axes={"scenario.n_uav": [8, 16], "topology.seed": [0, 1, 2]}), "equal lengths"),
    (spec(combine="outer"), "combine = 'outer' is out of range"),
    (spec(axes={"scenario.n_uav": [20, 0]}), "point 1 (scenario.n_uav=0): n_uav"),
    (spec(axes={"params.seed": [0, -1]}), "params.seed = -1 is out of range"),
    (spec(axes={"scenario.sigma_theta_deg": [2, 90]}), "sigma_theta_deg"),
    (spec(topology={"kind": "uniform", "m": 7}), "topology.m = 7 is out of range"),
    (spec(params={"samples": 5}), "needs params.uav"),
    (spec(axes={"params.seed": [1, 1]}), "have the same inputs"),
    ({"task": "map", "params": {"z": 200.0}}, "params.z = 200.0 is out of range"),
    ({"task": "optimum", "params": {"start": [75, 75, 10]}}, "params.start"),
    ({"task": "allocate", "params": {"uav": [75, 75, 60], "sizes": []}}, "params.sizes = [] is out of range"),
    ({"task": "pilot", "params": {"pilot": "no/such/run"}}, "params.pilot: pilot 'no/such/run' is out of range"),
    ({"task": "pilot", "params": {"flight_s": 0.5}}, "params.flight_s = 0.5 is out of range"),
    ({"task": "pilot", "params": {"pilot": "default@sha256:deadbeef"}}, "not the pinned deadbeef"),
    ({"task": "pilot", "scenario": {"m_u": 4}}, "scenario.m_u = 4 is out of range for params.pilot: allowed 6"),
    ({"task": "allocate", "params": {"uav": [75, 75, 60], "sizes": [8, 0]}}, "params.sizes[1] = 0 is out of range"),
    (spec(scenario={"sigma_theta_deg": 2}, axes={"scenario.sigma_theta_deg": [1, 2]}), "both in [scenario]"),
]


@pytest.mark.parametrize("bad, needle", BAD, ids=[n for _, n in BAD])
def test_bad_spec_is_refused_before_any_task(tmp_path, bad, needle):
    out = tmp_path / "t.parquet"
    with pytest.raises((SpecError, ValueError), match=None) as exc:
        serial(bad, out)
    assert needle in str(exc.value)
    assert not out.exists() and not journal_path(out).exists()


def test_cli_bad_spec_exits_2_with_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('task = "outage"\n[params]\nuav = [75, 75, 80]\n[axes]\n"scenario.n_uav" = []\n')
    assert main(["sweep", str(p), "--backend", "serial"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("thz: error: ") and "is empty" in err
    assert not (tmp_path / "bad.parquet").exists()
    p.write_text("task = [")
    assert main(["sweep", str(p)]) == 2
    assert capsys.readouterr().err.startswith(f"thz: error: {p}: ")


# -- outputs, resuming, fail-soft -------------------------------------------------------------------


def test_outputs_equal_direct_calls(tmp_path):
    s = spec(axes={"scenario.sigma_theta_deg": [1.0, 3.0], "topology.seed": [0, 1]})
    r = serial(s, tmp_path / "o.parquet", csv=True)
    rows = r.table.to_pylist()
    assert (r.points, r.computed, r.failed, len(rows)) == (4, 4, 0, 4)
    for row in rows:
        sc = thzcore.Scenario(sigma_theta_deg=row["scenario.sigma_theta_deg"])
        sbs = thzcore.random_topology(sc, 3, row["topology.seed"])
        ref = thzcore.outage(sc, [75, 75, 80], sbs, samples=3000, seed=0)
        assert row["per_link"] == ref.per_link.tolist() and row["max"] == ref.max and row["sbs"] == sbs.tolist()
        assert row["error"] is None and row["wall_time_s"] > 0 and row["node_id"] is None
        assert json.loads(row["inputs"])["scenario"]["sigma_theta_deg"] == row["scenario.sigma_theta_deg"]
    assert pq.read_table(r.out).to_pylist() == rows
    header = (tmp_path / "o.csv").read_text().splitlines()[0]
    assert header.startswith('"index","key","task"') and len((tmp_path / "o.csv").read_text().splitlines()) == 5


def test_optimum_and_map_tasks_equal_direct_calls(tmp_path):
    small = {"grid_xy": 4, "grid_z": 3, "search_samples": 256, "final_samples": 2000}
    r = serial({"task": "optimum", "params": small, "topology": {"seed": 2}}, tmp_path / "opt.parquet")
    row = r.table.to_pylist()[0]
    sc = thzcore.Scenario()
    sbs = initial_topology(sc, np.random.default_rng(2))
    ref = thzcore.optimum(sc, sbs, seed=0, **small)
    assert row["point"] == ref.point.tolist() and row["max"] == ref.max
    assert row["centroid_best_z_max"] == ref.baseline("centroid_best_z").max
    r = serial(
        {"task": "map", "params": {"nx": 5, "z": 60.0, "samples": 500}, "topology": {"seed": 2}}, tmp_path / "m.parquet"
    )
    row = r.table.to_pylist()[0]
    m = thzcore.outage_map(sc, sbs, z=60.0, nx=5, samples=500)
    assert row["map_max"] == m.max.tolist() and row["best_max"] == m.optimum_cell()["max"]


def test_allocate_task_equals_the_direct_call(tmp_path):
    params = {"uav": [75, 75, 60], "sizes": [20, 12, 12, 16], "max_evaluations": 12}
    s = {
        "task": "allocate",
        "params": params,
        "topology": {"kind": "uniform", "m": 2},
        "axes": {"params.power": [True, False]},
    }
    rows = serial(s, tmp_path / "a.parquet").table.to_pylist()
    assert [r["error"] for r in rows] == [None, None]
    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 2, 0)
    for row in rows:
        ref = thzcore.allocate(sc, [75, 75, 60], sbs, row["params.power"], True, sizes=[12, 16, 20], max_evaluations=12)
        assert row["max_after"] == ref.max and row["pt_w"] == ref.pt_w.tolist() and row["n_uav"] == ref.n_uav.tolist()
        # the scenario's own powers and sizes, by an independent outage call at the allocation's tolerance
        assert row["max_before"] == pytest.approx(
            thzcore.outage(sc, [75, 75, 60], sbs, method="quadrature", rtol=ALLOC_DEFAULT_RTOL).max, rel=1e-9
        )
        assert set(row["n_uav"]) <= {12, 16, 20}
    assert json.loads(rows[0]["inputs"])["params"]["sizes"] == [12, 16, 20]


def test_pilot_task_equals_the_held_out_judgement_and_is_keyed_by_the_weights(tmp_path):
    from thzcore import pilot as pilot_mod
    from thzcore.evaluation import OracleCache, judge_topology

    s = {"task": "pilot", "params": {"refine": False, "flight_s": 20.0}, "topology": {"seed": 1000}}
    row = serial(s, tmp_path / "p.parquet").table.to_pylist()[0]
    assert row["error"] is None
    sc = thzcore.Scenario()
    sbs = initial_topology(sc, np.random.default_rng(1000))
    p = pilot_mod.load()
    orc = OracleCache(sc, None, p.geometry).get(0, sbs)
    ref = judge_topology(p, sc, sbs, orc, with_refinement=False, flight_s=20.0)
    assert row["hover_max"] == ref.hover_outage and row["hover_point"] == ref.hover_point
    assert row["oracle_max"] == thzcore.optimum(sc, sbs, start=[75, 75, 80], method="quadrature").max
    assert row["hover_over_oracle"] == pytest.approx(row["hover_max"] / row["oracle_max"], rel=1e-12)
    assert row["refined_max"] is None
    # the same path with other weights is another row
    meta, arrays = pilot_mod.read(pilot_mod.resolve("default"))
    first = pilot_mod.save(tmp_path / "a.npz", arrays, meta)
    keyed = {**s, "params": {**s["params"], "pilot": str(first)}}
    key_a = plan(load_spec(keyed))[0].job.key
    arrays = {k: (v * 1.01 if k.startswith("mu") else v) for k, v in arrays.items()}
    pilot_mod.save(first, arrays, {k: v for k, v in meta.items() if k != "format"})
    assert plan(load_spec(keyed))[0].job.key != key_a


def test_rerun_skips_done_rows_and_computes_each_missing_one_once(tmp_path):
    out = tmp_path / "r.parquet"
    s = spec(axes={"topology.seed": {"range": [0, 6]}})
    first = serial(s, out)
    again = serial(s, out)
    assert (again.skipped, again.computed) == (6, 0)
    assert again.table.to_pylist() == first.table.to_pylist()  # same wall times: nothing recomputed
    lines = journal_path(out).read_text().splitlines()
    assert len(lines) == 6
    # Lose rows 1 and 4 and cut the last line short, as a kill during a write would.
    kept = [lines[0], lines[2], lines[3]]
    journal_path(out).write_text("\n".join(kept) + "\n" + lines[5][: len(lines[5]) // 2])
    third = serial(s, out)
    assert (third.skipped, third.computed) == (3, 3)
    final = third.table.to_pylist()
    assert [r["key"] for r in final] == [r["key"] for r in first.table.to_pylist()]
    before = {r["key"]: r for r in first.table.to_pylist()}
    unchanged = [r for r in final if r["finished_at"] == before[r["key"]]["finished_at"]]
    assert {r["index"] for r in unchanged} == {0, 2, 3}
    assert len(journal_path(out).read_text().splitlines()) == 6  # the cut line was dropped, 3 appended
    # A grown grid computes only the new points.
    grown = serial(spec(axes={"topology.seed": {"range": [0, 8]}}), out)
    assert (grown.skipped, grown.computed, len(grown.table)) == (6, 2, 8)


def test_table_alone_is_enough_to_resume(tmp_path):
    out = tmp_path / "t.parquet"
    s = spec(axes={"topology.seed": [0, 1, 2]})
    first = serial(s, out)
    journal_path(out).unlink()
    again = serial(s, out)
    assert (again.skipped, again.computed) == (3, 0)
    assert again.table.column("max").to_pylist() == first.table.column("max").to_pylist()


def test_failing_task_is_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    # a failure only the task meets (the spec checks cannot see it): odd points raise
    s = {"task": "test_failing_odd", "axes": {"params.i": {"range": [0, 4]}}}
    out = tmp_path / "f.parquet"
    r = serial(s, out)
    rows = r.table.to_pylist()
    assert (r.computed, r.failed) == (4, 2)
    for row in rows:
        if row["params.i"] % 2:
            assert row["error"] == f"ValueError: point {row['params.i']} is odd" and row["i"] is None
        else:
            assert row["error"] is None and row["i"] == row["params.i"]
    again = serial(s, out)
    assert (again.skipped, again.computed, again.failed) == (2, 2, 2)  # failed rows run again
    path = tmp_path / "f.toml"
    path.write_text('task = "test_failing_odd"\n[params]\ni = 3\n')
    assert main(["sweep", str(path), "--backend", "serial"]) == 1
    out_text, err = capsys.readouterr()
    assert "1 computed (1 failed)" in out_text and "first error: ValueError: point 3 is odd" in err


Small = Annotated[int, Count(-1, 100)]


@task("test_interruptible", "test only: Ctrl-C arrives during point `stop`")
def _interruptible(ctx: TaskContext, *, i: Small = 0, stop: Small = -1) -> dict:
    if i == stop:
        raise KeyboardInterrupt
    return {"i": i, "n": len(ctx.sbs)}


@task("test_failing_odd", "test only: odd points raise")
def _failing_odd(ctx: TaskContext, *, i: Small = 0) -> dict:
    if i % 2:
        raise ValueError(f"point {i} is odd")
    return {"i": i}


def test_ctrl_c_keeps_every_finished_row(tmp_path):
    out = tmp_path / "c.parquet"
    s = {"task": "test_interruptible", "params": {"stop": 3}, "axes": {"params.i": {"range": [0, 6]}}}
    with pytest.raises(SweepInterrupted) as exc:
        serial(s, out)
    assert exc.value.result.interrupted and exc.value.result.computed == 3
    assert pq.read_table(out).column("params.i").to_pylist() == [0, 1, 2]
    assert "interrupted" in exc.value.result.summary()


def test_a_task_is_one_function_with_checked_parameters():
    from thzcore.sweep.registry import TASKS

    t = TASKS["test_interruptible"]
    assert list(t.params) == ["i", "stop"] and t.params["i"].default == 0
    with pytest.raises(ValueError, match=r"params.i = -5 is out of range: allowed an integer in \[-1, 100\]"):
        t.resolve({"i": -5})
    with pytest.raises(TypeError, match="needs one check"):

        @task("test_unchecked", "no check")
        def _bad(ctx: TaskContext, *, x: int = 0) -> dict:
            return {}


TINY_TD3 = {
    "episodes": 2,
    "episode_steps": 3,
    "learning_starts": 4,
    "batch_size": 4,
    "buffer_size": 16,
    "outage_samples": 128,
    "outage_method": "mc",
}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_train_task_equals_run_paper(tmp_path):
    pytest.importorskip("stable_baselines3")
    from thzcore.train import TD3Config, run_paper

    s = {
        "task": "train",
        "topology": {"kind": "uniform", "m": 3, "seed": 5},
        "params": {"oracle": False},
        "td3": TINY_TD3,
        "combine": "zip",
        "axes": {"params.seed": [0, 1], "td3.gamma": [0.9, 0.5]},
    }
    r = serial(s, tmp_path / "train.parquet")
    assert (r.computed, r.failed) == (2, 0)
    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 3, 5)
    for row in r.table.to_pylist():
        cfg = TD3Config(**TINY_TD3, gamma=row["td3.gamma"])
        ref = run_paper(sc, sbs, cfg, row["params.seed"], None, oracle=False, progress=False)
        assert row["episode_rewards"] == ref["episode_rewards"] and row["hover_point"] == ref["hover_point"]
        assert json.loads(row["inputs"])["td3"]["gamma"] == row["td3.gamma"]


def test_cli_lists_tasks_and_dry_runs(tmp_path, capsys):
    assert main(["sweep", "--list-tasks"]) == 0
    out = capsys.readouterr().out
    for name in ("outage", "optimum", "map", "train"):
        assert f"\n{name}: " in "\n" + out
    assert "params.uav: 3 finite coordinates" in out and "required" in out
    p = tmp_path / "d.toml"
    p.write_text('task = "outage"\n[params]\nuav = [75, 75, 80]\nsamples = 100\n[axes]\n"topology.seed" = [1, 2, 3]\n')
    assert main(["sweep", str(p), "--backend", "serial"]) == 0
    (tmp_path / "d.rows.jsonl").write_text("\n".join((tmp_path / "d.rows.jsonl").read_text().splitlines()[:1]) + "\n")
    assert main(["sweep", str(p), "--dry-run"]) == 0
    assert f"{p}: task outage, 3 points, 2 to compute; table {tmp_path / 'd.parquet'}" in capsys.readouterr().out


# -- every point checked before task 1 (the probe's findings) --------------------------------


@pytest.mark.parametrize("name", ["outage", "allocate"])
def test_a_uav_below_the_ground_at_any_point_is_refused_before_task_1(tmp_path, name):
    # point 0 is fine and would run first; point 1 would fail in its task
    s = {"task": name, "params": {"rtol": 0.05} if name == "allocate" else {"method": "quadrature"}}
    s["axes"] = {"params.uav": [[75, 75, 80], [75, 75, 0]]}
    out = tmp_path / "u.parquet"
    with pytest.raises(SpecError, match=r"point 1 .*params.uav = \[75.0, 75.0, 0.0\] is out of range: allowed z > 0"):
        serial(s, out)
    assert not out.exists() and not journal_path(out).exists()
    # outside the flight box but above the ground: the calculators compute it (as thz outage does)
    s["axes"] = {"params.uav": [[75, 75, 80], [300, 75, 200]]}
    assert [p.job.params["uav"] for p in plan(load_spec(s))] == [[75.0, 75.0, 80.0], [300.0, 75.0, 200.0]]


def test_rtol_at_a_monte_carlo_point_is_refused_before_task_1(tmp_path):
    # point 0 (quadrature) would run; point 1 would fail in thzcore.outage
    s = spec(params={"uav": [75, 75, 80], "rtol": 0.01}, axes={"params.method": ["quadrature", "mc"]})
    out = tmp_path / "o.parquet"
    with pytest.raises(SpecError, match="point 1 .*params.rtol applies only to method = 'quadrature', not 'mc'"):
        serial(s, out)
    assert not out.exists() and not journal_path(out).exists()


@pytest.mark.parametrize(
    "params, needle",
    [
        ({"power": False, "total_power_w": 0.01}, "params.total_power_w budgets the allocated powers"),
        ({"size": False, "sizes": [12, 16]}, "params.sizes sets the sizes the allocation searches"),
    ],
)
def test_an_allocation_option_of_a_lever_that_is_off_is_refused_before_task_1(tmp_path, params, needle):
    s = {"task": "allocate", "params": {"uav": [75, 75, 80], **params}, "topology": {"kind": "uniform", "m": 2}}
    with pytest.raises(SpecError, match=needle):
        serial(s, tmp_path / "a.parquet")


def test_rtol_has_one_range_in_every_task_and_the_core():
    from thzcore.sweep.registry import TASKS

    ranges = {name: TASKS[name].params["rtol"].check.describe() for name in ("outage", "allocate")}
    assert ranges == {"outage": "[0, 0.5]", "allocate": "[0, 0.5]"}
    for name, extra in (("outage", {"method": "quadrature"}), ("allocate", {})):
        for ok in (0.0, 0.5):
            s = {"task": name, "params": {"uav": [75, 75, 80], "rtol": ok, **extra}}
            assert plan(load_spec(s))[0].job.params["rtol"] == ok
        for bad in (-1e-3, 0.6):
            s = {"task": name, "params": {"uav": [75, 75, 80], "rtol": bad, **extra}}
            with pytest.raises(SpecError, match=r"params.rtol = .* is out of range: allowed \[0, 0.5\]"):
                plan(load_spec(s))
    # the core's own rule, which the Python API passes on: the same closed range
    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 2, 0)
    for call in (
        lambda r: thzcore.outage(sc, [75, 75, 80], sbs, method="quadrature", rtol=r, atol=1e-6),
        lambda r: thzcore.allocate(sc, [75, 75, 80], sbs, True, False, rtol=r, max_evaluations=2),
    ):
        assert 0.0 <= call(0.5).max <= 1.0
        with pytest.raises(ValueError, match=r"rtol = 0.6 is out of range: allowed \[0, 0.5\]"):
            call(0.6)
    # rtol = 0 is the absolute tolerance alone: valid and converged (checked where it is cheap)
    r = thzcore.outage(sc, [75, 75, 80], sbs, method="quadrature", rtol=0.0, atol=1e-6)
    ref = thzcore.outage(sc, [75, 75, 80], sbs, method="quadrature", rtol=1e-6)
    assert np.allclose(r.per_link, ref.per_link, rtol=0, atol=3e-6)


def _pilot_copy(path):
    from thzcore import pilot as pilot_mod

    meta, arrays = pilot_mod.read(pilot_mod.resolve("default"))
    path.parent.mkdir(parents=True, exist_ok=True)
    return pilot_mod.save(path, arrays, meta)


def test_a_relative_pilot_path_in_a_spec_file_is_the_spec_directory_s(tmp_path, monkeypatch):
    study = tmp_path / "study"
    pilot = _pilot_copy(study / "pilots" / "p.npz")
    spec_file = study / "s.toml"
    spec_file.write_text('task = "pilot"\n[params]\npilot = "pilots/p.npz"\nrefine = false\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the spec's directory, not the current one, anchors the path
    (point,) = plan(load_spec(spec_file))
    source = point.job.params["pilot"].rpartition("@sha256:")[0]
    assert source == str(pilot.resolve())
    # the same for an axis, and a mapping (no file) keeps the current directory, as its `out` does
    spec_file.write_text('task = "pilot"\n[params]\nrefine = false\n[axes]\n"params.pilot" = ["pilots/p.npz"]\n')
    assert plan(load_spec(spec_file))[0].job.key == point.job.key
    with pytest.raises(SpecError, match="params.pilot: pilot 'pilots/p.npz' is out of range"):
        plan(load_spec({"task": "pilot", "params": {"pilot": "pilots/p.npz"}}))
    assert load_spec(spec_file).out == study / "s.parquet"


def test_a_pilot_file_is_hashed_and_loaded_once_for_a_whole_grid(tmp_path, monkeypatch):
    from thzcore import pilot as pilot_mod
    from thzcore.sweep import params as params_mod
    from thzcore.sweep import tasks as tasks_mod

    pilot = _pilot_copy(tmp_path / "p.npz")
    params_mod._digest.cache_clear()
    tasks_mod._load_pilot.cache_clear()
    loads = []
    real_load = pilot_mod.load
    monkeypatch.setattr(pilot_mod, "load", lambda source: loads.append(source) or real_load(source))
    s = {"task": "pilot", "params": {"pilot": str(pilot), "refine": False}, "axes": {"topology.seed": [1, 2, 3, 4]}}
    assert len(plan(load_spec(s))) == 4
    assert params_mod._digest.cache_info().misses == 1 and loads == [str(pilot)]
    # a rewritten file is hashed again, and its new digest is what the key names
    meta, arrays = pilot_mod.read(pilot)
    pilot_mod.save(pilot, {k: v * 1.01 for k, v in arrays.items()}, {k: v for k, v in meta.items() if k != "format"})
    assert len(plan(load_spec(s))) == 4 and params_mod._digest.cache_info().misses == 2 and len(loads) == 2


# -- the output path ----------------------------------------------------------------------------


@pytest.mark.parametrize("out", [".", "results/", "s.toml", "results.csv"])
def test_out_must_name_a_parquet_file_so_nothing_else_is_overwritten(tmp_path, capsys, out):
    spec_file = tmp_path / "s.toml"
    text = f'task = "outage"\nout = "{out}"\n[params]\nuav = [75, 75, 80]\nsamples = 100\n'
    spec_file.write_text(text)
    assert main(["sweep", str(spec_file), "--backend", "serial"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"out = '{out}' is out of range: allowed a file path ending in .parquet" in err
    spec_file.write_text(text.replace(f'out = "{out}"\n', ""))
    assert main(["sweep", str(spec_file), "--backend", "serial", "--out", str(tmp_path / out)]) == 2
    assert "--out = " in capsys.readouterr().err
    assert spec_file.read_text() == text.replace(f'out = "{out}"\n', "")  # the spec itself is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_out_that_is_a_directory_or_a_foreign_file_is_refused(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('task = "outage"\n[params]\nuav = [75, 75, 80]\nsamples = 100\n')
    (tmp_path / "d.parquet").mkdir()
    assert main(["sweep", str(spec_file), "--backend", "serial", "--out", str(tmp_path / "d.parquet")]) == 2
    assert "is a directory" in capsys.readouterr().err
    foreign = tmp_path / "notes.parquet"
    foreign.write_text("my notes")
    assert main(["sweep", str(spec_file), "--backend", "serial", "--out", str(foreign)]) == 2
    assert "not a sweep table" in capsys.readouterr().err and foreign.read_text() == "my notes"
    import pyarrow as pa

    pq.write_table(pa.table({"x": [1, 2]}), foreign)  # a Parquet table, but someone else's
    before = foreign.read_bytes()
    assert main(["sweep", str(spec_file), "--backend", "serial", "--out", str(foreign)]) == 2
    assert "not a sweep's" in capsys.readouterr().err and foreign.read_bytes() == before


def test_a_missing_output_directory_is_created(tmp_path):
    out = tmp_path / "new" / "deeper" / "t.parquet"
    r = serial(spec(), out)
    assert r.computed == 1 and out.is_file() and journal_path(out).is_file()


@pytest.mark.parametrize(
    "extra", [["--threads-per-task", "2"], ["--num-cpus", "1"], ["--node-ip-address", "127.0.0.2"]]
)
def test_ray_options_with_the_serial_backend_exit_2_instead_of_being_ignored(tmp_path, capsys, extra):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('task = "outage"\n[params]\nuav = [75, 75, 80]\nsamples = 100\n')
    assert main(["sweep", str(spec_file), "--backend", "serial", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{extra[0]} applies to --backend ray only" in err
    with pytest.raises(ValueError, match="threads_per_task applies to the ray backend only"):
        serial(spec(), tmp_path / "t.parquet", threads_per_task=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]
