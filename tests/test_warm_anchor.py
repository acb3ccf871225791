"""The warm start's trust region is centred on the pilot as it flies, with its refinement:
the refined hover point of the run's topology, not the pilot's raw action."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore import pilot as pilot_mod
from thzcore.evaluation import start_point, topology
from thzcore.observation import normalised_position, position_from_normalised
from thzcore.optimum import _compass_search, _Objective
from thzcore.train import warm
from thzcore.train.config import TD3Config

SC = thzcore.Scenario()
TINY = TD3Config(episodes=2, episode_steps=3, batch_size=4, buffer_size=32, outage_method="mc", outage_samples=64)


def _refined_first_waypoint(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The shipped pilot's first waypoint on topology ``seed`` from the centre at rest, and
    the compass search's point from it: built here from the observation and the search
    themselves, not through ``thzcore.refine``."""
    from thzcore.observation import full_observation

    pil = pilot_mod.load("default")
    sbs = topology(SC, seed)
    start = start_point(SC)
    slots = np.zeros((SC.m_u, 2))
    slots[: len(sbs)] = sbs
    active = np.zeros(SC.m_u, dtype=bool)
    active[: len(sbs)] = True
    per_link = pilot_mod._observed(SC, start, sbs, np.arange(len(sbs)), pil.geometry)
    obs = full_observation(SC, start, np.zeros(3), slots, active, per_link, start.copy())
    # the decision run to its end at once: the waypoint its first calls converge to
    first = position_from_normalised(SC, np.clip(pil.act(obs, anytime=False).astype(np.float64), -1, 1))
    lo, hi = np.array([0.0, 0.0, SC.h_min]), np.array([SC.area_m, SC.area_m, SC.h_max])
    objective = _Objective(SC, sbs, 1, 0, pil.geometry, False, method="quadrature")
    ends, _, _ = _compass_search(
        objective, first[None, :], objective(first[None, :]), np.full(3, 4.0), lo, hi, 0.25, 40
    )
    return first, ends[0]


@pytest.mark.timeout(300)
def test_the_default_warm_start_is_anchored_at_the_refined_hover_point(monkeypatch, tmp_path):
    """``run_warm`` with its defaults hands the proximal term the refined hover point
    (normalised), several metres from the pilot's raw first waypoint on topology 4: an
    anchor at the raw pilot (the earlier warm start) fails here."""
    first, refined = _refined_first_waypoint(4)
    assert np.linalg.norm(refined - first) > 2.0  # the two anchors are told apart
    seen: list[object] = []
    real = warm.anchor_to_pilot

    def spy(model: object, weight: float, action: object = None) -> None:
        seen.append(action)
        real(model, weight, action)

    monkeypatch.setattr(warm, "anchor_to_pilot", spy)
    r = warm.run_warm(SC, topology(SC, 4), TINY, "default", seed=0, run_dir=tmp_path, oracle=False, progress=False)
    assert len(seen) == 1 and seen[0] is not None
    np.testing.assert_allclose(np.asarray(seen[0]), normalised_position(SC, refined), atol=1e-12)
    np.testing.assert_allclose(r["anchor_point"], refined, atol=1e-9)
    assert r["anchor"] == "refined"
    got = thzcore.outage(SC, refined, topology(SC, 4), method="quadrature").max
    assert r["anchor_outage"] == pytest.approx(got, rel=1e-9)


def test_the_refined_anchor_penalises_the_raw_pilot_action_and_not_its_own_point():
    """The actor's objective with the refined anchor: the critic itself at the anchor, the
    critic minus ``trust * ||a - a_ref||^2`` (computed here) at the pilot's own action."""
    import torch

    cfg = TINY
    first, refined = _refined_first_waypoint(4)
    pilot_cfg = warm._pilot_config(pilot_mod.read(pilot_mod.resolve("default"))[0])
    env = warm.make_warm_env(SC, topology(SC, 4), start_point(SC), cfg, pilot_cfg)
    a_ref = normalised_position(SC, refined)
    plain, _ = warm.warm_model(env, SC, cfg, "default", 0, None, trust=0.0)
    model, _ = warm.warm_model(env, SC, cfg, "default", 0, None, trust=7.0, anchor_action=a_ref)
    obs = torch.as_tensor(env.reset(), dtype=torch.float32)
    with torch.no_grad():
        a_pilot = model.policy.actor(obs)
        at_ref = torch.as_tensor(a_ref, dtype=torch.float32)[None, :]
        q = plain.policy.critic.q1_forward
        qa = model.policy.critic.q1_forward
        assert torch.allclose(qa(obs, at_ref), q(obs, at_ref))
        penalty = 7.0 * float(((a_pilot.numpy()[0] - a_ref) ** 2).sum())
        assert penalty > 7.0 * 1e-3
        assert float(q(obs, a_pilot) - qa(obs, a_pilot)) == pytest.approx(penalty, rel=1e-5)


def test_bad_anchors_are_refused():
    with pytest.raises(ValueError, match="anchor"):
        warm.run_warm(SC, topology(SC, 1), TINY, "default", seed=0, run_dir=None, oracle=False, anchor="centroid")
    with pytest.raises(ValueError, match="anchor action"):
        warm.FixedAction([0.0, 2.0, 0.0])
