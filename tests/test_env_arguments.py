"""Bad constructor arguments, start points, topologies and actions raise ValueError
(naming the argument and its range) or TypeError; nothing is clipped silently."""

import numpy as np
import pytest

import thzcore
from thzcore.envs import UavThzEnv, UavThzPaperEnv

BOTH = [UavThzEnv, UavThzPaperEnv]


@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(outage_samples=0), r"outage_samples = 0 is out of range"),
        (dict(geometry="flat"), r"geometry = 'flat' is out of range: allowed one of 'exact3d', 'paper'"),
        (dict(outage_method="magic"), r"outage_method = 'magic' is out of range"),
        (dict(outage_seed=-3), r"outage_seed = -3 is out of range"),
        (dict(render_mode="human"), r"render_mode = 'human' is out of range"),
        (dict(render_size=(10, 480)), r"render_size\[0\] = 10 is out of range: allowed an integer in \[64, 4096\]"),
        (
            dict(start=(75.0, 75.0, 10.0)),
            r"start = .* is out of range: allowed x, y in \[0, 150.0\] m and z in \[30.0, 130.0\] m",
        ),
        (dict(start=(-1.0, 75.0, 50.0)), r"start = .* is out of range"),
        (dict(start=(75.0, 75.0)), r"start must have shape \(3,\)"),
        (dict(start=(np.nan, 75.0, 50.0)), r"start = .* allowed finite numbers"),
    ],
)
def test_bad_common_arguments_raise_value_error(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(episode_steps=0), r"episode_steps = 0 is out of range: allowed an integer in \[1, 1000000\]"),
        (dict(topology_seed=-1), r"topology_seed = -1 is out of range"),
        (dict(sbs=np.zeros((7, 2))), r"sbs must have shape \(M, 2\) with M in \[1, 6\]"),
        (dict(sbs=np.zeros((0, 2))), r"sbs must have shape"),
        (dict(sbs=np.zeros((2, 3))), r"sbs must have shape"),
        (dict(sbs=[[10.0, 151.0]]), r"sbs is out of range: allowed coordinates in \[0, 150.0\] m"),
    ],
)
def test_bad_paper_arguments_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        UavThzPaperEnv(**kwargs)


def test_bad_full_arguments_raise_value_error():
    with pytest.raises(ValueError, match=r"horizon_changes = 0 is out of range: allowed an integer in \[1, 1000000\]"):
        UavThzEnv(horizon_changes=0)


@pytest.mark.parametrize("cls", BOTH)
def test_wrong_types_raise_type_error(cls):
    with pytest.raises(TypeError, match="scenario"):
        cls(scenario={"v_max": 3})
    with pytest.raises(TypeError, match="outage_samples"):
        cls(outage_samples=12.5)


@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize("action", [[1.5, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0]])
def test_out_of_space_actions_raise_value_error(cls, action):
    env = cls(outage_method="mc", outage_samples=8)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(action, dtype=np.float32))


def test_set_start_and_set_topology_validate():
    env = UavThzPaperEnv(outage_method="mc", outage_samples=8)
    with pytest.raises(ValueError, match="start"):
        env.set_start((75.0, 75.0, 131.0))
    with pytest.raises(ValueError, match="sbs"):
        env.set_topology(np.full((2, 2), -5.0))


@pytest.mark.parametrize("cls", BOTH)
def test_the_env_checks_against_its_own_scenario(cls):
    """A valid custom scenario is taken (the env is built) and its bounds, not the
    defaults', decide what a start point may be."""
    low = thzcore.Scenario(area_m=80.0, h_min=20.0, h_max=50.0)
    env = cls(scenario=low, start=(80.0, 0.0, 50.0), outage_method="mc", outage_samples=8)
    assert env.scenario is low
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["position"], [80.0, 0.0, 50.0])
    for start in ((81.0, 0.0, 50.0), (75.0, 75.0, 60.0), (40.0, 40.0, 19.0)):  # valid under the defaults
        with pytest.raises(ValueError, match=r"allowed x, y in \[0, 80.0\] m and z in \[20.0, 50.0\] m"):
            cls(scenario=low, start=start)


def test_scenario_validation_still_comes_from_the_core():
    with pytest.raises(ValueError, match=r"v_max = -1 is out of range: allowed \(0, 1000\] m/s"):
        thzcore.Scenario(v_max=-1.0)
