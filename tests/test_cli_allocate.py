"""``thz outage --allocate`` and ``thz optimum --allocate``: outputs equal the Python API, bad input exits 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

import thzcore
from thzcore.cli import main

SBS = [[70.0, 75.0], [82.0, 75.0]]
SBS_ARGS = [a for x, y in SBS for a in ("--sbs", f"{x:g},{y:g}")]
TWO = ["--m-u", "2", "--m-s-min", "1", "--m-d-max", "0"]


def run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_outage_allocate_json_equals_the_python_api(capsys):
    argv = ["outage", "--uav", "75,75,60", *SBS_ARGS, *TWO, "--allocate", "power,size", "--sizes", "10-16", "--json"]
    code, out, err = run(capsys, argv)
    assert code == 0, err
    d = json.loads(out)["allocation"]
    sc = thzcore.Scenario(m_u=2, m_s_min=1, m_d_max=0)
    a = thzcore.allocate(sc, [75, 75, 60], SBS, sizes=range(10, 17))
    assert d["n_uav"] == a.n_uav.tolist()
    assert d["pt_w"] == a.pt_w.tolist()
    assert d["max_after"] == a.max and d["sizes"] == list(range(10, 17))


def test_outage_allocate_table(capsys):
    code, out, err = run(capsys, ["outage", "--uav", "75,75,60", *SBS_ARGS, *TWO, "--allocate", "size"])
    assert code == 0, err
    assert "allocation (size)" in out and "max outage 7.48" in out and "N_u" in out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--allocate", "speed"], "--allocate"),
        (["--allocate", "size", "--sizes", "0-9"], "sizes"),
        (["--allocate", "size", "--sizes", "12-10"], "--sizes"),
        (["--allocate", "power", "--total-power-w", "0"], "total_power_w"),
    ],
)
def test_bad_allocation_options_exit_2_with_one_line(capsys, extra, message):
    code, out, err = run(capsys, ["outage", "--uav", "75,75,60", *SBS_ARGS, *TWO, *extra])
    assert code == 2
    assert err.startswith("thz: error: ") and message in err and err.count("\n") == 1


@pytest.mark.slow
def test_optimum_allocate_reports_the_joint_improvement(capsys):
    argv = [
        "optimum",
        *SBS_ARGS,
        *TWO,
        "--method",
        "quadrature",
        "--grid-xy",
        "4",
        "--grid-z",
        "3",
        "--joint-grid-xy",
        "3",
        "--joint-grid-z",
        "2",
        "--allocate",
        "size",
        "--sizes",
        "10-16",
        "--json",
    ]
    code, out, err = run(capsys, argv)
    assert code == 0, err
    j = json.loads(out)["joint"]
    # the joint optimum is never worse than the allocation at the position-only optimum
    assert j["max"] <= j["max_allocated_at_position_only"] * (1 + 1e-9)
    assert j["improvement"] >= j["improvement_at_position_only"] - 1e-9
    assert j["position_only"]["point"] == json.loads(out)["point"]
    # and the reported max is the quadrature at the reported allocation and point
    sc = thzcore.Scenario(m_u=2, m_s_min=1, m_d_max=0, n_uav=j["allocation"]["n_uav"])
    again = thzcore.outage(sc, np.array(j["point"]), SBS, method="quadrature").max
    assert again == pytest.approx(j["max"], rel=1e-12)


@pytest.mark.parametrize(
    "command, extra, message",
    [
        (["outage", "--uav", "75,75,60"], ["--sizes", "10-16"], "--sizes sets the array sizes"),
        (["outage", "--uav", "75,75,60"], ["--total-power-w", "0.01"], "--total-power-w budgets the allocated"),
        (["outage", "--uav", "75,75,60"], ["--allocate", "power", "--sizes", "10-16"], "it needs --allocate size"),
        (["outage", "--uav", "75,75,60"], ["--allocate", "size", "--total-power-w", "1"], "needs --allocate power"),
        (["optimum"], ["--sizes", "10-16"], "--sizes sets the array sizes"),
        (["optimum"], ["--total-power-w", "0.01"], "--total-power-w budgets the allocated"),
        (["optimum"], ["--joint-grid-z", "3"], "--joint-grid-z sets the grid of the --allocate search"),
        (["optimum"], ["--allocate", "power", "--sizes", "8,9"], "it needs --allocate size"),
    ],
)
def test_allocation_options_without_their_lever_exit_2_before_any_work(capsys, monkeypatch, command, extra, message):
    from thzcore.cli import calculator

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the options were checked")

    for name in ("outage", "optimum", "allocate", "joint_optimum"):
        monkeypatch.setattr(calculator, name, no_work)
    code, out, err = run(capsys, [*command, *SBS_ARGS, *TWO, *extra])
    assert code == 2 and out == "", err
    assert err.startswith("thz: error: ") and message in err and err.count("\n") == 1
