"""The envs' batched core calls give, bit for bit, what the previous step gave: the motion in
Python, one outage result per copy, ``full_observation`` and ``_slot_info``
(``tests/env_step_reference.py``): observations, rewards, terminated/truncated, every info
key with its type, and ``last_result``, over seeded flights that cross topology changes and
episode ends."""

import dataclasses

import numpy as np
import pytest

import thzcore
from env_step_reference import ReferenceEnv, ReferenceVectorEnv
from thzcore.envs import UavThzEnv, UavThzVectorEnv

FAST = thzcore.Scenario(t_min=3.0, t_max=6.0)


def assert_same(a, b, where="value"):
    """Equal values of the same types; arrays of the same dtype and shape; dicts with the
    same keys in the same order."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} != {list(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        if a.dtype == object:  # gymnasium's batching of ragged values: compare the items
            for k, (x, y) in enumerate(zip(a.ravel(), b.ravel(), strict=True)):
                assert_same(x, y, f"{where}.flat[{k}]")
        else:
            assert a.tobytes() == b.tobytes(), f"{where}: {a} != {b}"
    elif dataclasses.is_dataclass(a):
        assert_same(dataclasses.asdict(a), dataclasses.asdict(b), where)
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def fly_both(steps: int, seed: int, **kwargs):
    new, ref = UavThzEnv(**kwargs), ReferenceEnv(**kwargs)
    assert_same(new.reset(seed=seed), ref.reset(seed=seed), "reset")
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 3)).astype(np.float32)
    ends = 0
    for k, a in enumerate(actions):
        out = new.step(a)
        assert_same(out, ref.step(a), f"step {k}")
        assert_same(new.last_result, ref.last_result, f"step {k} last_result")
        if out[3]:
            ends += 1
            assert_same(new.reset(), ref.reset(), f"reset after step {k}")
    return ends


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(scenario=FAST, horizon_changes=2),
        dict(scenario=FAST, horizon_changes=2, outage_method="mc", outage_samples=256),
        dict(scenario=FAST, horizon_changes=2, action="velocity", geometry="paper"),
        dict(scenario=FAST, horizon_changes=2, action="waypoint"),
        dict(sbs=[[5.0, 10.0], [140.0, 145.0]], horizon_steps=40, start=[149.0, 1.0, 99.0]),
    ],
    ids=["quadrature", "mc", "velocity-paper", "waypoint", "fixed-sbs-corner"],
)
def test_the_env_step_is_the_previous_step_bit_for_bit(kwargs):
    ends = fly_both(150 if kwargs.get("action") != "waypoint" else 60, 3, **kwargs)
    assert ends >= 1  # the flight crossed an episode end (and topology changes before it)


def test_the_vector_env_is_the_previous_vector_env_bit_for_bit():
    n, kw = 4, dict(scenario=FAST, horizon_changes=1)
    new, ref = UavThzVectorEnv(n, **kw), ReferenceVectorEnv(n, **kw)
    seeds = [11, 12, 13, 14]
    assert_same(new.reset_lists(seeds), ref.reset_lists(seeds), "reset")
    assert new.outage_seed == ref.outage_seed
    ends = 0
    for k, a in enumerate(np.random.default_rng(5).uniform(-1, 1, (60, n, 3)).astype(np.float32)):
        out = new.step_lists(a)
        assert_same(out, ref.step_lists(a), f"step {k}")
        ends += len(out[5])
        for i in range(n):
            assert_same(new.envs[i].last_result, ref.envs[i].last_result, f"step {k} copy {i} last_result")
    assert ends >= 4  # same-step autoresets on several copies


def test_gymnasiums_vector_step_is_the_previous_one_bit_for_bit():
    n, kw = 3, dict(scenario=FAST, horizon_changes=1, action="velocity")
    new, ref = UavThzVectorEnv(n, outage_seed=9, **kw), ReferenceVectorEnv(n, outage_seed=9, **kw)
    assert_same(new.reset(seed=4), ref.reset(seed=4), "reset")
    ends = 0
    for k, a in enumerate(np.random.default_rng(6).uniform(-1, 1, (50, n, 3)).astype(np.float32)):
        out = new.step(a)
        assert_same(out, ref.step(a), f"step {k}")
        ends += int(out[3].sum())
    assert ends >= 3  # steps with final_obs / final_info (gymnasium's own batching) and without


def test_one_core_call_per_vector_step_holds_the_autoreset_states(monkeypatch):
    import thzcore.envs.outcomes as outcomes_module

    calls = []
    real = outcomes_module._core

    class Counting:
        def __getattr__(self, name):
            return getattr(real, name)

        def env_evaluate(self, core, positions, *args):
            calls.append(len(positions))
            return real.env_evaluate(core, positions, *args)

    monkeypatch.setattr(outcomes_module, "_core", Counting())
    vec = UavThzVectorEnv(3, scenario=FAST, horizon_changes=1)
    vec.reset(seed=1)
    assert calls == [3]
    for k, a in enumerate(np.random.default_rng(2).uniform(-1, 1, (40, 3, 3)).astype(np.float32)):
        _, _, _, truncated, _ = vec.step(a)
        assert len(calls) == k + 2  # one call per step ...
        assert calls[-1] == 3 + int(truncated.sum())  # ... that also holds the autoreset states
    assert any(c > 3 for c in calls)
