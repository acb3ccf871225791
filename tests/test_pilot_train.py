"""Training the pilot (TD3 on the full variant) with tiny budgets: a real learning signal,
the run directory's pilot loads like the shipped one, the warm start of Algorithm 1, and
the command line."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore import pilot as pilot_mod
from thzcore.cli import main
from thzcore.evaluation import start_point, topology
from thzcore.train.config import FullConfig
from thzcore.train.full import TRAIN_SEED_BASE, make_model, make_vec_env, train_full, train_seeds

SC = thzcore.Scenario()


def _hovers(p, seeds, duration_s):
    return np.array(
        [
            pilot_mod.fly(p, SC, topology(SC, s), start=start_point(SC), duration_s=duration_s).hover_outage
            for s in seeds
        ]
    )


def test_training_seeds_are_disjoint_from_every_evaluation_seed():
    from thzcore.evaluation import HELD_OUT_SEEDS

    seeds = train_seeds(0, 8) + train_seeds(5, 8)
    assert min(seeds) >= TRAIN_SEED_BASE > max(HELD_OUT_SEEDS)
    assert len(set(seeds)) == len(seeds)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_short_training_improves_on_the_untrained_pilot(tmp_path):
    """A real learning signal on topologies the training never saw: ``thz train --variant
    full`` with the design before the oracle demonstrations (its defaults with
    ``demonstrations = 0``, ``actor_inputs = "full"``: plain TD3, whose learning this checks;
    the TD3+BC term has its own tests in test_pilot_demonstrations.py) but 8000 steps
    (about 1 min of CPU), seed 0, against the same
    model before any update, both flown for the held-out flight time from the area centre
    over the held-out topologies 1000-1009. Measured (``scripts/pilot_budget.py``): the
    hover outage falls on 9 of the 10, by a median factor of 0.79 (mean outage 0.83x);
    from 4000 steps on every 1000-step snapshot up to 12 000 falls by a median factor of
    0.76-0.91 on 9 of 10. A learner whose actor is never updated or whose reward has the
    wrong sign fails it (checked)."""
    from thzcore.evaluation import FLIGHT_S, HELD_OUT_SEEDS
    from thzcore.train.export import export_pilot

    cfg = FullConfig(
        total_timesteps=8000, checkpoint_every=10**6, demonstrations=0, actor_inputs="full", hover_value_topologies=0
    )
    untrained = make_model(make_vec_env(SC, cfg, seed=0), SC, cfg, seed=0)
    before = pilot_mod.load(export_pilot(untrained, tmp_path / "before.npz", SC, cfg.action, cfg.geometry, {}))
    run = tmp_path / "run"
    summary = train_full(SC, cfg, seed=0, run_dir=run, progress=False)
    assert summary["timesteps"] == 8000
    after = pilot_mod.load(run)  # the run directory loads like the shipped pilot
    seeds = HELD_OUT_SEEDS[:10]
    b, a = _hovers(before, seeds, FLIGHT_S), _hovers(after, seeds, FLIGHT_S)
    ratio = a / b
    assert np.median(ratio) < 0.9 and a.mean() < 0.92 * b.mean() and (ratio < 1).sum() >= 7, (b, a)


def test_run_directory_checkpoints_resume_and_load_as_a_pilot(tmp_path):
    cfg = FullConfig(
        total_timesteps=16,
        demonstrations=0,
        hover_value_topologies=0,
        n_envs=2,
        learning_starts=4,
        batch_size=4,
        buffer_size=64,
        checkpoint_every=8,
    )
    run = tmp_path / "run"
    s = train_full(SC, cfg, seed=1, run_dir=run, progress=False)
    assert s["timesteps"] == 16 and (run / "pilot.npz").exists() and (run / "episodes.csv").exists()
    s = train_full(SC, cfg, seed=1, run_dir=run, resume=True, progress=False, cfg_changes={"total_timesteps": 24})
    assert s["timesteps"] == 24
    p = pilot_mod.load(run)
    assert p.meta["training"]["timesteps"] == 24 and p.action_mode == "waypoint"
    obs = np.zeros(p.observation_size, dtype=np.float32)
    assert p.act(obs).shape == (3,)


def _press_ctrl_c_at_step(monkeypatch, n):
    """A KeyboardInterrupt at the recorder's ``n``-th step; returns the real ``_on_step``."""
    from thzcore.train import full

    real = full.VecEpisodeRecorder._on_step
    calls = {"n": 0}

    def interrupt(self):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(full.VecEpisodeRecorder, "_on_step", interrupt)
    return real


def test_ctrl_c_saves_the_run_before_stopping(tmp_path, monkeypatch):
    from thzcore.train.algorithm1 import TrainingInterrupted

    _press_ctrl_c_at_step(monkeypatch, 5)
    cfg = FullConfig(
        total_timesteps=100,
        demonstrations=0,
        hover_value_topologies=0,
        n_envs=2,
        learning_starts=4,
        batch_size=4,
        buffer_size=64,
    )
    with pytest.raises(TrainingInterrupted):
        train_full(SC, cfg, seed=1, run_dir=tmp_path, progress=False)
    state = json.loads((tmp_path / "state.json").read_text())
    assert 0 < state["num_timesteps"] < 100 and (tmp_path / "pilot.npz").exists()


def test_an_interrupted_pilot_run_resumes_from_its_data_only_checkpoint(tmp_path, monkeypatch):
    from thzcore.train import checkpoint, full
    from thzcore.train.interrupt import TrainingInterrupted

    real = _press_ctrl_c_at_step(monkeypatch, 30)
    cfg = FullConfig(
        total_timesteps=120,
        demonstrations=0,
        hover_value_topologies=0,
        n_envs=2,
        learning_starts=4,
        batch_size=4,
        buffer_size=256,
    )
    with pytest.raises(TrainingInterrupted):
        train_full(SC, cfg, seed=1, run_dir=tmp_path, progress=False)
    monkeypatch.setattr(full.VecEpisodeRecorder, "_on_step", real)
    state = checkpoint.load_state(tmp_path)
    saved = state["num_timesteps"]
    assert 0 < saved < 120 and "cfg" not in state and state["full_cfg"]["total_timesteps"] == 120
    env = make_vec_env(SC, cfg, 1)
    model = checkpoint.load_model(tmp_path, env, state=state, build=lambda tb: make_model(env, SC, cfg, 1, tb))
    # the buffer came back: every stored transition (the one being stepped at Ctrl-C is not stored yet)
    assert model.num_timesteps == saved and saved - env.num_envs <= model.replay_buffer.pos * env.num_envs <= saved
    r = train_full(SC, cfg, seed=1, run_dir=tmp_path, resume=True, progress=False)
    assert r["timesteps"] >= 120
    rows = (tmp_path / "episodes.csv").read_text().splitlines()
    assert rows[0] == ",".join(checkpoint.FULL_EPISODE_COLUMNS)
    assert len(rows) - 1 == len(checkpoint.load_state(tmp_path)["episodes"])


@pytest.mark.timeout(300)
def test_warm_start_runs_algorithm1_from_the_pilot(tmp_path):
    from thzcore.train.config import TD3Config
    from thzcore.train.warm import run_warm

    cfg = TD3Config(episodes=3, episode_steps=4, batch_size=8, buffer_size=64, outage_method="mc", outage_samples=256)
    r = run_warm(SC, topology(SC, 1), cfg, "default", seed=0, run_dir=tmp_path, oracle=False, progress=False)
    assert r["episodes"] == 3 and len(r["episode_rewards"]) == 3
    state = json.loads((tmp_path / "state.json").read_text())  # a data-only checkpoint (npz), no pickle
    assert (tmp_path / "result.json").exists() and (tmp_path / state["checkpoint"] / "weights.npz").exists()
    assert not (tmp_path / "checkpoint.zip").exists()
    assert SC.h_min <= r["hover_point"][2] <= SC.h_max


def test_the_warm_actor_objective_is_the_critic_minus_the_proximal_term():
    import torch

    from thzcore.train.warm import ProximalQ

    def q1(obs, actions):
        return obs.sum(dim=1, keepdim=True) + 3.0 * actions[:, :1]

    def anchor(obs):
        return torch.full((obs.shape[0], 3), 0.5)

    obs = torch.tensor([[1.0, 2.0], [0.0, -1.0]])
    actions = torch.tensor([[0.5, 0.5, 0.5], [1.0, 0.0, 0.5]])
    got = ProximalQ(q1, anchor, 2.0)(obs, actions)
    # second row: 3 * 1.0 - 1.0 - 2 * (0.5^2 + 0.5^2)
    assert torch.allclose(got, torch.tensor([[3.0 + 1.5], [-1.0 + 3.0 - 1.0]]))


def test_the_warm_start_anchors_the_actor_without_changing_what_the_critic_saves():
    from thzcore.train.config import TD3Config
    from thzcore.train.warm import ProximalQ, _pilot_config, make_warm_env, warm_model

    cfg = TD3Config(episodes=1, episode_steps=2, batch_size=2, buffer_size=8, outage_method="mc", outage_samples=64)
    pilot_cfg = _pilot_config(pilot_mod.read(pilot_mod.resolve("default"))[0])
    env = make_warm_env(SC, topology(SC, 1), start_point(SC), cfg, pilot_cfg)
    plain, _ = warm_model(env, SC, cfg, "default", 0, None, trust=0.0)
    anchored, _ = warm_model(env, SC, cfg, "default", 0, None)
    assert isinstance(anchored.policy.critic.q1_forward, ProximalQ)
    assert not isinstance(plain.policy.critic.q1_forward, ProximalQ)
    assert anchored.policy.critic.state_dict().keys() == plain.policy.critic.state_dict().keys()
    # the pilot's smoothing, not the paper's, unless asked
    assert anchored.target_policy_noise == pilot_cfg.target_policy_noise != cfg.target_policy_noise
    with pytest.raises(ValueError, match="trust"):
        warm_model(env, SC, cfg, "default", 0, None, trust=-1.0)


def run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.timeout(300)
def test_fly_draws_the_same_topologies_with_and_without_a_policy(tmp_path, capsys):
    common = ["fly", "--changes", "2", "--seed", "4", "--no-oracle", "--no-progress", "--json"]
    code, stdout, err = run(capsys, [*common, "--policy", "default", "--out", str(tmp_path / "p")])
    assert code == 0, err
    with_policy = json.loads(stdout)["segments"]
    tiny = ["--episodes", "1", "--episode-steps", "2", "--learning-starts", "2", "--batch-size", "2", "--samples", "64"]
    code, stdout, err = run(capsys, [*common, *tiny, "--method", "mc", "--out", str(tmp_path / "a")])
    assert code == 0, err
    algorithm1 = json.loads(stdout)["segments"]
    assert len(with_policy) == len(algorithm1) == 2
    for a, b in zip(with_policy, algorithm1, strict=True):
        assert a["sbs"] == b["sbs"] and a["t_start_s"] == b["t_start_s"] and a["t_end_s"] == b["t_end_s"]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["train", "--variant", "full", "--episodes", "3"], "--episodes applies to --variant paper only"),
        (["train", "--n-envs", "3"], "--n-envs applies to --variant full only"),
        (["train", "--variant", "full", "--init", "default"], "--init applies to --variant paper"),
        (["train", "--variant", "full", "--action", "jump"], "action"),
        (["train", "--init", "/nonexistent/pilot"], "pilot"),
        (["train", "--init-anchor", "pilot"], "--init-anchor applies to a warm start"),
        (["train", "--init", "default", "--init-anchor", "centroid"], "--init-anchor"),
        (["train", "--init-rise", "0.02"], "--init-rise applies to a warm start"),
        (["train", "--init", "default", "--init-rise", "0"], "rise"),
        (["train", "--init", "default", "--init-anchor", "pilot", "--init-rise", "0.02"], "rise"),
        (["fly", "--refine"], "--refine applies to a pilot"),
    ],
)
def test_bad_pilot_options_exit_2_with_one_line(tmp_path, capsys, argv, match):
    code, _, err = run(capsys, [*argv, "--out", str(tmp_path / "x"), "--no-progress"])
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("thz: error:") and match in err
