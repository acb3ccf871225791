"""The learned hover value (thzcore.hover_value): its closed-form inputs equal the core's,
its structure (per link, pairwise, max over links) is invariant to the SBS order and to a
translation of the scene, numpy equals torch, a short fit learns, and the decision over
candidates finds the true argmin when the value is exact."""

import dataclasses

import numpy as np
import pytest

import thzcore
from thzcore import _core, channel
from thzcore import hover_value as hv
from thzcore.evaluation import topology

SC = thzcore.Scenario()
SNR = hv.SnrModel.of(SC)


def _points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, SC.area_m, (n, 2)), rng.uniform(SC.h_min, SC.h_max, n)])


def _random_network(
    seed: int, pair: tuple[int, ...] = (16, 16), link: tuple[int, ...] = (32, 32)
) -> hv.HoverValueNetwork:
    rng = np.random.default_rng(seed)

    def layers(widths: list[int]) -> hv.Layers:
        return tuple(
            (rng.normal(0, 1 / np.sqrt(widths[k]), (widths[k + 1], widths[k])), rng.normal(0, 0.1, widths[k + 1]))
            for k in range(len(widths) - 1)
        )

    return hv.HoverValueNetwork(SNR, layers([hv.PAIR_FEATURES, *pair]), layers([hv.OWN_FEATURES + pair[-1], *link, 1]))


def test_closed_form_inputs_equal_the_core():
    """The SNR at boresight, the SINR without fluctuation and 1 - P_LoS against the core's
    link budget and SINR (a second implementation), including a UAV straight above an SBS
    (the panel frame's e_x fallback)."""
    sbs = topology(SC, 1003)
    pts = np.vstack([_points(6, 1), [[sbs[0][0], sbs[0][1], 50.0]]])
    own, _ = hv.features(SNR, pts, sbs)
    for k, p in enumerate(pts):
        budget = channel.link_budget(SC, p, sbs)
        sinr0 = channel.sinr(SC, p, sbs, np.zeros(1), np.zeros(1))[0]
        np.testing.assert_allclose(own[k, :, 3] * 10.0, np.log(budget.snr), rtol=0, atol=1e-12)
        np.testing.assert_allclose(own[k, :, 4] * 10.0, np.log(sinr0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.exp(own[k, :, 2] * 5.0), 1.0 - budget.p_los, rtol=1e-12, atol=0)


def test_value_is_the_max_of_per_link_values_and_ignores_the_sbs_order():
    net = _random_network(0)
    sbs = topology(SC, 1001)
    assert len(sbs) >= 4
    pts = _points(9, 2)
    per = net.per_link(pts, sbs)
    np.testing.assert_array_equal(net.network(pts, sbs), per.max(axis=1))
    perm = np.random.default_rng(3).permutation(len(sbs))
    assert not np.array_equal(perm, np.arange(len(sbs)))
    np.testing.assert_allclose(net.per_link(pts, sbs[perm]), per[:, perm], rtol=0, atol=1e-12)
    # a translation of the whole scene changes nothing (the outage does not either)
    shift = np.array([7.5, -3.25])
    moved = pts.copy()
    moved[:, :2] += shift
    np.testing.assert_allclose(net.per_link(moved, sbs + shift), per, rtol=0, atol=1e-9)
    # one link's prediction sees the others: moving SBS 1 changes link 0's value
    other = sbs.copy()
    other[1] += 10.0
    assert np.abs(net.per_link(pts, other)[:, 0] - per[:, 0]).max() > 1e-3


def test_numpy_value_equals_torch():
    torch = pytest.importorskip("torch")
    from thzcore.train.value_fit import TorchHoverValue, to_numpy

    torch.manual_seed(1)
    model = TorchHoverValue(SNR, (16, 16), (32, 32))
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():  # off the initialisation, so every layer matters
        for p in model.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=gen))
    net = to_numpy(model)
    sbs = topology(SC, 1002)
    pts = _points(11, 4)
    m = SC.m_u
    slots = np.zeros((len(pts), m, 2))
    slots[:, : len(sbs)] = sbs
    mask = np.zeros((len(pts), m))
    mask[:, : len(sbs)] = 1.0
    with torch.no_grad():
        single = model.per_link(
            torch.as_tensor(pts, dtype=torch.float32),
            torch.as_tensor(slots, dtype=torch.float32),
            torch.as_tensor(mask, dtype=torch.float32),
        ).numpy()[:, : len(sbs)]
        double = model.double().per_link(torch.as_tensor(pts), torch.as_tensor(slots), torch.as_tensor(mask)).numpy()
    got = net.per_link(pts, sbs)
    assert np.abs(got).mean() > 0.05
    np.testing.assert_allclose(got, double[:, : len(sbs)], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got, single, rtol=0, atol=1e-5 * max(1.0, np.abs(got).max()))
    # padded slots never win the max
    assert np.all(np.isinf(double[:, len(sbs) :]))


@pytest.mark.timeout(300)
def test_a_short_fit_improves_the_value_on_unseen_topologies():
    """A few hundred Adam steps on 24 training topologies lower the RMS error of the log
    network outage on 6 other topologies (the core's quadrature at rtol 1e-2) well below
    the untrained value's."""
    torch = pytest.importorskip("torch")
    from thzcore.train import hover_data, value_fit

    train = hover_data.generate(SC, 0, 24, spread=8, focus=8)
    held = hover_data.generate(SC, 1, 6, spread=8, focus=8)
    assert set(train.seeds.tolist()).isdisjoint(held.seeds.tolist())
    assert min(train.seeds.tolist() + held.seeds.tolist()) >= 2 * 10**9
    torch.set_num_threads(1)
    untrained, _ = value_fit.fit(train, SNR, seed=0, steps=0, pair=(16,), link=(32, 32))
    fitted, losses = value_fit.fit(train, SNR, seed=0, steps=400, pair=(16,), link=(32, 32), batch_size=128)
    before = value_fit.evaluate(untrained, held, SC.area_m)
    after = value_fit.evaluate(fitted, held, SC.area_m)
    assert np.mean(losses[-50:]) < 0.5 * np.mean(losses[:50])
    assert after < 0.5 * before, (before, after)


@dataclasses.dataclass(frozen=True)
class _ExactValue:
    """A closed-form value with two basins: a shallow one at ``shallow`` and the deeper,
    true argmin at ``deep`` (log outage -2 and -3 at their bottoms)."""

    snr: hv.SnrModel
    shallow: np.ndarray
    deep: np.ndarray

    def network(self, points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
        p = np.asarray(points)
        a = -2.0 + np.sum(((p - self.shallow) / 10.0) ** 2, axis=1)
        b = -3.0 + np.sum(((p - self.deep) / 12.0) ** 2, axis=1)
        return np.minimum(a, b)


def test_the_decision_finds_the_true_argmin_of_an_exact_value():
    """With the actor's waypoint in the shallow basin, the candidates find the deep one and
    the polish lands on its bottom (within the last half-width, 0.5 m, per axis)."""
    sbs = topology(SC, 1004)
    deep = np.array([101.3, 38.7, 83.1])  # on no candidate grid
    value = _ExactValue(SNR, shallow=np.array([40.0, 110.0, 55.0]), deep=deep)
    got = hv.best_candidate(value, sbs, extra=np.array([[41.0, 109.0, 56.0]]))  # type: ignore[arg-type]
    assert np.all(np.abs(got - deep) <= 0.5 + 1e-9), got
    # the polish is what gets it there: without it the best candidate is metres off
    coarse = hv.best_candidate(value, sbs, extra=np.array([[41.0, 109.0, 56.0]]), steps_m=())  # type: ignore[arg-type]
    assert np.linalg.norm(coarse - deep) > 2.0
    # inside the box: a single basin below the lowest altitude is met at the box's floor
    low = np.array([93.0, 57.0, 20.0])
    outside = _ExactValue(SNR, shallow=low, deep=low)
    edge = hv.best_candidate(outside, sbs)  # type: ignore[arg-type]
    assert edge[2] == SC.h_min and abs(edge[0] - low[0]) <= 0.5 and abs(edge[1] - low[1]) <= 0.5, edge


def _observation(sbs: np.ndarray, position: list[float]) -> np.ndarray:
    from thzcore.observation import full_observation

    slots = np.zeros((SC.m_u, 2))
    slots[: len(sbs)] = sbs
    active = np.zeros(SC.m_u, dtype=bool)
    active[: len(sbs)] = True
    pos = np.array(position)
    return full_observation(SC, pos, np.zeros(3), slots, active, np.full(len(sbs), 0.1), pos)


def test_a_pilot_deals_a_decision_out_over_its_first_calls_and_then_keeps_the_answer():
    """The value-scored waypoint of a topology-only pilot is a function of the SBSs. A new
    topology's decision is dealt out over the first ``act`` calls (``FIRST_DECISION_POINTS``,
    then ``DECISION_POINTS`` each): the second flies the best candidate (the Python loop
    without the polish: a second implementation), the call that ends the decision the
    one-shot decision, and so does
    any UAV position after that. Topologies interleaved (a vector env) each go their own
    way; ``anytime=False`` decides at once."""
    pytest.importorskip("torch")
    from thzcore import pilot as pilot_mod
    from thzcore.observation import normalised_position

    base = pilot_mod.load()
    value = _random_network(5)
    pil = dataclasses.replace(base, value=value)
    one, two = topology(SC, 1005), topology(SC, 1006)
    obs = {1005: _observation(one, [75.0, 75.0, 80.0]), 1006: _observation(two, [75.0, 75.0, 80.0])}

    def expected(sbs: np.ndarray, seed: int, steps: tuple[float, ...]) -> np.ndarray:
        extra = _actor_point(base, obs[seed])[None, :]
        return normalised_position(SC, hv.best_candidate_loop(value, np.round(sbs, 3), extra=extra, steps_m=steps))

    got: dict[int, list[np.ndarray]] = {1005: [], 1006: []}
    for _ in range(6):
        for seed in got:
            got[seed].append(pil.act(obs[seed]))
    for seed, sbs in ((1005, one), (1006, two)):
        acts = got[seed]
        final = expected(sbs, seed, hv.POLISH_STEPS_M)
        # the same points dealt out by hand: once a stage has ended, the call flies the
        # loop's point with the widths done; from the call that ends the decision, the final
        d = hv.decision(value, np.round(sbs, 3), extra=_actor_point(base, obs[seed])[None, :])
        ends = 0
        for k, act in enumerate(acts):
            d.step(pilot_mod.FIRST_DECISION_POINTS if k == 0 else pilot_mod.DECISION_POINTS)
            if d.stages_done >= 1:
                np.testing.assert_allclose(act, expected(sbs, seed, hv.POLISH_STEPS_M[: d.stages_done - 1]), atol=1e-6)
                ends += 1
            if not d.done:
                assert not np.allclose(act, final, atol=1e-6), (seed, k)
        assert d.done and ends >= 4
        assert d.points_scored > pilot_mod.FIRST_DECISION_POINTS + 2 * pilot_mod.DECISION_POINTS  # >= 4 calls
        np.testing.assert_allclose(acts[-1], final, atol=1e-6)
    assert len({a.tobytes() for a in got[1005]}) > 2  # the polish moved the waypoint, call by call
    np.testing.assert_array_equal(pil.act(_observation(one, [20.0, 130.0, 40.0])), got[1005][-1])
    assert np.abs(got[1005][-1] - got[1006][-1]).max() > 1e-3
    # decided at once: the same answer on the first call; forget() starts afresh
    pil.forget()
    np.testing.assert_array_equal(pil.act(obs[1005], anytime=False), got[1005][-1])
    pil.forget()
    np.testing.assert_array_equal(pil.act(obs[1005]), got[1005][0])
    # an SBS 4 mm off (its mm rounding flips as the UAV moves) is the same topology: its
    # decision goes on; 5 cm off is another topology, whose decision starts afresh
    nudged = one.copy()
    nudged[0, 0] += 0.004
    np.testing.assert_array_equal(pil.act(_observation(nudged, [60.0, 90.0, 70.0])), got[1005][1])
    moved = one.copy()
    moved[0, 0] += 0.05
    first = pil.act(_observation(moved, [75.0, 75.0, 80.0]))
    pil.forget()
    assert pil.act(_observation(moved, [75.0, 75.0, 80.0])).tobytes() == first.tobytes()


def test_a_decision_dealt_out_in_points_ends_at_the_one_shot_bits():
    """``decision(...).step(points)`` scores at most ``points`` more points a call: when a
    stage has just ended its point is the Python loop's with the half-widths done so far
    (a second implementation), to the last bit; at the end it is the one-shot
    ``best_candidate``'s, however the points were dealt out; ``finish`` from midway is the
    same, and a finished decision does nothing more."""
    from thzcore import pilot as pilot_mod
    from thzcore.evaluation import start_point

    shipped = pilot_mod.load().value
    assert shipped is not None
    cases = [(shipped, seed, hv.POLISH_STARTS, hv.POLISH_STEPS_M, 160) for seed in range(1000, 1004)]
    cases += [(shipped, 1004, hv.POLISH_STARTS, hv.POLISH_STEPS_M, 1), (shipped, 1005, 3, hv.POLISH_STEPS_M, 77)]
    cases += [(_random_network(seed), seed, 1 + seed % 4, (6.0, 3.0, 0.0, 1.5), 10 + 40 * seed) for seed in range(4)]
    for value, seed, starts, steps, points in cases:
        sbs = topology(SC, seed) if seed >= 1000 else _draws(seed)[1]
        extra = start_point(SC)[None, :]
        d = hv.decision(value, sbs, extra=extra, starts=starts, steps_m=steps)
        assert (d.stages, d.stages_done, d.points_scored, d.done) == (1 + len(steps), 0, 0, False)
        ends = 0
        while not d.done:
            before, stages = d.points_scored, d.stages_done
            got = d.step(points)
            assert 0 < d.points_scored - before <= points or d.done, (seed, points)
            if d.stages_done > stages:
                ref = hv.best_candidate_loop(value, sbs, extra=extra, starts=starts, steps_m=steps[: d.stages_done - 1])
                assert got.tolist() == ref.tolist(), (seed, points, d.stages_done)
                ends += 1
        assert ends >= 1 and d.stages_done == d.stages
        assert d.step(points).tolist() == got.tolist() and d.points_scored == d.points_scored
        assert got.tolist() == hv.best_candidate(value, sbs, extra=extra, starts=starts, steps_m=steps).tolist()
        half = hv.decision(value, sbs, extra=extra, starts=starts, steps_m=steps)
        half.step(points)
        assert half.finish().tolist() == got.tolist() and half.done
    with pytest.raises(ValueError, match="points"):
        hv.decision(shipped, topology(SC, 1000)).step(0)


def _actor_point(pil: "object", obs: np.ndarray) -> np.ndarray:
    from thzcore.observation import position_from_normalised

    return position_from_normalised(SC, pil.actor_act(obs).astype(np.float64))  # type: ignore[attr-defined]


def test_the_value_data_resumes_after_an_interruption_to_the_same_numbers(tmp_path, monkeypatch):
    """Interrupted after 2 of 5 topologies (saved every 2), the data generation resumes from
    its file in the run directory and ends with the same arrays as a run without a stop."""
    from thzcore.train import hover_data

    whole = hover_data.generate(SC, 0, 5, spread=3, focus=2)
    monkeypatch.setattr(hover_data, "SAVE_EVERY", 2)
    real = hover_data.topology_points
    calls = {"n": 0}

    def stopping(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(hover_data, "topology_points", stopping)
    with pytest.raises(KeyboardInterrupt):
        hover_data.generate(SC, 0, 5, spread=3, focus=2, run_dir=tmp_path)
    monkeypatch.setattr(hover_data, "topology_points", real)
    with np.load(tmp_path / hover_data.DATA_FILE) as z:
        assert len(z["seeds"]) == 2
    resumed = hover_data.generate(SC, 0, 5, spread=3, focus=2, run_dir=tmp_path)
    for f in dataclasses.fields(whole):
        np.testing.assert_array_equal(getattr(resumed, f.name), getattr(whole, f.name))
    assert len(whole) == 5 * (3 * 3 + 2) and np.all(whole.per_link[:, :3] > 0)
    # other settings do not read that file
    other = hover_data.generate(SC, 0, 2, spread=2, focus=2, run_dir=tmp_path)
    assert len(other) == 2 * (3 * 2 + 2)


def test_a_pilot_file_with_a_broken_value_is_refused(tmp_path):
    from thzcore import pilot as pilot_mod

    meta, arrays = pilot_mod.read(pilot_mod.resolve("default"))
    assert meta["hover_value"]["pair_layers"] == 2
    meta.pop("format")
    arrays["value/link0.weight"] = arrays["value/link0.weight"][:, :-1]  # one input short
    path = pilot_mod.save(tmp_path / "p.npz", arrays, meta)
    with pytest.raises(ValueError, match="hover value"):
        pilot_mod.load(path)
    # the shipped pilot has its value, and scores with it
    assert pilot_mod.load().value is not None


def test_the_hover_value_needs_the_waypoint_action():
    from thzcore.train.config import FullConfig

    with pytest.raises(ValueError, match="hover_value_topologies = 1000 is out of range with action = 'velocity'"):
        FullConfig(action="velocity", critic="plain", shaping=False, demonstrations=0)
    assert (
        FullConfig(
            action="velocity",
            critic="plain",
            shaping=False,
            demonstrations=0,
            hover_value_topologies=0,
            actor_inputs="full",
        ).hover_value_topologies
        == 0
    )


def _draws(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random SBSs (1-6 of them) and hover points: inside the box, on its edges and
    corners (both altitudes), and straight above an SBS (the panel frame's e_x fallback)."""
    rng = np.random.default_rng(seed)
    m = 1 + seed % 6
    sbs = rng.uniform(0, SC.area_m, (m, 2))
    pts = np.vstack(
        [
            _points(12, seed + 100),
            [[sbs[0][0], sbs[0][1], rng.uniform(SC.h_min, SC.h_max)]],
            [[x, y, z] for x in (0.0, SC.area_m) for y in (0.0, SC.area_m) for z in (SC.h_min, SC.h_max)],
        ]
    )
    return pts, sbs


@pytest.mark.parametrize("seed", range(12))
def test_the_rust_forward_pass_equals_numpy(seed):
    """The Rust value (``thzcore._core.HoverValue``) against the numpy reference, a second
    implementation of the same formulas: per link and the max, to round-off, for a random
    network and for the shipped pilot's."""
    from thzcore import pilot as pilot_mod

    pts, sbs = _draws(seed)
    shipped = pilot_mod.load().value
    assert shipped is not None
    for net in (_random_network(seed), shipped):
        ref = net.per_link_numpy(pts, sbs)
        np.testing.assert_allclose(net.per_link(pts, sbs), ref, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(net.network(pts, sbs), ref.max(axis=1), rtol=1e-11, atol=1e-12)


def test_the_rust_value_without_pair_layers_equals_numpy():
    net = _random_network(7)
    own_only = hv.HoverValueNetwork(SNR, (), ((net.link[0][0][:, : hv.OWN_FEATURES], net.link[0][1]), *net.link[1:]))
    pts, sbs = _draws(4)
    np.testing.assert_allclose(own_only.per_link(pts, sbs), own_only.per_link_numpy(pts, sbs), rtol=1e-11, atol=1e-12)


def test_the_decision_on_the_held_out_topologies_is_the_numpy_one():
    """The shipped pilot's decision with the Rust value is the numpy decision, on the 50
    held-out topologies (the waypoint, to 1e-9 m)."""
    from thzcore import pilot as pilot_mod
    from thzcore.evaluation import start_point

    value = pilot_mod.load().value
    assert value is not None
    for seed in range(1000, 1050):
        sbs = topology(SC, seed)
        extra = start_point(SC)[None, :]
        new = hv.best_candidate(value, sbs, extra=extra)
        old = hv.best_candidate(hv.NumpyReference(value), sbs, extra=extra)
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-9, err_msg=f"topology {seed}")


def test_bad_input_to_the_rust_value_is_a_value_error_naming_the_field():
    net = _random_network(1)
    sbs = topology(SC, 1001)
    with pytest.raises(ValueError, match="points"):
        net.network(np.zeros((3, 2)), sbs)
    with pytest.raises(ValueError, match="sbs"):
        net.network(_points(2, 1), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="sbs"):
        net.network(_points(2, 1), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="sbs"):
        net.network(_points(2, 1), np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="points"):
        net.per_link(np.array([[1.0, 2.0, np.inf]]), sbs)
    with pytest.raises(ValueError, match=r"points\[:, 2\] \(altitude"):
        net.network(np.array([[1.0, 2.0, 0.0]]), sbs)
    with pytest.raises(ValueError, match=r"link\[0\]\.weight"):
        hv.HoverValueNetwork(SNR, net.pair, ((net.link[0][0][:, :-1], net.link[0][1]), *net.link[1:]))
    with pytest.raises(ValueError, match=r"pair\[1\]\.bias"):
        hv.HoverValueNetwork(SNR, (net.pair[0], (net.pair[1][0], net.pair[1][1][:-1])), net.link)


def test_the_rust_decision_is_the_loop_over_the_same_value():
    """``best_candidate`` with a network runs the whole decision in one Rust call; the
    Python loop (``best_candidate_loop``) over the same Rust value is a second
    implementation of the same steps: the same waypoint to the last bit, for the shipped
    value and a random one, with and without the caller's point, for other polish
    settings and for SBSs whose candidates clip to the box."""
    from thzcore import pilot as pilot_mod
    from thzcore.evaluation import start_point

    shipped = pilot_mod.load().value
    assert shipped is not None
    cases = [(shipped, seed, hv.POLISH_STARTS, hv.POLISH_STEPS_M) for seed in range(1000, 1012)]
    cases += [(_random_network(seed), seed, 1 + seed % 4, (6.0, 3.0, 0.0, 1.5)) for seed in range(6)]
    for value, seed, starts, steps in cases:
        sbs = topology(SC, seed) if seed >= 1000 else _draws(seed)[1]
        for extra in (start_point(SC)[None, :], np.array([[-5.0, 200.0, 10.0], [75.0, 75.0, 300.0]]), None):
            new = hv.best_candidate(value, sbs, extra=extra, starts=starts, steps_m=steps)
            old = hv.best_candidate_loop(value, sbs, extra=extra, starts=starts, steps_m=steps)
            assert new.tolist() == old.tolist(), (seed, starts, extra)


def test_the_rust_candidates_are_the_numpy_ones():
    box = (SC.area_m, SC.h_min, SC.h_max)
    for seed in range(8):
        sbs = _draws(seed)[1]
        for altitudes in (hv.ALTITUDES, (10.0, 200.0, 64.5)):
            got = _core.hover_candidates(
                sbs, area_m=box[0], h_min=box[1], h_max=box[2], grid_xy=hv.GRID_XY, altitudes=list(altitudes)
            )
            saved = hv.ALTITUDES
            try:
                hv.ALTITUDES = altitudes  # type: ignore[misc]
                want = hv.fixed_candidates(box, sbs)
            finally:
                hv.ALTITUDES = saved  # type: ignore[misc]
            assert got.shape == want.shape and got.tobytes() == want.tobytes(), seed


def test_bad_input_to_the_rust_decision_is_a_value_error_naming_the_field():
    net = _random_network(2)
    sbs = topology(SC, 1001)
    ok = dict(
        area_m=SC.area_m,
        h_min=SC.h_min,
        h_max=SC.h_max,
        grid_xy=4,
        altitudes=[50.0],
        starts=2,
        steps_m=[1.0],
    )
    extra = np.array([[10.0, 10.0, 50.0]])
    assert net.core.best_candidate(sbs, extra, **ok).shape == (3,)
    for field, bad in (
        ("h_min", 0.0),
        ("h_max", 10.0),
        ("starts", 0),
        ("grid_xy", -1),
        ("steps_m", [float("nan")]),
        ("altitudes", [float("inf")]),
    ):
        with pytest.raises(ValueError, match=field):
            net.core.best_candidate(sbs, extra, **{**ok, field: bad})
    with pytest.raises(ValueError, match="extra"):
        net.core.best_candidate(sbs, np.array([[np.nan, 1.0, 50.0]]), **ok)
    with pytest.raises(ValueError, match="extra"):
        net.core.best_candidate(sbs, np.zeros((1, 2)), **ok)
    with pytest.raises(ValueError, match="sbs"):
        net.core.best_candidate(np.zeros((0, 2)), extra, **ok)


def test_a_points_value_does_not_depend_on_the_batch_it_falls_in():
    """The Rust value runs points in batches and rows in blocks: each point's values are
    the same bits alone, in a partial batch and in a long one (what the decision's reuse
    of a point's value relies on)."""
    net = _random_network(3)
    for seed in (1, 3, 5):
        pts, sbs = _draws(seed)
        pts = np.vstack([pts, pts[::-1]])
        together = net.per_link(pts, sbs)
        alone = np.vstack([net.per_link(p[None, :], sbs) for p in pts])
        partial = net.per_link(pts[:5], sbs)
        assert together.tobytes() == alone.tobytes() and partial.tobytes() == together[:5].tobytes(), seed
