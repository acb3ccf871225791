"""``thz sweep`` on Ray (issue 11): an embedded local Ray gives the serial table; a
two-node cluster on the loopback runs tasks on both nodes; a driver interrupted and
then killed mid-sweep loses no finished row, and the rerun recomputes none.

Every Ray node stays on 127.0.0.x (conftest pins the embedded node to 127.0.0.2;
the cluster's nodes are started on 127.0.0.2 and 127.0.0.3), and the tests stop
what they started by process group, never by name. Ray start-up costs seconds, so
the cluster is started once for the module's tests; all are marked slow and run in CI.
"""

import collections
import ipaddress
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytest.importorskip("pyarrow")
import pyarrow.parquet as pq

from thzcore.sweep import run
from thzcore.sweep.store import journal_path

# Ray start-up takes seconds to a minute on a loaded machine: a longer budget than the default.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

RUN_COLUMNS = {"wall_time_s", "finished_at", "node_id", "node_ip", "rayon_num_threads"}
"""Columns that say where and when a row ran; all others must agree between backends."""


def is_loopback(address: str) -> bool:
    return ipaddress.ip_address(address) in ipaddress.ip_network("127.0.0.0/8")


def thz(*args: str) -> list[str]:
    return [sys.executable, "-m", "thzcore.cli", *args]


def ray_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ray.scripts.scripts", *args]


def group_alive(pgid: int) -> list[int]:
    """Pids (not zombies) in process group ``pgid``."""
    alive = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(d.name))
    return alive


def stop_group(pgid: int, grace_s: float = 5.0) -> None:
    """Stops every process of a group this test started: SIGTERM, then SIGKILL."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + grace_s
        while group_alive(pgid) and time.monotonic() < deadline:
            time.sleep(0.2)
        if not group_alive(pgid):
            return


def journal_records(out: Path) -> list[dict]:
    path = journal_path(out)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines(keepends=True) if line.endswith("\n")]


def wait_for_rows(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(journal_records(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the sweep made no progress"
        time.sleep(0.1)


# -- local Ray = serial ----------------------------------------------------------------------


def test_local_ray_gives_the_serial_table(tmp_path):
    spec = {
        "task": "outage",
        "topology": {"kind": "uniform", "m": 4},
        "params": {"samples": 20_000},
        "axes": {
            # (a point the core would refuse, z < 0, is now refused before task 1: test_sweep.py)
            "params.uav": [[75, 75, 80], [40, 100, 50], [300, 75, 200]],
            "params.method": ["mc", "quadrature"],
            "topology.seed": [0, 1],
        },
    }
    ser = run(spec, out=tmp_path / "serial.parquet", backend="serial")
    ray = run(spec, out=tmp_path / "ray.parquet", backend="ray", num_cpus=2)
    assert ray.node_addresses == ["127.0.0.2"] and all(is_loopback(a) for a in ray.node_addresses)
    a, b = ser.table.to_pylist(), ray.table.to_pylist()
    assert len(a) == len(b) == 12 and ser.failed == ray.failed == 0
    for x, y in zip(a, b, strict=True):
        assert {k: v for k, v in x.items() if k not in RUN_COLUMNS} == {
            k: v for k, v in y.items() if k not in RUN_COLUMNS
        }
        assert x["node_id"] is None and x["rayon_num_threads"] is None
        assert len(y["node_id"]) == 56 and y["node_ip"] == "127.0.0.2" and y["rayon_num_threads"] == 1
    # outside the flight box, above the ground: computed, as by the calculator
    assert all(0 <= r["max"] <= 1 for r in b if r["params.uav"][0] > 150)


# -- a two-node cluster on the loopback -----------------------------------------------------------


def free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def loopback_cluster():
    """Head on 127.0.0.2, a second node on 127.0.0.3, one CPU each; stopped afterwards."""
    temp_dir = Path(os.environ["THZCORE_RAY_TEMP_DIR"]) / "cluster"
    temp_dir.mkdir(parents=True, exist_ok=True)
    port = free_port("127.0.0.2")
    groups = []
    common = ["--num-cpus", "1", "--disable-usage-stats"]
    nodes = [
        ["--head", "--port", str(port), "--node-ip-address", "127.0.0.2", "--include-dashboard=false"]
        + ["--ray-client-server-port", str(free_port("127.0.0.2"))],
        ["--address", f"127.0.0.2:{port}", "--node-ip-address", "127.0.0.3"],
    ]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    try:
        for extra in nodes:
            proc = subprocess.Popen(
                ray_cli("start", *extra, *common, "--temp-dir", str(temp_dir))
                + ["--dashboard-agent-listen-port", str(free_port(extra[extra.index("--node-ip-address") + 1]))],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
                env=env,
            )
            groups.append(proc.pid)  # the daemons `ray start` leaves behind keep its process group
            log, _ = proc.communicate(timeout=180)
            assert proc.returncode == 0, log
        yield f"127.0.0.2:{port}"
    finally:
        for pgid in reversed(groups):
            stop_group(pgid)
        assert not any(group_alive(g) for g in groups)


def test_two_node_loopback_cluster_runs_tasks_on_both_nodes(tmp_path, loopback_cluster):
    spec = tmp_path / "cluster.toml"
    spec.write_text(
        'task = "outage"\n'
        '[topology]\nkind = "uniform"\nm = 3\n'
        # tasks long enough (4e6 draws, tenths of a second) that one node cannot take all 12 before the other starts
        "[params]\nuav = [75.0, 75.0, 80.0]\nsamples = 4000000\n"
        '[axes]\n"topology.seed" = { range = [0, 12] }\n'
    )
    out = tmp_path / "cluster.parquet"
    # A task wider than the largest node would never be scheduled: refused before it starts.
    res = subprocess.run(
        thz("sweep", str(spec), "--address", loopback_cluster, "--threads-per-task", "2"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 2 and "the largest Ray node has 1 CPUs" in res.stderr, res.stderr
    assert not journal_path(out).exists()
    res = subprocess.run(
        thz("sweep", str(spec), "--address", loopback_cluster, "--no-progress"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "on 2 Ray node(s) (127.0.0.2, 127.0.0.3)" in res.stdout
    rows = pq.read_table(out).to_pylist()
    assert len(rows) == 12 and all(r["error"] is None for r in rows)
    assert len({r["node_id"] for r in rows}) == 2
    assert {r["node_ip"] for r in rows} == {"127.0.0.2", "127.0.0.3"}
    assert all(is_loopback(r["node_ip"]) for r in rows)


# -- the driver interrupted, then killed, then resumed -------------------------------------------


def test_interrupt_kill_and_rerun_lose_no_row_and_recompute_none(tmp_path, loopback_cluster):
    spec = tmp_path / "kill.toml"
    spec.write_text(
        'task = "outage"\n'
        '[topology]\nkind = "uniform"\nm = 3\n'
        "[params]\nuav = [75.0, 75.0, 80.0]\nsamples = 2000000\n"
        '[axes]\n"topology.seed" = { range = [0, 30] }\n'
    )
    out = tmp_path / "kill.parquet"
    argv = thz("sweep", str(spec), "--address", loopback_cluster, "--no-progress")

    # 1. Ctrl-C (SIGINT to the driver): exit 130, the table holds every finished row.
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_rows(out, 3, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        stop_group(proc.pid)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("thz: interrupted: sweep interrupted: 30 points")
    done_1 = journal_records(out)
    assert sorted(pq.read_table(out).column("key").to_pylist()) == sorted(r["key"] for r in done_1)

    # 2. SIGKILL mid-sweep: nothing is written at exit; the journal has every finished row.
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_rows(out, len(done_1) + 3, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    finally:
        stop_group(proc.pid)
    assert not group_alive(proc.pid)
    done_2 = journal_records(out)
    assert len(done_2) >= len(done_1) + 3

    # 3. Rerun: only the missing rows, each once; the finished rows are kept as they were.
    res = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    missing = 30 - len(done_2)
    assert f"30 points, {len(done_2)} already done, {missing} computed (0 failed)" in res.stdout
    final = journal_records(out)
    assert len(final) == 30 and set(collections.Counter(r["key"] for r in final).values()) == {1}
    table = {r["key"]: r for r in pq.read_table(out).to_pylist()}
    assert len(table) == 30
    for rec in done_2:
        assert table[rec["key"]]["finished_at"] == rec["finished_at"]
        assert table[rec["key"]]["wall_time_s"] == rec["wall_time_s"]
    assert {r["node_ip"] for r in table.values()} <= {"127.0.0.2", "127.0.0.3"}
