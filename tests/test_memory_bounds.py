"""No accepted input may exhaust the machine (issue 13): sizes are checked against an
estimate of their memory before anything is allocated, large allocations are fallible,
large outputs are streamed. Each case runs in a subprocess under an address-space
limit (``resource.setrlimit``), so a regression dies there (MemoryError, abort or
OOM) instead of in the test runner."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import thzcore

GIB = 1 << 30


def run_limited(
    code: str, limit_bytes: int, env: dict | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """Runs ``code`` in a fresh interpreter whose address space is limited to ``limit_bytes``."""
    prelude = textwrap.dedent(
        f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, ({limit_bytes}, {limit_bytes}))
        """
    )
    import os

    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=full_env,
    )


def run_cli_limited(argv: list, limit_bytes: int, timeout: float = 120) -> subprocess.CompletedProcess:
    code = f"""
    import sys
    from thzcore.cli import main
    sys.exit(main({argv!r}))
    """
    return run_limited(code, limit_bytes, timeout=timeout)


def expect_value_error(code: str, limit_bytes: int = 2 * GIB, env: dict | None = None) -> str:
    """Runs ``code`` (which must raise) and returns the ValueError's message."""
    res = run_limited(
        "import json\ntry:\n"
        + textwrap.indent(textwrap.dedent(code), "    ")
        + "\nexcept Exception as e:\n    print(json.dumps([type(e).__name__, str(e)]))\n",
        limit_bytes,
        env,
    )
    assert res.returncode == 0, f"rc {res.returncode}: {res.stderr[-2000:]}"
    kind, msg = json.loads(res.stdout.strip().splitlines()[-1])
    assert kind == "ValueError", (kind, msg)
    return msg


def test_memory_limit_is_half_the_machine_and_can_be_set():
    limit = thzcore._core.memory_limit()
    with open("/proc/meminfo") as fh:
        total = int(fh.readline().split()[1]) * 1024
    assert 0 < limit <= total // 2 + 1
    res = run_limited("import thzcore; print(thzcore._core.memory_limit())", 2 * GIB, {"THZCORE_MAX_MEMORY": "1G"})
    assert res.stdout.strip() == str(GIB), res.stderr


def test_scenario_with_huge_m_u_is_refused_before_the_per_antenna_lists_are_built():
    msg = expect_value_error("import thzcore; thzcore.Scenario(m_u=10**8)", limit_bytes=GIB)
    assert "m_u = 100000000" in msg and "[1, 64]" in msg


def test_a_per_antenna_list_longer_than_m_u_is_refused_by_its_length():
    msg = expect_value_error("import thzcore; thzcore.Scenario(n_uav=range(10**9))", limit_bytes=GIB)
    assert "n_uav has shape (1000000000,)" in msg


def test_the_core_scenario_refuses_long_lists_before_converting_them():
    msg = expect_value_error(
        """
        import thzcore
        kw = thzcore.Scenario()._core_kwargs()
        kw["n_uav"] = [20] * 10**7
        thzcore._core.CoreScenario(**kw)
        """
    )
    assert "n_uav has shape (10000000,)" in msg and "at most 64" in msg


def test_cli_outage_with_huge_m_u_exits_2_naming_the_field():
    res = run_cli_limited(["outage", "--uav", "75,75,80", "--random", "3", "--m-u", "1e9"], GIB)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "m_u = 1000000000" in res.stderr


def test_fluctuation_draws_beyond_the_memory_limit_are_refused():
    msg = expect_value_error("import thzcore; thzcore.fluctuation_samples(thzcore.Scenario(), 2**36, 0)")
    assert "samples = 68719476736" in msg and "1.0 TiB" in msg and "limit" in msg


def test_an_allocation_within_the_limit_that_fails_is_memory_error_not_an_abort():
    # the limit allows 4 GiB, the address space does not: the core's fallible allocation reports it
    res = run_limited(
        """
        import thzcore
        try:
            thzcore._core.fluctuation_samples(0.03, 2**28, 0)
        except MemoryError as e:
            print("MemoryError", e)
        """,
        GIB,
        {"THZCORE_MAX_MEMORY": "8G"},
    )
    assert res.returncode == 0, f"rc {res.returncode}: {res.stderr[-2000:]}"
    assert res.stdout.startswith("MemoryError samples: could not allocate"), res.stdout


def test_sinr_with_a_billion_angles_is_refused():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        angles = np.broadcast_to(0.0, (10**9,))  # no memory behind it
        thzcore.sinr(thzcore.Scenario(), [75, 75, 80], [[10, 20], [100, 40]], angles, angles)
        """
    )
    assert "theta_x = (1000000000,)" in msg and "limit" in msg


def test_core_sinr_with_a_billion_angles_is_refused_without_copying():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        angles = np.broadcast_to(0.0, (10**9,))
        thzcore._core.sinr(thzcore.Scenario().core, np.array([75., 75, 80]), np.array([[10., 20]]), angles, angles)
        """
    )
    assert "theta_x = (1000000000,)" in msg


def test_array_gain_of_a_huge_broadcast_is_refused():
    msg = expect_value_error(
        "import numpy as np, thzcore; thzcore.array_gain(20, np.zeros((1, 10**5)), np.zeros((10**5, 1)))"
    )
    assert "psi_x = (100000, 100000)" in msg


def test_outage_at_a_billion_positions_is_refused():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        uavs = np.broadcast_to(np.array([75.0, 75.0, 80.0]), (10**9, 3))
        thzcore.outage_many(thzcore.Scenario(), uavs, [[10, 20]], samples=1)
        """
    )
    assert "uavs = (1000000000, 3)" in msg


def test_core_outage_positions_estimates_its_jobs_before_building_them():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        uavs = np.broadcast_to(np.array([75.0, 75.0, 80.0]), (10**8, 3))
        thzcore._core.outage_positions(thzcore.Scenario().core, uavs, np.array([[10., 20]]), 1, 0)
        """
    )
    assert "uavs = (100000000, 3)" in msg


def test_spatial_angles_of_a_huge_sbs_set_are_refused():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        thzcore._core.spatial_angles(np.array([75., 75, 80]), np.broadcast_to(np.array([1.0, 2.0]), (10**6, 2)))
        """
    )
    assert "sbs = (1000000, 2)" in msg


def test_more_sbs_than_antennas_is_refused_before_they_are_copied():
    msg = expect_value_error(
        """
        import numpy as np, thzcore
        sbs = np.broadcast_to(np.array([1.0, 2.0]), (10**9, 2))
        thzcore._core.outage(thzcore.Scenario().core, np.array([75., 75, 80]), sbs, 10, 0)
        """
    )
    assert "at most m_u = 6" in msg


def test_cli_map_grid_beyond_memory_is_refused(tmp_path):
    res = run_cli_limited(["map", "--random", "3", "--z", "60", "--nx", "100000", "--out-dir", str(tmp_path)], 2 * GIB)
    assert res.returncode == 2, res.stderr[-2000:]
    assert res.stderr.count("\n") == 1 and "nx = 100000" in res.stderr and "limit" in res.stderr


def test_best_altitude_map_streams_its_positions():
    # 10^4 cells x 10^5 altitudes: the old layout asked for 7.45 GiB per array up front;
    # streamed, the evaluation starts within a small address space (and Ctrl-C ends it).
    res = run_limited(
        """
        import signal, threading, os, thzcore
        threading.Timer(4.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        sc = thzcore.Scenario()
        try:
            thzcore.outage_map(sc, [[10, 20], [100, 40]], nx=100, nz=100_000, samples=1)
        except KeyboardInterrupt:
            # this process's peak resident memory (getrusage would include the parent's before exec)
            with open("/proc/self/status") as fh:
                print("interrupted", next(l.split()[1] for l in fh if l.startswith("VmHWM:")))
        """,
        2 * GIB,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    word, rss_kib = res.stdout.split()
    assert word == "interrupted" and int(rss_kib) < 400 * 1024, (res.stdout, res.stderr[-2000:])


def test_optimum_grid_beyond_memory_is_refused():
    msg = expect_value_error(
        "import thzcore; thzcore.optimum(thzcore.Scenario(), [[10, 20]], grid_xy=1000, grid_z=1000, search_samples=1)"
    )
    assert "grid_xy = 1000" in msg and "limit" in msg


def test_evaluate_points_refuses_outputs_beyond_memory():
    from thzcore.maps import evaluate_points

    pos = np.broadcast_to(np.array([75.0, 75.0, 80.0]), (10**10, 3))
    with pytest.raises(ValueError, match="positions"):
        evaluate_points(thzcore.Scenario(), pos, [[10.0, 20.0]], 1, 0)


@pytest.mark.slow
def test_cli_train_with_huge_networks_exits_2_before_torch_allocates(tmp_path):
    pytest.importorskip("stable_baselines3")
    res = run_cli_limited(
        [
            "train",
            "--net-arch",
            "65536,65536,65536",
            "--episodes",
            "1",
            "--no-oracle",
            "--no-progress",
            "--out",
            str(tmp_path / "run"),
        ],
        6 * GIB,
        timeout=300,
    )
    assert res.returncode == 2, res.stderr[-2000:]
    assert res.stderr.count("\n") == 1 and "net_arch = 65536,65536,65536" in res.stderr and "limit" in res.stderr


def test_training_memory_estimate_counts_the_paper_networks_and_buffer():
    pytest.importorskip("stable_baselines3")
    from thzcore.train import TD3Config
    from thzcore.train.algorithm1 import training_memory

    cfg = TD3Config()
    networks, buffer = training_memory(cfg, obs_dim=3, act_dim=3)
    # actor 3-256-128-3 and two critics 6-256-128-1, with biases, counted by hand
    actor = 4 * 256 + 257 * 128 + 129 * 3
    critic = 7 * 256 + 257 * 128 + 129 * 1
    assert networks == 4.0 * (5 * (actor + 2 * critic) + 6 * 32 * (256 + 128))
    assert buffer == 4.0 * 1000 * (2 * 3 + 3 + 3)
    with pytest.raises(ValueError, match="buffer_size = 100000000 .* limit"):
        from thzcore.train.algorithm1 import check_training_memory

        check_training_memory(cfg.replace(buffer_size=10**8), obs_dim=262, act_dim=3)
