"""The pilot without torch: its numpy forward pass equals the torch policy, its encoder does
not care about the slot order, its flight obeys the kinematic limits, and the shipped
pilot loads and flies with torch and gymnasium blocked."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import thzcore
from thzcore import pilot as pilot_mod
from thzcore.evaluation import start_point, topology
from thzcore.mission import UavState, centroid_point

SC = thzcore.Scenario()


def _observations(action: str, n: int = 64) -> np.ndarray:
    gym = pytest.importorskip("gymnasium")
    del gym
    from thzcore.envs import UavThzEnv

    env = UavThzEnv(action=action, outage_method="mc", outage_samples=64)
    obs, _ = env.reset(seed=5)
    rows = [obs]
    rng = np.random.default_rng(0)
    while len(rows) < n:
        obs, _, _, truncated, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        rows.append(obs)
        if truncated:
            obs, _ = env.reset()
    return np.array(rows)


@pytest.mark.parametrize(
    "encoder, critic, action, actor_inputs",
    [
        ("deepsets", "hover", "waypoint", "topology"),
        ("deepsets", "plain", "waypoint", "full"),
        ("flat", "plain", "acceleration", "full"),
    ],
)
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_numpy_actions_equal_the_torch_policy(tmp_path, encoder, critic, action, actor_inputs):
    torch = pytest.importorskip("torch")
    from thzcore.train.config import FullConfig
    from thzcore.train.export import export_pilot
    from thzcore.train.full import make_model, make_vec_env

    cfg = FullConfig(
        demonstrations=0,
        hover_value_topologies=0,
        action=action,
        encoder=encoder,
        critic=critic,
        actor_inputs=actor_inputs,
        shaping=action == "waypoint",
        n_envs=2,
        outage_samples=64,
        outage_method="mc",
    )
    model = make_model(make_vec_env(SC, cfg, seed=0), SC, cfg, seed=3)
    # Move the weights off their initialisation (by about a trained net's spread) so
    # every layer matters and the actions are not saturated at +-1.
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in model.policy.actor.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    path = export_pilot(model, tmp_path / "p.npz", SC, action, "exact3d", {"training": {"config": cfg.to_dict()}})
    pil = pilot_mod.load(path)
    obs = _observations(action)
    with torch.no_grad():
        expected = model.policy.actor(torch.as_tensor(obs)).numpy()
        actor = model.policy.actor.double()  # SB3's forward casts to float32: call its parts
        exact = actor.mu(actor.features_extractor(torch.as_tensor(obs, dtype=torch.float64))).numpy()
    got = pil.network.forward(obs)
    assert 0.01 < np.abs(expected).mean() < 0.99  # neither dead nor saturated
    # The torch policy (float32) and the numpy pass agree to 1e-6; in float64 both
    # compute the same formula, so they agree to round-off.
    assert np.abs(got - expected).max() < 1e-6
    assert np.abs(got - exact).max() < 1e-12
    # act() returns float32 of the same, for one observation or a batch
    np.testing.assert_allclose(pil.act(obs[3]), got[3], rtol=0, atol=1e-7)
    np.testing.assert_allclose(pil.act(obs), got, rtol=0, atol=1e-7)


def test_deepsets_pilot_ignores_the_slot_order():
    pil = pilot_mod.load()
    if pil.network.encoder != "deepsets":
        pytest.skip("the shipped pilot has no set encoder")
    rng = np.random.default_rng(1)
    g = pil.network.n_global
    obs = _observations(pil.action_mode, 8)
    perm = rng.permutation(SC.m_u)
    shuffled = obs.copy()
    slots = shuffled[:, g:].reshape(len(obs), SC.m_u, 4)
    shuffled[:, g:] = slots[:, perm].reshape(len(obs), -1)
    np.testing.assert_allclose(pil.act(shuffled), pil.act(obs), rtol=0, atol=1e-6)
    # and the slots do matter: moving one SBS changes the action
    moved = obs.copy()
    moved[:, g] += 0.2 * moved[:, g + 2]
    assert np.abs(pil.act(moved) - pil.act(obs)).max() > 1e-4


def test_fly_respects_the_kinematic_limits_and_reports_its_hover_point():
    pil = pilot_mod.load()
    sbs = topology(SC, 7)
    f = pilot_mod.fly(pil, SC, sbs, start=start_point(SC), duration_s=40)
    assert f.times[0] == 0 and f.times[-1] == pytest.approx(40.0)
    np.testing.assert_allclose(np.diff(f.times), SC.dt)
    assert len(f.positions) == len(f.velocities) == len(f.times)
    h = np.diff(f.fine_times)
    assert np.all(h > 0)
    v = np.diff(f.fine_positions, axis=0) / h[:, None]
    assert np.linalg.norm(v, axis=1).max() <= SC.v_max + 1e-6
    speed_change = np.linalg.norm(np.diff(v, axis=0), axis=1) / h[1:]
    assert speed_change.max() <= SC.a_max * (1 + 1e-6) + 1e-6
    assert np.all(f.fine_positions[:, 2] >= SC.h_min - 1e-9) and np.all(f.fine_positions[:, 2] <= SC.h_max + 1e-9)
    np.testing.assert_array_equal(f.hover_point, f.positions[-1])
    direct = thzcore.outage(SC, f.hover_point, sbs, method="quadrature")
    assert f.hover_outage == pytest.approx(direct.max, rel=1e-12)


def test_bad_flight_input_is_refused():
    pil = pilot_mod.load()
    sbs = topology(SC, 7)
    with pytest.raises(ValueError, match="start"):
        pilot_mod.fly(pil, SC, sbs, start=[75, 75, 500])
    with pytest.raises(ValueError, match="sbs"):
        pilot_mod.fly(pil, SC, np.zeros((9, 2)))
    with pytest.raises(ValueError, match="duration_s"):
        pilot_mod.fly(pil, SC, sbs, duration_s=float("nan"))
    with pytest.raises(ValueError, match="observation"):
        pil.act(np.zeros(5))
    with pytest.raises(ValueError, match="pilot"):
        pilot_mod.load("/nonexistent/pilot")


BLOCKED = textwrap.dedent(
    """
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        # The base install has numpy only: none of the train extra may load.
        def find_spec(self, name, path=None, target=None):
            top = name.split(".")[0]
            if top in ("torch", "gymnasium", "stable_baselines3", "matplotlib", "tqdm", "tensorboard"):
                raise ModuleNotFoundError(f"blocked: {name}", name=top)
            return None

    sys.meta_path.insert(0, Block())
    """
)


ZERO_SHOT_WINS = 5
"""Of the 5 topologies, where the shipped pilot alone (no refinement) hovers below the
centroid at its best altitude: all 5 (0.0783, 0.0693, 0.0740, 0.0533, 0.1159 after 45 s
against 0.0821, 0.0929, 0.0845, 0.0577, 0.1239), with its waypoint scored by the learned
hover value. Its actor alone (the pilot shipped before, without the value) won on 3 of 5
and fails here (checked with ``centroid_duel`` on that file); the plain-TD3 pilot before
it won on 2. Random actor weights and a pilot that never moves win on none."""


def centroid_duel(source: str = "default") -> list[dict[str, float]]:
    """The pilot ``source`` on topologies 1-5 from the area centre at rest, numpy only (torch
    and the rest of the train extra blocked): its zero-shot hover outage after 45 s, its
    hover with the refinement as it flies (``thz fly --refine``: the refined first
    waypoint), and the centroid at its best altitude, all by the quadrature."""
    code = BLOCKED + textwrap.dedent(
        f"""
        import json
        import numpy as np
        import thzcore, thzcore.pilot
        from thzcore.evaluation import start_point, topology
        from thzcore.mission import UavState, centroid_point
        from thzcore.refine import refine_pilot

        sc = thzcore.Scenario()
        pil = thzcore.pilot.load({source!r})
        out = []
        for seed in (1, 2, 3, 4, 5):
            sbs = topology(sc, seed)
            f = thzcore.pilot.fly(pil, sc, sbs, start=start_point(sc), duration_s=45)
            refined = refine_pilot(pil, sc, sbs, start_point(sc))
            m = sc.m_u
            slots = np.zeros((m, 2)); slots[: len(sbs)] = sbs
            active = np.zeros(m, dtype=bool); active[: len(sbs)] = True
            state = UavState(0.0, start_point(sc), np.zeros(3), slots, active, np.zeros(len(sbs)))
            c = centroid_point(sc)(state)
            base = thzcore.outage(sc, c, sbs, method="quadrature").max
            out.append(dict(zero_shot=f.hover_outage, refined=refined.outage, centroid=base))
        assert "torch" not in sys.modules and "gymnasium" not in sys.modules
        print(json.dumps(out))
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    rows: list[dict[str, float]] = json.loads(res.stdout.strip().splitlines()[-1])
    assert len(rows) == 5
    return rows


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_shipped_pilot_flies_without_torch_and_beats_the_centroid_baseline():
    """Issue 9's check on 5 fixed topologies, numpy only: the pilot as delivered (with its
    refinement) hovers below the centroid at its best altitude (the stronger of the two
    baselines) on every one; the pilot alone on ``ZERO_SHOT_WINS`` of them. Only the second
    tells pilots apart: checked with ``centroid_duel`` on mutant files, random actor
    weights and an all-zero actor (a pilot that holds the box centre) win on 0 of 5 zero-shot
    and fail here, but with the refinement they too win on 5 of 5 (the compass search
    finds the basin from anywhere on these topologies), so the first guards the refinement
    as delivered, not the pilot."""
    rows = centroid_duel()
    assert all(r["refined"] < r["centroid"] for r in rows), rows
    assert sum(r["zero_shot"] < r["centroid"] for r in rows) >= ZERO_SHOT_WINS, rows


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_thz_fly_with_the_shipped_pilot_needs_numpy_only(tmp_path):
    code = BLOCKED + textwrap.dedent(
        f"""
        import json
        from thzcore.cli import main

        code = main(["fly", "--policy", "default", "--changes", "2", "--seed", "3", "--no-oracle",
                     "--out", {str(tmp_path)!r}, "--json"])
        assert code == 0
        assert not any(m.split(".")[0] in ("torch", "gymnasium", "matplotlib") for m in sys.modules)
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["policy"] == "default" and len(summary["segments"]) == 2
    assert (tmp_path / "flight.csv").stat().st_size > 0


def test_centroid_baseline_matches_the_oracle_definition():
    """The mission's centroid-at-best-altitude point: above the centroid, and no altitude
    of the 101 it scans is better (an independent scan with the same estimator)."""
    sbs = topology(SC, 3)
    m = SC.m_u
    slots = np.zeros((m, 2))
    slots[: len(sbs)] = sbs
    active = np.zeros(m, dtype=bool)
    active[: len(sbs)] = True
    state = UavState(0.0, start_point(SC), np.zeros(3), slots, active, np.zeros(len(sbs)))
    p = centroid_point(SC)(state)
    np.testing.assert_allclose(p[:2], sbs.mean(axis=0))
    zs = np.linspace(SC.h_min, SC.h_max, 101)
    vals = [thzcore.outage(SC, [p[0], p[1], z], sbs, method="quadrature").max for z in zs]
    assert thzcore.outage(SC, p, sbs, method="quadrature").max == pytest.approx(min(vals), rel=1e-12)


def test_a_file_that_is_not_a_pilot_is_one_value_error_naming_it(tmp_path):
    meta, arrays = pilot_mod.read(pilot_mod.resolve("default"))
    np.savez(tmp_path / "no_meta.npz", w=np.zeros(3))
    (tmp_path / "text.npz").write_text("not a zip")
    nan = {k: (np.full_like(v, np.nan) if k == "mu0.weight" else v) for k, v in arrays.items()}
    pilot_mod.save(tmp_path / "nan.npz", nan, meta)
    wide = {k: (np.zeros((v.shape[0], v.shape[1] + 1), v.dtype) if k == "mu1.weight" else v) for k, v in arrays.items()}
    pilot_mod.save(tmp_path / "wide.npz", wide, meta)
    for name, needle in [
        ("no_meta.npz", "not a pilot file"),
        ("text.npz", "not a pilot file"),
        ("nan.npz", "weights mu0.weight hold NaN or inf"),
        ("wide.npz", "the weights do not chain into a pilot"),
    ]:
        with pytest.raises(ValueError, match=needle) as exc:
            pilot_mod.load(tmp_path / name)
        assert name in str(exc.value)


def test_act_refuses_an_observation_that_overflows_and_fly_wants_a_pilot():
    p = pilot_mod.load()
    with pytest.raises(ValueError, match="observation is out of range"):
        p.act(np.full(p.observation_size, 1e300))
    with pytest.raises(TypeError, match="pilot must be a Pilot"):
        pilot_mod.fly("default", thzcore.Scenario(), [[10.0, 10.0]])
