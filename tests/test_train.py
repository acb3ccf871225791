"""TD3 trainer: end to end with tiny budgets, checkpoints, resume, Ctrl-C, a real
learning signal, the flown trajectory's limits and the figures."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore.optimum import min_time_profile
from thzcore.plots import moving_average
from thzcore.train import PaperTrainer, TD3Config, TrainingInterrupted, fly_path
from thzcore.train import callbacks as cb
from thzcore.train.paper_run import convergence_episode, run_paper

TINY = dict(
    episodes=3, episode_steps=4, learning_starts=6, batch_size=8, buffer_size=64, outage_samples=256, checkpoint_every=1
)


def test_paper_defaults_are_the_papers_hyperparameters():
    c = TD3Config()
    assert c.net_arch == (256, 128) and c.learning_rate == 1e-4 and c.gamma == 0.9
    assert (c.batch_size, c.buffer_size, c.tau, c.policy_delay) == (32, 1000, 0.01, 2)
    assert (c.target_policy_noise, c.target_noise_clip, c.exploration_noise) == (0.2, 0.5, 0.1)
    assert (c.episodes, c.episode_steps) == (150, 10)


@pytest.mark.slow
def test_model_is_built_with_the_config():
    from thzcore.envs import UavThzPaperEnv
    from thzcore.train.algorithm1 import make_td3

    model = make_td3(UavThzPaperEnv(outage_samples=64), TD3Config(), seed=0)
    assert model.gamma == 0.9 and model.tau == 0.01 and model.batch_size == 32 and model.policy_delay == 2
    assert model.target_policy_noise == 0.2 and model.target_noise_clip == 0.5
    assert model.buffer_size == 1000 and np.allclose(model.action_noise._sigma, 0.1)
    widths = [m.out_features for m in model.actor.mu if hasattr(m, "out_features")]
    assert widths == [256, 128, 3]
    widths = [m.out_features for m in model.critic.qf0 if hasattr(m, "out_features")]
    assert widths == [256, 128, 1]


@pytest.mark.parametrize(
    "field, value",
    [
        ("learning_rate", 0.0),
        ("gamma", 1.0),
        ("batch_size", 0),
        ("buffer_size", 4),
        ("tau", 1.5),
        ("net_arch", (0,)),
        ("outage_method", "guess"),
        ("episodes", 0),
    ],
)
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TD3Config(**{field: value})


def test_reward_shifts_move_every_reward_by_one_constant():
    """Start-centred: hovering at the start earns exactly 0 (common random numbers); a fixed
    shift adds the constant. The paper's reward stays in info either way."""
    import math

    from thzcore.envs import UavThzEnv, UavThzPaperEnv
    from thzcore.train.reward import ShiftedReward

    env = ShiftedReward(UavThzPaperEnv(outage_method="mc", outage_samples=512))
    _, info = env.reset(seed=0)
    start_reward = -math.log(max(info["outage"], 1e-6))
    _, r, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert r == 0.0 and info["paper_reward"] == start_reward
    _, r, _, _, info = env.step(np.array([0.5, -0.3, 0.2], dtype=np.float32))
    assert r == info["paper_reward"] - start_reward and r != 0.0
    shift = math.log(0.1)
    env = ShiftedReward(UavThzEnv(outage_method="mc", outage_samples=64), shift)
    env.reset(seed=1)
    for _ in range(3):
        _, r, _, _, info = env.step(env.action_space.sample())
        assert r == info["paper_reward"] + shift
        assert math.isclose(r, math.log(0.1 / max(info["outage"], 1e-6)), rel_tol=1e-12, abs_tol=1e-12)


def test_moving_average_and_convergence_episode_closed_forms():
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 2), [1, 1.5, 2.5, 3.5, 4.5])
    # A reward that jumps from 10 to 20 at episode 51: the 40-episode average
    # reaches 19.0 (within 5% of 20) once at most 4 of its 40 episodes are old:
    # first at episode 50 + 36 = 86.
    rewards = [10.0] * 50 + [20.0] * 100
    assert convergence_episode(rewards, window=40, within=0.05) == 86


def test_training_writes_a_loadable_checkpoint_and_resume_continues(tmp_path):
    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 3, seed=1)
    r = run_paper(sc, sbs, TD3Config(**TINY), seed=0, run_dir=tmp_path, oracle=False, progress=False, eval_samples=2000)
    state = json.loads((tmp_path / "state.json").read_text())
    ckpt = tmp_path / state["checkpoint"]
    for name in (
        ckpt / "weights.npz",
        ckpt / "weights.json",
        ckpt / "replay_buffer.npz",
        "state.json",
        "episodes.csv",
        "result.json",
        "rewards.png",
        "trajectory.png",
        "outage_time.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert r["episodes"] == 3 and len(r["episode_rewards"]) == 3
    assert not (tmp_path / "checkpoint.zip").exists() and not (tmp_path / "replay_buffer.pkl").exists()
    tr = PaperTrainer.resume(tmp_path, progress=False)
    assert tr.model.num_timesteps == 3 * 4
    # the restored networks are the saved ones, tensor for tensor
    with np.load(ckpt / "weights.npz") as npz:  # closed here, not whenever the GC runs
        saved = {k: npz[k] for k in npz.files}
    layout = json.loads((ckpt / "weights.json").read_text())
    names = dict(p for p in layout["parameters"]["dict"])["policy"]["dict"]
    for name, node in names:
        np.testing.assert_array_equal(tr.model.policy.state_dict()[name].numpy(), saved[node["array"]])
    assert tr.model.replay_buffer.pos == 12 and not tr.model.replay_buffer.full
    # Resume with a larger budget: the step count continues from the checkpoint.
    state = json.loads((tmp_path / "state.json").read_text())
    state["cfg"]["episodes"] = 5
    (tmp_path / "state.json").write_text(json.dumps(state))
    tr = PaperTrainer.resume(tmp_path, progress=False)
    assert tr.model.num_timesteps == 12 and len(tr.history) == 3
    tr.train()
    assert tr.model.num_timesteps == 20 and [e["episode"] for e in tr.history] == [1, 2, 3, 4, 5]
    assert len((tmp_path / "episodes.csv").read_text().strip().splitlines()) == 1 + 5


def test_ctrl_c_saves_a_checkpoint_before_stopping(tmp_path, monkeypatch):
    sc = thzcore.Scenario()
    tr = PaperTrainer(
        sc, TD3Config(**{**TINY, "episodes": 10, "checkpoint_every": 100}), seed=0, run_dir=tmp_path, progress=False
    )
    tr.set_topology(thzcore.random_topology(sc, 3, seed=1), np.array([75.0, 75.0, 80.0]))
    original = cb.EpisodeCheckpoint._on_step

    def interrupt_after_two(self):
        if len(self.history) >= 2:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(cb.EpisodeCheckpoint, "_on_step", interrupt_after_two)
    with pytest.raises(TrainingInterrupted):
        tr.train()
    state = json.loads((tmp_path / "state.json").read_text())
    assert len(state["episodes"]) == 2 and state["num_timesteps"] == 8


@pytest.mark.slow
def test_short_training_improves_the_greedy_return_on_an_easy_topology():
    # One SBS; the UAV starts low and far away, where the LoS probability is poor
    # (P_out ~ 0.6). Flying toward and above the SBS cuts the outage sharply, so a
    # working learner must beat its own untrained policy within a short budget.
    sc = thzcore.Scenario()
    sbs = np.array([[75.0, 75.0]])
    start = np.array([15.0, 15.0, 35.0])
    cfg = TD3Config(episodes=40, learning_starts=50, outage_samples=256, learning_rate=1e-3)
    gains = []
    for seed in (0, 1):
        tr = PaperTrainer(sc, cfg, seed=seed, progress=False)
        tr.set_topology(sbs, start)
        before = tr.greedy()
        tr.train()
        after = tr.greedy()

        def ret(g):
            return float(np.sum(-np.log(np.maximum(g.outage[1:], 1e-6))))

        gains.append(ret(after) - ret(before))
        assert after.outage[-1] < 0.7 * after.outage[0]
    assert min(gains) > 1.0, gains


def test_flown_trajectory_respects_the_kinematic_limits():
    sc = thzcore.Scenario()
    rng = np.random.default_rng(4)
    steps = rng.normal(0, 6, (10, 3))
    pts = np.cumsum(np.vstack([[[75.0, 75.0, 80.0]], steps]), axis=0)
    pts[:, :2] = np.clip(pts[:, :2], 0, sc.area_m)
    pts[:, 2] = np.clip(pts[:, 2], sc.h_min, sc.h_max)
    f = fly_path(sc, pts)
    h = f.times[1] - f.times[0]
    speed = np.linalg.norm(f.velocities, axis=1)
    accel = np.linalg.norm(np.diff(f.velocities, axis=0), axis=1) / h
    assert speed.max() <= sc.v_max + 1e-9
    assert accel.max() <= sc.a_max + 1e-9
    assert np.all((f.positions[:, 2] >= sc.h_min) & (f.positions[:, 2] <= sc.h_max))
    assert np.linalg.norm(f.end - pts[-1]) < 0.05 and speed[-1] < 0.05


@pytest.mark.parametrize("distance", [3.0, 12.0, 40.0, 90.0])
def test_straight_flight_takes_about_the_minimum_time(distance):
    sc = thzcore.Scenario()
    a = np.array([30.0, 40.0, 60.0])
    b = a + distance * np.array([0.6, 0.8, 0.0])
    f = fly_path(sc, np.array([a, b]))
    bound = min_time_profile(distance, sc.v_max, sc.a_max).total_time_s
    # Closed form of the bound, then the tracker: never faster, at most 2 tracker steps slower.
    expected = (
        2 * math.sqrt(distance / sc.a_max)
        if distance < sc.v_max**2 / sc.a_max
        else distance / sc.v_max + sc.v_max / sc.a_max
    )
    assert bound == pytest.approx(expected)
    assert bound - 1e-9 <= f.duration_s <= bound + 2 * sc.dt / 10 + 1e-9


def test_figures_are_non_empty_pictures(tmp_path):
    import matplotlib.image as mpimg

    from thzcore import plots

    sc = thzcore.Scenario()
    sbs = thzcore.random_topology(sc, 4, seed=2)
    pos = np.array([[75, 75, 80], [70, 60, 75], [65, 50, 70]], dtype=float)
    files = [
        plots.plot_rewards(np.linspace(20, 25, 60), tmp_path / "r.png"),
        plots.plot_trajectory_3d(sc, sbs, pos, tmp_path / "t.png", optimum=pos[-1]),
        plots.plot_outage_vs_time(
            [{"times": [0, 1, 2], "outage": [0.2, 0.1, 0.08], "oracle": 0.07}], tmp_path / "o.png"
        ),
    ]
    for f in files:
        img = mpimg.imread(f)
        assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 0.01
