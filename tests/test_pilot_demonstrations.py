"""Oracle demonstrations for the full variant (TD3+BC): the model's mirror symmetries, the
labels, the behaviour-cloning term's pull, the run directory and the config checks."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore.evaluation import HELD_OUT_SEEDS, start_point, topology
from thzcore.outage import outage_many
from thzcore.train import demonstrations as demo
from thzcore.train.config import FullConfig
from thzcore.train.full import make_model, make_vec_env, train_full, train_seeds

SC = thzcore.Scenario()
W = SC.area_m


def _network_outage(points, sbs):
    return outage_many(SC, np.atleast_2d(points), sbs, method="quadrature", rtol=1e-6).max


def test_the_outage_is_invariant_under_the_mirrors_but_not_under_a_quarter_turn():
    """The claim the 4x augmentation rests on, checked on the outage itself: a scene and its
    mirror image about a middle line (or turned by half a turn) have the same outage at
    mirrored points, to round-off; turned by a quarter turn they do not (the fluctuation
    rotates about x first, then y)."""
    rng = np.random.default_rng(7)
    sbs = topology(SC, 10**9 + 900)
    uav = np.column_stack([rng.uniform(0, W, 5), rng.uniform(0, W, 5), rng.uniform(SC.h_min, SC.h_max, 5)])
    base = _network_outage(uav, sbs)
    for sx, sy in demo.MIRRORS[1:]:
        m_sbs = np.column_stack([W / 2 + sx * (sbs[:, 0] - W / 2), W / 2 + sy * (sbs[:, 1] - W / 2)])
        m_uav = np.column_stack([W / 2 + sx * (uav[:, 0] - W / 2), W / 2 + sy * (uav[:, 1] - W / 2), uav[:, 2]])
        np.testing.assert_allclose(_network_outage(m_uav, m_sbs), base, rtol=1e-9)
    turned = _network_outage(
        np.column_stack([uav[:, 1], W - uav[:, 0], uav[:, 2]]), np.column_stack([sbs[:, 1], W - sbs[:, 0]])
    )
    assert np.max(np.abs(turned / base - 1.0)) > 1e-4  # 100x the quadrature tolerance


def test_mirrored_demonstrations_keep_the_label_outage():
    """Each mirrored copy's label has the original label's outage on the mirrored topology
    (the labels and the SBSs are mirrored together), and the padding slots stay empty."""
    demos = demo.label(SC, [demo.DEMO_SEED_BASE + 1, demo.DEMO_SEED_BASE + 2])
    both = demo.mirrored(demos, SC)
    assert len(both) == 4 * len(demos)
    for k in range(len(both)):
        value = _network_outage(both.points[k], both.topology(k))[0]
        assert value == pytest.approx(demos.outages[k % len(demos)], rel=2e-3)
        assert np.all(both.sbs[k, both.counts[k] :] == 0.0)
    assert not np.allclose(both.points[0], both.points[len(demos)])


def test_a_label_is_the_bottom_of_its_basin_and_close_to_the_oracle():
    """A label is no worse than any point 1 m away (the compass search stopped there) and
    within 1 % of ``thzcore.optimum``'s outage on the same topology (measured 0.955-1.003 on
    10 training topologies)."""
    seed = demo.demonstration_seeds(0, 1)[0]
    demos = demo.label(SC, [seed])
    sbs, point = demos.topology(0), demos.points[0]
    dirs = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)])
    lo, hi = np.array([0, 0, SC.h_min]), np.array([W, W, SC.h_max])
    around = np.clip(point + dirs, lo, hi)
    assert demos.outages[0] <= _network_outage(around, sbs).min() * (1 + 1e-3)
    best = thzcore.optimum(SC, sbs, start=start_point(SC), method="quadrature")
    assert demos.outages[0] <= 1.01 * best.max


def test_demonstration_seeds_are_disjoint_from_training_and_evaluation_seeds():
    seeds = set(demo.demonstration_seeds(0, 5000) + demo.demonstration_seeds(3, 5000))
    used = set(train_seeds(0, 4096) + train_seeds(999, 4096)) | set(HELD_OUT_SEEDS) | set(range(1, 100))
    assert len(seeds) == 10000 and not seeds & used
    assert min(seeds) >= demo.DEMO_SEED_BASE > max(used)


def _fixed_demonstration(model):
    """The observation of one held-out topology at the start, with a label far from where
    the untrained actor points (its mirror image through the centre of the box)."""
    demos = demo.label(SC, [HELD_OUT_SEEDS[0]])
    obs, _ = demo.observations(demos, SC, "exact3d")
    first = model.actor(model.policy.obs_to_tensor(obs)[0]).detach().numpy()[0]
    target = np.clip(-first, -0.8, 0.8)
    target[np.abs(target - first) < 0.3] = np.sign(target[np.abs(target - first) < 0.3] + 1e-9) * -0.8
    return obs, target[None, :].astype(np.float32), first


def _demo_model(cfg, seed=0):
    model = make_model(make_vec_env(SC, cfg, seed), SC, cfg, seed)
    obs, target, first = _fixed_demonstration(model)
    model.set_demonstrations(obs, target, cfg.bc_alpha, cfg.bc_weight, cfg.bc_weight_final)
    return model, obs, target, first


def _action(model, obs):
    return model.actor(model.policy.obs_to_tensor(obs)[0]).detach().numpy()[0]


@pytest.mark.timeout(300)
def test_the_behaviour_cloning_term_pulls_the_actor_to_the_label():
    """A tiny TD3+BC run on one labelled topology with the Q term on (alpha 2.5, its own
    scale): the actor's action on the demonstration's observation ends within 0.1 of the
    label, from more than 0.3 away (the untrained actor). A flipped sign or a disconnected
    term leaves it far (checked)."""
    cfg = FullConfig(
        total_timesteps=600,
        n_envs=2,
        learning_starts=50,
        batch_size=32,
        buffer_size=1000,
        gradient_steps=2,
        demonstrations=1,
        bc_weight=20.0,
        bc_weight_final=20.0,
    )
    model, obs, target, first = _demo_model(cfg)
    assert np.linalg.norm(first - target[0]) > 0.3
    model.learn(total_timesteps=cfg.total_timesteps)
    assert np.linalg.norm(_action(model, obs) - target[0]) < 0.1


def test_pretraining_fits_the_actor_and_its_target_to_the_label():
    from thzcore.train.demo_td3 import pretrain_actor

    cfg = FullConfig(n_envs=2, learning_starts=10, batch_size=16, buffer_size=100, demonstrations=1)
    model, obs, target, first = _demo_model(cfg)
    losses = pretrain_actor(model, 300, 16)
    assert losses[-1] < 1e-3 < losses[0]
    assert np.linalg.norm(_action(model, obs) - target[0]) < 0.03
    target_action = model.actor_target(model.policy.obs_to_tensor(obs)[0]).detach().numpy()[0]
    np.testing.assert_array_equal(target_action, _action(model, obs))


def test_the_bc_weight_follows_its_schedule():
    cfg = FullConfig(n_envs=2, learning_starts=10, batch_size=16, buffer_size=100, demonstrations=1)
    model, *_ = _demo_model(cfg.replace(bc_weight=10.0, bc_weight_final=2.0))
    for left, expected in ((1.0, 10.0), (0.25, 4.0), (0.0, 2.0)):
        model._current_progress_remaining = left
        assert model.bc_weight_now() == pytest.approx(expected)


def test_demonstrations_are_saved_in_the_run_directory_and_read_back_on_resume(tmp_path, monkeypatch):
    cfg = FullConfig(
        total_timesteps=16,
        n_envs=2,
        learning_starts=4,
        batch_size=4,
        buffer_size=64,
        checkpoint_every=8,
        demonstrations=2,
        bc_pretrain_steps=5,
        hover_value_topologies=0,
    )
    run = tmp_path / "run"
    train_full(SC, cfg, seed=1, run_dir=run, progress=False)
    saved = demo.read(run / demo.DEMO_FILE, SC, demo.demonstration_seeds(1, 2), "exact3d")
    assert saved is not None and saved.seeds.tolist() == demo.demonstration_seeds(1, 2)
    np.testing.assert_array_equal(saved.sbs[0, : saved.counts[0]], topology(SC, demo.demonstration_seeds(1, 1)[0]))

    def no_labelling(*args, **kwargs):
        raise AssertionError("labelled again on resume")

    monkeypatch.setattr(demo, "label", no_labelling)
    s = train_full(SC, cfg, seed=1, run_dir=run, resume=True, progress=False, cfg_changes={"total_timesteps": 24})
    assert s["timesteps"] == 24
    # other seeds are not the saved ones: never read as if they were
    assert demo.read(run / demo.DEMO_FILE, SC, demo.demonstration_seeds(2, 2), "exact3d") is None


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"demonstrations": -1}, "demonstrations"),
        ({"demonstrations": 10**7}, "demonstrations"),
        ({"bc_weight": -0.5}, "bc_weight"),
        ({"bc_weight_final": float("nan")}, "bc_weight_final"),
        ({"bc_alpha": -1.0}, "bc_alpha"),
        ({"bc_pretrain_steps": -3}, "bc_pretrain_steps"),
        ({"demonstrations": 5, "action": "velocity", "critic": "plain", "shaping": False}, "demonstrations"),
    ],
)
def test_bad_demonstration_fields_name_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        FullConfig(**changes)
