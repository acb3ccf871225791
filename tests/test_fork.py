"""A forked child never hangs on its first core call (issue 13).

rayon's pool does not survive fork; the core gives every process a pool of its own
(``rust/pool.rs``). Each case runs in a subprocess with a timeout, so a deadlock fails
the test instead of hanging the suite, and the parent calls the core *before* it
forks (that is what used to deadlock the children)."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

TIMEOUT_S = 90


def run(code: str) -> dict:
    """Runs ``code`` in its own process group; on a timeout (a deadlock) the whole group,
    forked children included, is killed and the test fails."""
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = child.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        child.communicate()
        pytest.fail(f"deadlock: no result within {TIMEOUT_S} s")
    assert child.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_fork_pool_after_a_core_call_gives_the_parents_numbers():
    out = run(
        """
        import json, multiprocessing as mp
        import thzcore
        sc = thzcore.Scenario()
        sbs = thzcore.random_topology(sc, 5, seed=2)
        uavs = [[40.0 + 10 * k, 75.0, 70.0] for k in range(6)]

        def work(uav):
            mc = thzcore.outage(sc, uav, sbs, samples=20_000, seed=7).per_link.tolist()
            q = thzcore.outage(sc, uav, sbs, method="quadrature").per_link.tolist()
            return [mc, q]

        parent = [work(u) for u in uavs]  # the parent's pool exists before the fork
        with mp.get_context("fork").Pool(2) as pool:
            children = pool.map_async(work, uavs).get(timeout=60)
        print(json.dumps({"parent": parent, "children": children}))
        """
    )
    assert out["children"] == out["parent"]


def test_fork_pool_after_an_allocation_gives_the_parents_allocations():
    out = run(
        """
        import json, multiprocessing as mp
        import thzcore
        sc = thzcore.Scenario()
        sbs = [[30.0, 40.0], [100.0, 110.0]]

        def work(z):
            a = thzcore.allocate(sc, [75.0, 75.0, z], sbs)
            return [a.max, a.pt_w.tolist(), a.n_uav.tolist()]

        parent = [work(z) for z in (60.0, 80.0)]  # the parent's pool exists before the fork
        with mp.get_context("fork").Pool(2) as pool:
            children = pool.map_async(work, [60.0, 80.0]).get(timeout=60)
        print(json.dumps({"parent": parent, "children": children}))
        """
    )
    assert out["children"] == out["parent"]


def test_os_fork_child_runs_quadrature_and_monte_carlo():
    out = run(
        """
        import json, os
        import thzcore
        sc = thzcore.Scenario()
        sbs = thzcore.random_topology(sc, 4, seed=3)
        def both():
            mc = thzcore.outage(sc, [70, 80, 90], sbs, samples=30_000, seed=1).per_link.tolist()
            q = thzcore.outage(sc, [70, 80, 90], sbs, method="quadrature").per_link.tolist()
            return [mc, q]
        parent = both()
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            # a grandchild too: the child's own pool must survive the next fork as well
            child = both()
            gpid = os.fork()
            if gpid == 0:
                os.write(w, (json.dumps(both()) + "\\n").encode())
                os._exit(0)
            os.waitpid(gpid, 0)
            os.write(w, (json.dumps(child) + "\\n").encode())
            os._exit(0)
        os.close(w)
        with os.fdopen(r) as fh:
            lines = fh.read().splitlines()
        os.waitpid(pid, 0)
        print(json.dumps({"parent": parent, "others": [json.loads(l) for l in lines]}))
        """
    )
    assert len(out["others"]) == 2
    for other in out["others"]:
        assert other == out["parent"]


def test_gymnasium_async_vector_env_after_a_core_call_matches_the_sync_one():
    pytest.importorskip("gymnasium")
    out = run(
        """
        import json
        import gymnasium as gym
        import numpy as np
        import thzcore, thzcore.envs
        sc = thzcore.Scenario()
        thzcore.outage(sc, [75, 75, 80], thzcore.random_topology(sc, 3, seed=0), samples=4096)

        def rollout(mode):
            envs = gym.make_vec("thzcore/UavThz-v0", num_envs=2, vectorization_mode=mode)
            try:
                obs, _ = envs.reset(seed=5)
                trace = [obs.tolist()]
                rng = np.random.default_rng(1)
                for _ in range(4):
                    obs, rew, *_ = envs.step(rng.uniform(-1, 1, (2, 3)).astype(np.float32))
                    trace.append([obs.tolist(), rew.tolist()])
                return trace
            finally:
                envs.close()

        print(json.dumps({"sync": rollout("sync"), "async": rollout("async")}))
        """
    )
    assert out["async"] == out["sync"]
