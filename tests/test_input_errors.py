"""Bad input is one clear error and nothing given is silently ignored (issue 13):
huge integers, unknown devices, missing extras, options that a command would ignore,
messages that name the field or the file, negative values, files with a byte-order
mark, picklable scenarios and envs, unreachable links."""

import copy
import json
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import thzcore
from thzcore.cli import main

SBS = [[30.0, 40.0], [120.0, 50.0], [80.0, 130.0]]
SBS_ARGS = [a for x, y in SBS for a in ("--sbs", f"{x:g},{y:g}")]


def run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(capsys, argv) -> str:
    code, _, err = run(capsys, argv)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("thz: error: "), err
    return err


# -- huge integers are out of range, not OverflowError ---------------------------------------


@pytest.mark.parametrize(
    "option, field", [("--n-uav", "n_uav"), ("--m-u", "m_u"), ("--m-s-min", "m_s_min"), ("--m-d-max", "m_d_max")]
)
def test_huge_integers_for_scenario_options_exit_2_naming_the_field(capsys, option, field):
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, option, "100000000000000000000000"])
    assert f"{field} = 100000000000000000000000 is out of range" in err


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: thzcore.g0(2**70), r"n = 1180591620717411303424 is out of range: allowed an integer in \[1, 512\]"),
        (lambda: thzcore.g0(-(2**70)), "n = -1180591620717411303424 is out of range"),
        (lambda: thzcore.Scenario(n_uav=1e300), r"n_uav = 1e\+300 is out of range"),
        (lambda: thzcore.Scenario(n_uav=[2**80] * 6), "n_uav = 1208925819614629174706176 is out of range"),
        (lambda: thzcore.Scenario(m_u=2**70), r"m_u = 1180591620717411303424 is out of range: allowed .*\[1, 64\]"),
        (lambda: thzcore.Scenario(m_s_min=2**70), "m_s_min = 1180591620717411303424 is out of range"),
        (lambda: thzcore.Scenario(fc_hz=10**400), "fc_hz = inf is out of range"),
        (lambda: thzcore.Scenario(pt_w=[10**400] * 6), "pt_w = inf is out of range"),
        (lambda: thzcore.outage(thzcore.Scenario(), [75, 75, 80], SBS, samples=2**70), "samples = .* is out of range"),
        (lambda: thzcore.outage(thzcore.Scenario(), [75, 75, 80], SBS, seed=2**70), "seed = .* is out of range"),
        (
            lambda: thzcore._core.outage(thzcore.Scenario().core, np.array([75.0, 75, 80]), np.array(SBS), 2**70, 0),
            "samples = 1180591620717411303424 is out of range",
        ),
        (
            lambda: thzcore._core.outage(
                thzcore.Scenario().core, np.array([75.0, 75, 80]), np.array(SBS), 10, 0, "exact3d", [2**70, 1, 2]
            ),
            "antennas = 1180591620717411303424 is out of range",
        ),
        (
            lambda: thzcore._core.outage_quadrature(
                thzcore.Scenario().core, np.array([75.0, 75, 80]), np.array(SBS), max_levels=2**70
            ),
            "max_levels = 1180591620717411303424 is out of range",
        ),
        (
            lambda: thzcore.allocate(thzcore.Scenario(), [75.0, 75, 80], SBS, sizes=[16, 2**70]),
            "sizes = 1180591620717411303424 is out of range",
        ),
        (
            lambda: thzcore.allocate(thzcore.Scenario(), [75.0, 75, 80], SBS, max_evaluations=2**70),
            "max_evaluations = 1180591620717411303424 is out of range",
        ),
    ],
    ids=[
        "g0", "g0-neg", "n_uav-float", "n_uav-list", "m_u", "m_s_min", "fc_hz", "pt_w", "samples", "seed",
        "core-samples", "core-antennas", "core-max_levels", "allocate-sizes", "allocate-max_evaluations",
    ],
)  # fmt: skip
def test_huge_numbers_are_value_errors_not_overflow_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# -- devices ------------------------------------------------------------------------


def test_an_unknown_torch_device_is_a_config_error(capsys):
    from thzcore.train import TD3Config

    with pytest.raises(ValueError, match="device = 'foo' is out of range"):
        TD3Config(device="foo")
    err = one_error_line(capsys, ["train", "--device", "foo", "--episodes", "1", "--no-oracle"])
    assert "device = 'foo'" in err


def test_a_cuda_device_that_is_not_there_is_refused_before_training():
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    from thzcore.envs import UavThzPaperEnv
    from thzcore.train import TD3Config
    from thzcore.train.algorithm1 import make_td3

    with pytest.raises(ValueError, match="device = 'cuda:1' is out of range: torch sees 0 CUDA device"):
        make_td3(UavThzPaperEnv(outage_method="mc", outage_samples=8), TD3Config(device="cuda:1"), seed=0)


# -- options a command would ignore are refused ------------------------------------------------


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--gamma-th-db", "3"], "--gamma-th-db"),
        (["--scenario", "s.toml"], "--scenario"),
        (["--sbs", "10,20"], "--sbs"),
        (["--random", "3"], "--random"),
        (["--topology-seed", "4"], "--topology-seed"),
        (["--start", "70,70,70"], "--start"),
        (["--seed", "4"], "--seed"),
    ],
)
def test_resume_refuses_options_that_would_define_another_run(capsys, tmp_path, extra, named):
    err = one_error_line(capsys, ["train", "--resume", "--out", str(tmp_path), *extra])
    assert "--resume continues the run" in err and f"drop {named}" in err


def test_topology_seed_with_explicit_sbs_is_refused(capsys, tmp_path):
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--topology-seed", "3"])
    assert "--topology-seed sets the seed of --random" in err
    csv = tmp_path / "s.csv"
    csv.write_text("x,y\n10,20\n")
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", "--sbs-file", str(csv), "--topology-seed", "3"])
    assert "--topology-seed" in err


@pytest.mark.parametrize(
    "argv, option",
    [
        (["outage", "--uav", "75,75,80", *SBS_ARGS, "--method", "quadrature", "--samples", "100"], "--samples"),
        (["map", "--z", "60", *SBS_ARGS, "--method", "quadrature", "--samples", "100"], "--samples"),
        (["optimum", *SBS_ARGS, "--method", "quadrature", "--samples", "100"], "--samples"),
        (["optimum", *SBS_ARGS, "--method", "quadrature", "--final-samples", "100"], "--final-samples"),
        (["train", "--episodes", "1", "--samples", "100"], "--samples"),  # the reward's default is quadrature
        (["fly", "--changes", "1", "--method", "quadrature", "--samples", "100"], "--samples"),
    ],
    ids=["outage", "map", "optimum", "optimum-final", "train-default", "fly"],
)
def test_monte_carlo_samples_with_the_quadrature_are_refused(capsys, argv, option):
    err = one_error_line(capsys, argv)
    assert f"{option} sets Monte Carlo draws" in err


def test_samples_with_monte_carlo_are_taken(capsys):
    code, out, err = run(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--samples", "300", "--json"])
    assert code == 0, err
    assert json.loads(out)["samples"] == 300


def test_topology_options_for_commands_that_draw_their_own_are_refused(capsys):
    err = one_error_line(capsys, ["fly", *SBS_ARGS, "--changes", "1"])
    assert "thz fly draws its topologies from --seed" in err
    err = one_error_line(capsys, ["train", "--variant", "full", "--start", "70,70,70"])
    assert "--variant full" in err and "--start" in err


def test_a_scenario_table_in_the_config_file_is_refused_naming_the_file(capsys, tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[scenario]\ngamma_th_db = 3.0\n")
    err = one_error_line(capsys, ["train", "--config", str(cfg), "--episodes", "1"])
    assert f"{cfg}: a [scenario] table belongs in a --scenario file" in err
    cfg.write_text("learning_rat = 0.1\n")
    err = one_error_line(capsys, ["train", "--config", str(cfg), "--episodes", "1"])
    assert f"{cfg}: unknown TD3Config field(s): learning_rat" in err


def test_an_empty_scenario_file_name_is_refused(capsys):
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--scenario", ""])
    assert "--scenario: empty file name" in err


@pytest.mark.parametrize("existing", ["outage_time.png", "flight.csv", "state.json"])
def test_fly_refuses_to_write_into_an_existing_flight_or_run(capsys, tmp_path, existing):
    (tmp_path / existing).write_text("kept")
    err = one_error_line(capsys, ["fly", "--changes", "1", "--no-oracle", "--out", str(tmp_path)])
    assert existing in err and "--overwrite" in err
    assert (tmp_path / existing).read_text() == "kept"


# -- the calculator's rule for a UAV outside the flight box ------------------------------------


def test_outage_outside_the_flight_box_is_computed_with_a_warning(capsys):
    code, out, err = run(capsys, ["outage", "--uav", "75,75,300", *SBS_ARGS, "--samples", "2000", "--json"])
    assert code == 0
    assert err.startswith("thz: warning: the UAV at (75.00, 75.00, 300.00) m is outside the flight box")
    d = json.loads(out)
    assert d["uav_in_flight_box"] is False
    ref = thzcore.outage(thzcore.Scenario(), [75, 75, 300], SBS, samples=2000, seed=0)
    assert d["per_link"] == ref.per_link.tolist()
    code, out, err = run(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--samples", "200", "--json"])
    assert err == "" and json.loads(out)["uav_in_flight_box"] is True


# -- messages name the field or the file -------------------------------------------------------


def test_a_toml_value_of_the_wrong_type_names_the_file_and_field(capsys, tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('gamma_th_db = "three"\n')
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--scenario", str(toml)])
    assert f"{toml}: gamma_th_db must be a real number" in err
    with pytest.raises(TypeError, match=f"{toml}: gamma_th_db"):
        thzcore.Scenario.from_toml(toml)


def test_invalid_utf8_in_a_csv_names_the_file_and_line(capsys, tmp_path):
    csv = tmp_path / "s.csv"
    csv.write_bytes(b"x,y\n10,20\n\xff\xfe,40\n")
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", "--sbs-file", str(csv)])
    assert f"{csv}:3: not UTF-8 text" in err


def test_a_negative_seed_with_random_names_the_seed(capsys):
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", "--random", "3", "--seed", "-1"])
    assert "seed = -1 is out of range" in err
    with pytest.raises(ValueError, match="seed = -1 is out of range"):
        thzcore.random_topology(thzcore.Scenario(), 3, seed=-1)


def test_fly_with_a_paper_variant_policy_names_the_variant(capsys, tmp_path):
    pytest.importorskip("stable_baselines3")
    from thzcore.train import PaperTrainer, TD3Config

    sc = thzcore.Scenario()
    cfg = TD3Config(episodes=1, episode_steps=3, learning_starts=3, batch_size=2, buffer_size=8,
                    outage_samples=64, outage_method="mc")  # fmt: skip
    tr = PaperTrainer(sc, cfg, seed=0, run_dir=tmp_path / "paper", progress=False)
    tr.set_topology(np.array(SBS), np.array([75.0, 75.0, 80.0]))
    tr.train()
    err = one_error_line(
        capsys,
        ["fly", "--policy", str(tmp_path / "paper"), "--changes", "1", "--no-oracle", "--out", str(tmp_path / "f")],
    )
    assert "holds a 'paper' run; a pilot comes from a `thz train --variant full` run" in err


# -- negative values need no "=" -----------------------------------------------------------------


def test_negative_values_are_taken_without_an_equals_sign(capsys):
    code, out, err = run(capsys, ["outage", "--uav", "-1,75,80", *SBS_ARGS, "--samples", "200", "--json"])
    assert code == 0 and json.loads(out)["uav"] == [-1.0, 75.0, 80.0]
    code, out, _ = run(capsys, ["outage", "--uav", "75,75,80", "--sbs", "-10,20", "--samples", "200", "--json"])
    assert code == 0 and json.loads(out)["sbs"] == [[-10.0, 20.0]]
    err = one_error_line(capsys, ["outage", "--uav", "75,75,80", *SBS_ARGS, "--gamma-th-db", "-60"])
    assert "gamma_th_db = -60" in err  # the value reached the check, not "expected one argument"
    err = one_error_line(capsys, ["map", *SBS_ARGS, "--z", "-5"])
    assert "z = -5" in err


# -- byte-order marks --------------------------------------------------------------------------------


def test_csv_and_toml_files_with_a_utf8_bom_are_read(capsys, tmp_path):
    plain, bom = tmp_path / "plain.csv", tmp_path / "bom.csv"
    plain.write_text("x,y\n10,20\n100,40\n")
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    toml = tmp_path / "s.toml"
    toml.write_bytes(b"\xef\xbb\xbfgamma_th_db = 3.0\n")
    base = ["outage", "--uav", "75,75,80", "--samples", "500", "--json"]
    a = json.loads(run(capsys, [*base, "--sbs-file", str(plain)])[1])
    b = json.loads(run(capsys, [*base, "--sbs-file", str(bom), "--scenario", str(toml)])[1])
    assert a["sbs"] == b["sbs"] == [[10.0, 20.0], [100.0, 40.0]]
    assert b["scenario"]["gamma_th_db"] == 3.0
    from thzcore.train import TD3Config

    cfg = tmp_path / "cfg.toml"
    cfg.write_bytes(b"\xef\xbb\xbf[td3]\nlearning_rate = 0.001\n")
    assert TD3Config.from_toml(cfg).learning_rate == 0.001


# -- pickling and copying --------------------------------------------------------------------------


def test_scenario_pickles_and_deep_copies_through_its_fields():
    sc = thzcore.Scenario(n_uav=[20, 22, 24, 20, 20, 20], gamma_th_db=3.0, nlos_loss_db=10.0)
    for other in (pickle.loads(pickle.dumps(sc)), copy.deepcopy(sc), copy.copy(sc)):
        assert other == sc and other.to_dict() == sc.to_dict()
        assert other.core is not None and other.noise_power_w == sc.noise_power_w
    r1 = thzcore.outage(sc, [75, 75, 80], SBS, samples=3000, seed=1)
    r2 = thzcore.outage(pickle.loads(pickle.dumps(sc)), [75, 75, 80], SBS, samples=3000, seed=1)
    assert r1.per_link.tolist() == r2.per_link.tolist()


@pytest.mark.parametrize("variant", ["full", "paper"])
def test_envs_deep_copy_and_pickle_and_then_step_alike(variant):
    pytest.importorskip("gymnasium")
    from thzcore.envs import UavThzEnv, UavThzPaperEnv

    env = (UavThzEnv if variant == "full" else UavThzPaperEnv)()
    env.reset(seed=3)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    action = np.array([0.3, -0.2, 0.5], dtype=np.float32)
    obs, reward, *_ = env.step(action)
    for c in copies:
        o, r, *_ = c.step(action)
        assert np.array_equal(o, obs) and r == reward


def test_an_env_runs_in_a_spawned_process_with_the_parents_numbers(tmp_path):
    pytest.importorskip("gymnasium")
    script = tmp_path / "spawn_env.py"
    script.write_text(
        textwrap.dedent(
            """
            import json, multiprocessing as mp
            import numpy as np
            from thzcore.envs import UavThzEnv

            def roll(env):
                return [float(env.step(np.array([0.5, 0.1, -0.2], np.float32))[1]) for _ in range(3)]

            if __name__ == "__main__":
                env = UavThzEnv()
                env.reset(seed=9)
                with mp.get_context("spawn").Pool(1) as pool:
                    child = pool.apply(roll, (env,))  # the env is pickled into the child
                print(json.dumps([child, roll(env)]))
            """
        )
    )
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    child, parent = json.loads(res.stdout.strip().splitlines()[-1])
    assert child == parent


# -- an unreachable link -----------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["mc", "quadrature"])
def test_an_unreachable_link_is_outage_one_not_an_error(method):
    # absorption near its allowed maximum: the path gain of ~100 m links underflows to 0
    sc = thzcore.Scenario(k_abs=9.9)
    kw = {"samples": 2000} if method == "mc" else {}
    res = thzcore.outage(sc, [75, 75, 80], SBS, method=method, **kw)
    assert res.per_link.tolist() == [1.0, 1.0, 1.0] and res.outage_given_los.tolist() == [1.0, 1.0, 1.0]
    assert not res.qos
    lb = thzcore.link_budget(sc, [75, 75, 80], SBS)
    assert lb.path_gain.tolist() == [0.0] * 3 and lb.snr.tolist() == [0.0] * 3
    assert thzcore.sinr(sc, [75, 75, 80], SBS, [0.0, 0.01], [0.0, 0.0]).tolist() == [[0.0] * 3] * 2
    # a reachable link beside an unreachable one keeps an outage of its own
    sc_mid = thzcore.Scenario(k_abs=0.1)
    near_far = [[75.0, 75.0], [8000.0, 75.0]]  # 30 m below the UAV; ~7.9 km away, where exp(-K L) is 0
    both = thzcore.outage(sc_mid, [75, 75, 30], near_far, method=method, **kw)
    assert both.per_link[1] == 1.0 and both.per_link[0] < 0.5
