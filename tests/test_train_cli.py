"""``thz train`` and ``thz fly`` end to end with tiny budgets."""

import csv
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from thzcore.cli import main

TINY = [
    "--episode-steps",
    "3",
    "--learning-starts",
    "4",
    "--batch-size",
    "4",
    "--buffer-size",
    "16",
    "--method",
    "mc",
    "--samples",
    "128",
]


def run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_train_writes_results_and_resume_extends_the_budget(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = run(
        capsys,
        [
            "train",
            "--random",
            "3",
            "--seed",
            "1",
            "--episodes",
            "2",
            *TINY,
            "--no-oracle",
            "--no-progress",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["episodes"] == 2
    result = json.loads((out / "result.json").read_text())
    assert len(result["episode_rewards"]) == 2 and result["cfg"]["episode_steps"] == 3
    code, stdout, err = run(
        capsys, ["train", "--resume", "--episodes", "4", "--no-oracle", "--no-progress", "--out", str(out), "--json"]
    )
    assert code == 0, err
    state = json.loads((out / "state.json").read_text())
    assert state["num_timesteps"] == 4 * 3 and len(state["episodes"]) == 4


@pytest.mark.slow
def test_train_with_oracle_reports_the_comparison(tmp_path, capsys):
    code, stdout, err = run(
        capsys,
        [
            "train",
            "--sbs",
            "40,40",
            "--sbs",
            "110,90",
            "--episodes",
            "1",
            *TINY,
            "--no-progress",
            "--out",
            str(tmp_path),
            "--json",
        ],
    )
    assert code == 0, err
    s = json.loads(stdout)
    assert s["hover_over_oracle"] == pytest.approx(s["hover_outage"] / s["oracle_outage"], rel=1e-3)
    assert s["oracle_outage"] <= s["centroid_z60_outage"] + 1e-3


def test_fly_records_every_topology_change(tmp_path, capsys):
    code, stdout, err = run(
        capsys,
        [
            "fly",
            "--changes",
            "2",
            "--seed",
            "3",
            "--episodes",
            "1",
            *TINY,
            "--no-oracle",
            "--no-progress",
            "--out",
            str(tmp_path),
            "--json",
        ],
    )
    assert code == 0, err
    summary = json.loads(stdout)
    segs = summary["segments"]
    assert [s["topology"] for s in segs] == [0, 1]
    assert segs[0]["t_end_s"] == pytest.approx(segs[1]["t_start_s"])
    assert 20.0 <= segs[0]["t_end_s"] - segs[0]["t_start_s"] <= 35.0  # T ~ U[t_min, t_max]
    with open(tmp_path / "flight.csv") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    topo = np.array([int(r["topology"]) for r in rows])
    assert np.all(t[topo == 1] >= segs[1]["t_start_s"]) and np.all(t[topo == 0] < segs[0]["t_end_s"])
    # per-link outage by antenna slot: as many filled slots as SBSs, and the max is their max
    for r in rows:
        links = [float(r[f"outage_antenna{j}"]) for j in range(6) if r[f"outage_antenna{j}"] != ""]
        assert len(links) == segs[int(r["topology"])]["n_sbs"]
        assert float(r["max_outage"]) == pytest.approx(max(links))
    assert (tmp_path / "outage_time.png").stat().st_size > 0


@pytest.mark.parametrize(
    "argv, match",
    [
        (["train", "--learning-rate", "-1"], "learning_rate"),
        (["train", "--batch-size", "two"], "batch-size"),
        (["train", "--resume", "--out", "/nonexistent/run"], "resume"),
        (["fly", "--changes", "0"], "changes"),
    ],
)
def test_bad_training_input_exits_2_with_one_line(capsys, argv, match):
    code, _, err = run(capsys, argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("thz: error:") and match in err


def test_full_variant_trains_resumes_and_flies(tmp_path, capsys):
    run_dir = tmp_path / "full"
    base = [
        "--n-envs",
        "2",
        "--learning-starts",
        "4",
        "--batch-size",
        "4",
        "--buffer-size",
        "16",
        "--method",
        "mc",
        "--samples",
        "64",
        "--demonstrations",
        "0",
        "--hover-value-topologies",
        "0",
        "--no-progress",
        "--out",
        str(run_dir),
        "--json",
    ]
    code, stdout, err = run(capsys, ["train", "--variant", "full", "--total-timesteps", "12", *base])
    assert code == 0, err
    assert json.loads(stdout)["timesteps"] == 12
    code, stdout, err = run(capsys, ["train", "--variant", "full", "--resume", "--total-timesteps", "20", *base])
    assert code == 0, err
    assert json.loads(stdout)["timesteps"] == 20
    code, stdout, err = run(
        capsys,
        [
            "fly",
            "--policy",
            str(run_dir),
            "--changes",
            "1",
            "--method",
            "mc",
            "--samples",
            "64",
            "--no-oracle",
            "--out",
            str(tmp_path / "fly"),
            "--json",
        ],
    )
    assert code == 0, err
    segs = json.loads(stdout)["segments"]
    assert len(segs) == 1 and 20.0 <= segs[0]["t_end_s"] <= 36.0


def test_full_resume_with_a_budget_below_the_steps_done_is_refused_and_changes_nothing(tmp_path, capsys):
    run_dir = tmp_path / "full"
    base = ["--n-envs", "2", "--learning-starts", "4", "--batch-size", "4", "--buffer-size", "16",
            "--method", "mc", "--samples", "64", "--demonstrations", "0", "--hover-value-topologies", "0",
            "--no-progress", "--out",
            str(run_dir)]  # fmt: skip
    code, _, err = run(capsys, ["train", "--variant", "full", "--total-timesteps", "12", *base])
    assert code == 0, err
    saved = {p.name: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    code, _, err = run(capsys, ["train", "--variant", "full", "--resume", "--total-timesteps", "8", *base])
    assert code == 2 and err.count("\n") == 1 and err.startswith("thz: error: total_timesteps = 8"), err
    assert "at least 12" in err
    assert {p.name: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == saved


@pytest.mark.slow
def test_train_refuses_to_overwrite_a_run_unless_asked(tmp_path, capsys):
    argv = [
        "train",
        "--random",
        "3",
        "--episodes",
        "1",
        *TINY,
        "--no-oracle",
        "--no-progress",
        "--out",
        str(tmp_path),
        "--json",
    ]
    assert run(capsys, argv)[0] == 0
    code, _, err = run(capsys, argv)
    assert code == 2 and "--resume" in err and "--overwrite" in err
    code, stdout, err = run(capsys, [*argv, "--overwrite"])
    assert code == 0, err
    lines = (tmp_path / "episodes.csv").read_text().strip().splitlines()
    assert len(lines) == 2  # header + the new run's one episode, nothing of the old run


@pytest.mark.parametrize("command", ["train", "fly"])
def test_the_full_variant_budget_is_refused_where_algorithm_1_would_ignore_it(tmp_path, capsys, command):
    code, _, err = run(capsys, [command, "--total-timesteps", "5", "--out", str(tmp_path / "x"), "--no-progress"])
    assert code == 2 and err.count("\n") == 1 and err.startswith("thz: error: --total-timesteps"), err
    assert not (tmp_path / "x").exists()
