"""The `thz` command line: outputs equal the Python API, bad input exits 2 with one line (issue 3)."""

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

import thzcore
from thzcore.cli import build_parser, main
from thzcore.optimum import optimum

SBS = [[30.0, 40.0], [120.0, 50.0], [80.0, 130.0]]
SBS_ARGS = [a for x, y in SBS for a in ("--sbs", f"{x:g},{y:g}")]


def run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, argv):
    code, out, err = run(capsys, argv + ["--json"])
    assert code == 0, err
    return json.loads(out)


# -- thz outage ----------------------------------------------------------------------------


def test_outage_json_equals_the_python_api(capsys):
    d = run_json(
        capsys,
        [
            "outage",
            "--uav",
            "70,80,60",
            *SBS_ARGS,
            "--samples",
            "5000",
            "--seed",
            "7",
            "--gamma-th-db",
            "3",
            "--geometry",
            "paper",
        ],
    )
    sc = thzcore.Scenario(gamma_th_db=3.0)
    ref = thzcore.outage(sc, [70, 80, 60], SBS, 5000, 7, geometry="paper")
    assert d["per_link"] == ref.per_link.tolist()
    assert d["stderr"] == ref.stderr.tolist()
    assert d["p_los"] == ref.p_los.tolist()
    assert d["max"] == ref.max and d["qos"] == ref.qos
    assert (d["samples"], d["seed"], d["geometry"], d["method"]) == (5000, 7, "paper", "mc")
    assert d["scenario"] == sc.to_dict()
    assert d["uav"] == [70.0, 80.0, 60.0] and d["sbs"] == SBS
    lb = thzcore.link_budget(sc, [70, 80, 60], SBS)
    assert d["distance_m"] == lb.distance_m.tolist()


def test_outage_median_sinr_is_the_median_over_los_fluctuation_draws(capsys):
    d = run_json(capsys, ["outage", "--uav", "70,80,60", *SBS_ARGS, "--samples", "3000", "--seed", "2"])
    sc = thzcore.Scenario()
    tx, ty = thzcore.fluctuation_samples(sc, 3000, 2)
    g = thzcore.sinr(sc, [70, 80, 60], SBS, tx, ty, los=True)
    np.testing.assert_allclose(d["median_sinr_db_given_los"], 10 * np.log10(np.median(g, axis=0)), rtol=1e-12)
    # Consistency with the estimator: Pr[SINR < th | LoS] is below 1/2 exactly when the median is above th.
    for med, pl in zip(d["median_sinr_db_given_los"], d["outage_given_los"], strict=True):
        assert (med > sc.gamma_th_db) == (pl < 0.5)


def test_outage_table_names_the_conditioning_and_the_qos_verdict(capsys):
    code, out, _ = run(capsys, ["outage", "--uav", "70,80,60", *SBS_ARGS, "--samples", "2000"])
    assert code == 0
    assert "given LoS" in out and "QoS" in out and "network outage" in out
    assert len([ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]) == len(SBS)


def test_options_override_the_scenario_file(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nsigma_theta_deg = 1.0\ngamma_th_db = 8.0\nnlos_loss_db = "blocked"\n')
    d = run_json(
        capsys,
        [
            "outage",
            "--scenario",
            str(toml),
            "--gamma-th-db",
            "4",
            "--nlos-loss-db",
            "25",
            "--n-uav",
            "20,20,24,20,20,20",
            "--uav",
            "70,80,60",
            *SBS_ARGS,
            "--samples",
            "2000",
        ],
    )
    sc = thzcore.Scenario(sigma_theta_deg=1.0, gamma_th_db=4.0, nlos_loss_db=25.0, n_uav=[20, 20, 24, 20, 20, 20])
    assert d["scenario"] == sc.to_dict()
    assert d["per_link"] == thzcore.outage(sc, [70, 80, 60], SBS, 2000, 0).per_link.tolist()


def test_sbs_file_and_random_topology_give_the_same_sbs_as_the_api(tmp_path, capsys):
    f = tmp_path / "sbs.csv"
    f.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in SBS))
    d = run_json(capsys, ["outage", "--uav", "70,80,60", "--sbs-file", str(f), "--samples", "1000"])
    assert d["sbs"] == SBS
    d = run_json(capsys, ["outage", "--uav", "70,80,60", "--random", "4", "--seed", "9", "--samples", "1000"])
    assert d["sbs"] == thzcore.random_topology(thzcore.Scenario(), 4, 9).tolist()
    d = run_json(capsys, ["outage", "--uav", "70,80,60", "--random", "4", "--topology-seed", "3", "--samples", "1000"])
    assert d["sbs"] == thzcore.random_topology(thzcore.Scenario(), 4, 3).tolist() and d["seed"] == 0


# -- bad input -------------------------------------------------------------------------------

BAD = [
    (["outage", "--uav", "70,80", *SBS_ARGS], "--uav"),
    (["outage", "--uav", "70,80,abc", *SBS_ARGS], "--uav"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--gamma-th-db", "x3"], "--gamma-th-db"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--no-such-field", "1"], "unrecognized"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--sigma-theta-deg", "90"], "sigma_theta_deg"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--m-u", "2"], "m_s_min = 3 is out of range"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--samples", "0"], "samples"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--nlos-loss-db", "sometimes"], "--nlos-loss-db"),
    (["outage", "--uav", "70,80,0", *SBS_ARGS], "altitude"),
    (["outage", "--uav", "70,80,60"], "--sbs"),
    (["outage", "--uav", "70,80,60", "--random", "3", *SBS_ARGS], "exactly one"),
    (["outage", "--uav", "70,80,60", "--random", "99"], "out of range"),
    (["outage", "--uav", "70,80,60", "--sbs-file", "/nonexistent/sbs.csv"], "No such file"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--scenario", "/nonexistent/s.toml"], "No such file"),
    (["outage", "--uav", "70,80,60", *SBS_ARGS, "--method", "magic"], "--method"),
    (["map", *SBS_ARGS, "--z", "500"], "h_min, h_max"),
    (["map", *SBS_ARGS], "--best-z"),
    (["optimum", *SBS_ARGS, "--start", "0,0,5"], "start"),
    (["frobnicate"], "invalid choice"),
    ([], "required"),
]


@pytest.mark.parametrize("argv, needle", BAD, ids=[" ".join(a[:1] + a[-2:]) for a, _ in BAD])
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    code, out, err = run(capsys, argv)
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("thz: error: ")
    assert needle in lines[0]


def test_bad_files_exit_2_with_one_line(tmp_path, capsys):
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("x,y\n1,2\n3,oops\n")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("gamma_th_db = [unclosed\n")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("gamma_th_db = 3\nwarp_factor = 9\n")
    for argv, needle in [
        (["--sbs-file", str(bad_csv)], "bad.csv:3"),
        ([*SBS_ARGS, "--scenario", str(bad_toml)], "bad.toml: "),
        ([*SBS_ARGS, "--scenario", str(unknown)], "warp_factor"),
    ]:
        code, out, err = run(capsys, ["outage", "--uav", "70,80,60", *argv])
        assert code == 2 and out == ""
        assert len(err.splitlines()) == 1 and err.startswith("thz: error: ") and needle in err


def test_python_m_thzcore_reports_bad_input_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "thzcore", "outage", "--uav", "1,2,3", "--sbs", "1,nan"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.startswith("thz: error: ")


# -- thz optimum and thz map -----------------------------------------------------------------


def test_optimum_json_equals_the_python_api(capsys):
    d = run_json(
        capsys,
        [
            "optimum",
            *SBS_ARGS,
            "--seed",
            "4",
            "--grid-xy",
            "5",
            "--grid-z",
            "3",
            "--samples",
            "512",
            "--final-samples",
            "4096",
            "--refine-starts",
            "2",
            "--start",
            "10,10,40",
        ],
    )
    r = optimum(
        thzcore.Scenario(),
        np.array(SBS),
        start=(10, 10, 40),
        seed=4,
        grid_xy=5,
        grid_z=3,
        search_samples=512,
        final_samples=4096,
        refine_starts=2,
    )
    ref = r.to_dict()
    for key in (
        "point",
        "per_link",
        "stderr",
        "max",
        "p_los",
        "samples",
        "seed",
        "search_value",
        "baselines",
        "flight",
        "grid",
        "start",
    ):
        assert d[key] == ref[key], key
    assert d["scenario"] == thzcore.Scenario().to_dict() and d["sbs"] == SBS


def test_optimum_table_reports_point_baselines_and_flight(capsys):
    code, out, _ = run(
        capsys,
        [
            "optimum",
            *SBS_ARGS,
            "--grid-xy",
            "4",
            "--grid-z",
            "2",
            "--samples",
            "256",
            "--final-samples",
            "2048",
            "--refine-starts",
            "1",
        ],
    )
    assert code == 0
    for needle in (
        "optimum hover point",
        "centroid_best_z",
        "centroid_z60",
        "minimum-time flight",
        "area centre at h_min (default)",
        "wall time",
    ):
        assert needle in out


def test_map_writes_png_npz_csv_and_reports_the_npz_minimum(tmp_path, capsys):
    d = run_json(
        capsys,
        [
            "map",
            *SBS_ARGS,
            "--best-z",
            "--nx",
            "6",
            "--nz",
            "3",
            "--samples",
            "512",
            "--out-dir",
            str(tmp_path / "out"),
            "--altitude-profile",
            "75,75",
            "--profile-nz",
            "5",
            "--no-progress",
        ],
    )
    png = tmp_path / "out" / "map.png"
    assert d["files"]["png"] == str(png) and png.stat().st_size > 5000
    assert png.read_bytes()[:4] == b"\x89PNG"
    with np.load(d["files"]["npz"]) as z:  # closed here, not whenever the GC runs
        iy, ix = np.unravel_index(np.argmin(z["max"]), z["max"].shape)
        cell = d["optimum_cell"]
        assert (cell["ix"], cell["iy"]) == (ix, iy)
        assert cell["point"] == [z["xs"][ix], z["ys"][iy], z["best_z"][iy, ix]]
        assert cell["max"] == z["max"].min()
    assert (tmp_path / "out" / "map.csv").stat().st_size > 0
    assert (tmp_path / "out" / "map_profile.png").stat().st_size > 5000
    assert d["profile"]["best"]["max"] == min(d["profile"]["max"])


def test_help_exits_0_and_top_level_import_stays_free_of_plotting(capsys):
    assert main(["optimum", "--help"]) == 0
    assert "--gamma-th-db" in capsys.readouterr().out
    code = (
        "import sys, thzcore; bad = [m for m in ('matplotlib', 'tqdm', 'gymnasium', 'torch') if m in sys.modules]; "
        "sys.exit(1 if bad else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


@pytest.mark.parametrize("method", __import__("thzcore.outage", fromlist=["METHODS"]).METHODS)
def test_every_core_method_passes_through_to_thzcore_outage(capsys, method):
    samples = ["--samples", "4000"] if method == "mc" else []  # the quadrature draws nothing (refused)
    d = run_json(capsys, ["outage", "--uav", "70,80,60", *SBS_ARGS, *samples, "--method", method])
    ref = thzcore.outage(thzcore.Scenario(), [70, 80, 60], SBS, 4000 if method == "mc" else 100_000, 0, method=method)
    assert d["method"] == method
    assert d["per_link"] == ref.per_link.tolist() and d["stderr"] == ref.stderr.tolist()


def test_every_scenario_field_is_an_option(capsys):
    """All fields at once, each given its default spelled out: the scenario is the default one."""
    argv = []
    for f in thzcore.Scenario.fields():
        value = "blocked" if f.default is None else repr(f.default)
        argv += ["--" + f.name.replace("_", "-"), value]
    d = run_json(capsys, ["outage", "--uav", "70,80,60", *SBS_ARGS, "--samples", "500", *argv])
    assert d["scenario"] == thzcore.Scenario().to_dict()


# -- the parser itself ---------------------------------------------------------------------


def _subparsers():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


def test_every_integer_option_parses_integers_the_same_way():
    """An option that reads "7" as the int 7 also takes "7.0" and "1e3" and refuses "7.5"."""
    checked = set()
    for name, sub in _subparsers().items():
        for action in sub._actions:
            if action.type is None or not action.option_strings:
                continue
            try:
                value = action.type("7")
            except (argparse.ArgumentTypeError, ValueError, TypeError):
                continue
            if not (isinstance(value, int) and value == 7):
                continue
            flag = action.option_strings[0]
            assert action.type("7.0") == 7 and action.type("1e3") == 1000, (name, flag)
            with pytest.raises(argparse.ArgumentTypeError, match="not an integer"):
                action.type("7.5")
            checked.add(flag)
    assert {"--samples", "--episodes", "--seed", "--m-u", "--nx", "--batch-size", "--changes"} <= checked


@pytest.mark.parametrize("command", ["outage", "train"])
def test_samples_and_episodes_take_integer_valued_numbers(capsys, command):
    base = [command, *SBS_ARGS] + (["--uav", "70,80,60"] if command == "outage" else [])
    args = build_parser().parse_args(base + ["--samples", "2.0"])
    assert args.samples == 2 and isinstance(args.samples, int)
    code, _, err = run(capsys, base + ["--samples", "2.5"])
    assert code == 2 and "argument --samples: '2.5' is not an integer" in err
    if command == "train":
        assert build_parser().parse_args(base + ["--episodes", "2.0"]).td3_episodes == 2
        code, _, err = run(capsys, base + ["--episodes", "2.5"])
        assert code == 2 and "argument --episodes: '2.5' is not an integer" in err


def test_explicit_options_beat_the_config_file(tmp_path):
    from thzcore.cli.training import config_from_args

    cfg = tmp_path / "td3.toml"
    cfg.write_text('[td3]\ngeometry = "paper"\nepisodes = 7\noutage_samples = 99\n')
    parse = build_parser().parse_args
    from_file = config_from_args(parse(["train", "--config", str(cfg)]))
    assert (from_file.geometry, from_file.episodes, from_file.outage_samples) == ("paper", 7, 99)
    given = config_from_args(
        parse(["train", "--config", str(cfg), "--geometry", "exact3d", "--episodes", "3", "--samples", "5"])
    )
    assert (given.geometry, given.episodes, given.outage_samples) == ("exact3d", 3, 5)


def test_building_the_parser_imports_no_learning_or_plotting_stack():
    code = (
        "import sys; from thzcore.cli import build_parser; build_parser(); "
        "bad = [m for m in ('matplotlib', 'gymnasium', 'torch', 'stable_baselines3') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_library_modules_never_import_the_command_line():
    """The CLI imports the library, never the other way round (no import cycle)."""
    import ast
    from pathlib import Path

    package = Path(thzcore.__file__).parent
    offenders = []
    for path in package.rglob("*.py"):
        rel = path.relative_to(package)
        if rel.parts[0] in ("cli", "__main__.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                ours = node.level > 0 or (node.module or "").split(".")[0] == "thzcore"
                parts = (node.module or "").split(".") + [a.name for a in node.names]
                if ours and "cli" in parts:
                    offenders.append(str(rel))
            elif isinstance(node, ast.Import):
                offenders += [str(rel) for a in node.names if a.name.split(".")[:2] == ["thzcore", "cli"]]
    assert offenders == []


@pytest.mark.parametrize(
    "hidden, argv, extra",
    [
        ("matplotlib", ["map", "--sbs", "30,40", "--z", "60", "--nx", "3", "--samples", "64"], "plot"),
        ("stable_baselines3", ["train", "--random", "3", "--episodes", "1"], "train"),
        ("matplotlib", ["fly", "--changes", "1"], "train"),
    ],
    ids=["map-without-matplotlib", "train-without-sb3", "fly-without-matplotlib"],
)
def test_a_missing_extra_is_one_line_naming_it(tmp_path, hidden, argv, extra):
    """With the module made unimportable, the command stops before any work with the extra's name."""
    code = (
        f"import sys; sys.modules[{hidden!r}] = None; from thzcore.cli import main; "
        f"sys.exit(main({argv + ['--out-dir' if argv[0] == 'map' else '--out', str(tmp_path / 'o')]!r}))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert (
        proc.stderr == f"thz: error: {hidden} is not installed; it comes with the '{extra}' extra: "
        f"pip install 'thzcore[{extra}]'\n"
    )
    assert not (tmp_path / "o").exists()
