"""The vector env's batched ``info`` is gymnasium's ``_add_info`` applied copy by copy:
the same keys in the same order, the same dtypes, values and masks, autoresets included."""

import numpy as np

import thzcore
from thzcore.envs import UavThzVectorEnv

FAST = thzcore.Scenario(t_min=3.0, t_max=5.0)


def _gymnasium_way(vec, infos):
    out = {}
    for i, info in infos:
        out = vec._add_info(out, info, i)
    return out


def _assert_same(a, b, path=""):
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        if a.dtype == object:
            for u, v in zip(a.ravel(), b.ravel(), strict=True):
                _assert_same(u, v, path)
        else:
            assert a.tobytes() == b.tobytes(), path
    else:
        assert repr(a) == repr(b), path


def test_batched_infos_are_gymnasiums_add_info_copy_by_copy():
    vec = UavThzVectorEnv(3, outage_seed=1, scenario=FAST, outage_method="mc", outage_samples=64, horizon_changes=1)
    step_lists, reset_lists = vec.step_lists, vec.reset_lists
    seen = {}

    def recording(fn):
        def wrapper(*args):
            seen["out"] = fn(*args)
            return seen["out"]

        return wrapper

    vec.step_lists, vec.reset_lists = recording(step_lists), recording(reset_lists)
    _, info = vec.reset(seed=4)
    _assert_same(_gymnasium_way(vec, list(enumerate(seen["out"][1]))), info)
    rng = np.random.default_rng(0)
    endings = plain = 0
    for _ in range(40):
        _, _, _, trunc, info = vec.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
        _, _, _, _, step_infos, ended = seen["out"]
        finals = [(i, {"final_obs": o, "final_info": f}) for i, (o, f, _) in ended.items()]
        _assert_same(_gymnasium_way(vec, finals + list(enumerate(step_infos))), info)
        endings += int(trunc.sum())
        plain += not trunc.any()
    assert endings >= 3 and plain >= 10  # both ways were compared


def test_mixed_values_under_one_key_go_as_gymnasium_assigns_them():
    vec = UavThzVectorEnv(3, outage_seed=1, scenario=FAST, outage_method="mc", outage_samples=64)
    uniform = [
        {"a": 1, "b": np.zeros(2), "c": 0.5},
        {"a": 2, "b": np.ones(2), "c": 1.5},
        {"a": 3, "b": np.ones(2), "c": 2.0},
    ]
    mixed = [
        {"a": 1, "b": np.zeros(2), "c": "x", "d": {"e": 1.5}},
        {"a": 2.7, "b": np.ones(2, dtype=np.float32), "c": None, "d": {"e": 2.5, "f": True}},
        {"a": True, "b": np.array([3.0, 4.0]), "c": 1, "d": {"e": 0.5}},
    ]
    for copies in (uniform, mixed, [{"a": 1.0}, {"a": 2}, {"a": 3.0}], [{"a": 1}, {"b": 2}, {"a": 3}]):
        _assert_same(_gymnasium_way(vec, list(enumerate(copies))), vec.batch_infos({}, [dict(c) for c in copies]))
