"""The pilot's training is a function of its seed: two runs give the same weights bit for
bit whatever the core's thread count, and a snapshot of a longer run at N steps is the
pilot of an N-step run (what ``scripts/pilot_budget.py`` relies on)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore.envs import UavThzEnv
from thzcore.train.config import FullConfig
from thzcore.train.export import pilot_arrays
from thzcore.train.full import PilotSnapshots, make_training, train_full, train_seeds, training_scenario

SC = thzcore.Scenario()
# Small, but past learning_starts (so gradient steps, target noise and replay sampling all
# run) and past several episode ends of each copy (short topology intervals).
TINY = {
    "total_timesteps": 96,
    "n_envs": 2,
    "learning_starts": 32,
    "batch_size": 16,
    "buffer_size": 512,
    "train_t_min": 4.0,
    "train_t_max": 6.0,
    "outage_samples": 512,
    "checkpoint_every": 10**6,
    # TD3+BC on: two labelled topologies, a short pretraining, the BC term in every actor update
    "demonstrations": 2,
    "bc_pretrain_steps": 5,
    # the learned hover value on: three topologies, a few points each, a short fit
    "hover_value_topologies": 3,
    "value_spread": 4,
    "value_focus": 4,
    "value_steps": 30,
}


_RUN_SCRIPT = """
import json
import sys
import numpy as np
import thzcore
from thzcore.train.config import FullConfig
from thzcore.train.full import train_full
from pathlib import Path
cfg = FullConfig(**json.loads(sys.argv[1]))
train_full(thzcore.Scenario(), cfg, seed=3, run_dir=Path(sys.argv[2]), progress=True)
"""


def _weights(path):
    with np.load(path) as d:
        return {k: d[k] for k in d.files if k != "meta"}


def _assert_identical(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), (k, float(np.abs(a[k] - b[k]).max()))


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_two_runs_with_one_seed_give_the_same_weights_whatever_the_thread_count(tmp_path):
    """One run in this process (the core's default pool), one in a fresh process with
    another core thread count, checkpoints every 32 steps and the progress bar on: every
    exported array (actor and critics) equal bit for bit. A run with another seed differs
    (so the comparison can fail)."""
    cfg = FullConfig(**TINY)
    train_full(SC, cfg, seed=3, run_dir=tmp_path / "here", progress=False)
    here = _weights(tmp_path / "here" / "pilot.npz")
    here_threads = os.environ.get("RAYON_NUM_THREADS") or str(os.cpu_count() or 1)
    run = tmp_path / "there"
    subprocess.run(
        [sys.executable, "-c", _RUN_SCRIPT, json.dumps({**TINY, "checkpoint_every": 32}), str(run)],
        env={**os.environ, "RAYON_NUM_THREADS": "1" if here_threads != "1" else "3"},
        check=True,
        capture_output=True,
    )
    _assert_identical(here, _weights(run / "pilot.npz"))
    train_full(SC, cfg, seed=4, run_dir=tmp_path / "other", progress=False)
    other = _weights(tmp_path / "other" / "pilot.npz")
    assert any(here[k].tobytes() != other[k].tobytes() for k in here)


@pytest.mark.timeout(300)
def test_a_snapshot_at_n_steps_is_the_pilot_of_an_n_step_run(tmp_path):
    """``PilotSnapshots`` at 64 and 96 steps of one 128-step run against ``train_full``
    with ``total_timesteps`` 96: the same arrays bit for bit. A snapshot taken in
    ``_on_step`` (before that env step's gradient steps) fails this."""
    cfg = FullConfig(**TINY)
    train_full(SC, cfg, seed=3, run_dir=tmp_path / "run", progress=False)
    # the hover value is fitted beside TD3, not by it (its own torch generator): leave it out
    expected = {k: v for k, v in _weights(tmp_path / "run" / "pilot.npz").items() if not k.startswith("value/")}

    longer = cfg.replace(total_timesteps=128)
    _, model = make_training(SC, longer, 3)
    snaps: dict[int, dict[str, np.ndarray]] = {}

    def snapshot(n: int) -> None:
        assert model.num_timesteps == n  # 64 and 96 are whole steps of the 2 copies
        snaps[n] = {k: v.copy() for k, v in pilot_arrays(model)[0].items()}  # copies: the arrays share the weights

    model.learn(total_timesteps=128, callback=[PilotSnapshots([96, 64], snapshot)], reset_num_timesteps=False)
    assert sorted(snaps) == [64, 96]
    _assert_identical(expected, snaps[96])
    assert any(snaps[64][k].tobytes() != expected[k].tobytes() for k in expected)


def test_the_training_copies_draw_their_topologies_from_the_training_seeds():
    """Copy i of a training env starts like a lone env reset with ``train_seeds(...)[i]``
    (seeds of 1e9 and above), not with the model's seed + i (what building TD3 sets)."""
    cfg = FullConfig(**TINY)
    env, _ = make_training(SC, cfg, seed=5)
    obs = env.reset()
    for i, s in enumerate(train_seeds(5, cfg.n_envs)):
        lone = UavThzEnv(
            scenario=training_scenario(SC, cfg),
            action=cfg.action,
            outage_method=cfg.outage_method,
            outage_samples=cfg.outage_samples,
            geometry=cfg.geometry,
            outage_seed=env.venv.vector.outage_seed,
        )
        first, _ = lone.reset(seed=s)
        assert np.array_equal(obs[i], first), i
