"""Bad input raises a clear Python exception; nothing panics across the FFI."""

import math

import numpy as np
import pytest

import thzcore

SBS = [[10.0, 20.0], [100.0, 40.0]]
UAV = [75.0, 75.0, 60.0]


@pytest.mark.parametrize(
    "uav, sbs, match",
    [
        ([math.nan, 75.0, 60.0], SBS, "uav.*non-finite"),
        ([75.0, math.inf, 60.0], SBS, "uav.*non-finite"),
        (UAV, [[10.0, math.nan], [1.0, 2.0]], "sbs.*non-finite"),
        ([75.0, 75.0, 0.0], SBS, "altitude"),
        ([75.0, 75.0, -5.0], SBS, "altitude"),
        ([10.0, 20.0, 0.0], SBS, "altitude"),  # SBS under the UAV at zero distance
        ([75.0, 75.0], SBS, r"uav has shape \(2,\)"),
        (UAV, [10.0, 20.0], r"sbs has shape \(2,\)"),
        (UAV, [[1.0, 2.0, 3.0]], r"sbs has shape \(1, 3\)"),
        (UAV, np.zeros((0, 2)), "M_s >= 1"),
        (UAV, np.zeros((7, 2)), "at most m_u = 6"),
    ],
)
def test_bad_positions_raise_value_error(scenario, uav, sbs, match):
    with pytest.raises(ValueError, match=match):
        thzcore.outage(scenario, uav, sbs, samples=100)
    with pytest.raises(ValueError, match=match):
        thzcore.sinr(scenario, uav, sbs, [0.0], [0.0])


@pytest.mark.parametrize("samples", [0, -1, 2**40, 2**64, -(2**70)])
def test_sample_count_out_of_range(scenario, samples):
    """The core checks the count; one beyond 64 bits is out of range too, not an OverflowError."""
    with pytest.raises(ValueError, match=rf"samples = {samples} is out of range: allowed \[1, 68719476736\]"):
        thzcore.outage(scenario, UAV, SBS, samples=samples)
    with pytest.raises(ValueError, match="samples"):
        thzcore.outage_many(scenario, [UAV], SBS, samples=samples)
    with pytest.raises(ValueError, match="samples"):
        thzcore.fluctuation_samples(scenario, samples, 0)


@pytest.mark.parametrize("seed", [-1, 2**63, 2**80])
def test_seed_out_of_range(scenario, seed):
    bound = thzcore._core.MAX_SEED
    assert bound == 2**63 - 1  # seeds cross the FFI as non-negative 64-bit signed integers
    with pytest.raises(ValueError, match=rf"seed = {seed} is out of range: allowed \[0, {bound}\]"):
        thzcore.outage(scenario, UAV, SBS, samples=10, seed=seed)
    with pytest.raises(ValueError, match="seed"):
        thzcore.outage_jobs(scenario, [(UAV, SBS)], samples=10, seed=seed)


def test_wrong_types_raise_type_error(scenario):
    with pytest.raises(TypeError, match="samples"):
        thzcore.outage(scenario, UAV, SBS, samples=10.5)
    with pytest.raises(TypeError, match="uav"):
        thzcore.outage(scenario, ["a", "b", "c"], SBS)
    with pytest.raises(TypeError, match="sbs"):
        thzcore.outage(scenario, UAV, np.array([[1 + 2j, 3.0]]))
    with pytest.raises(ValueError, match="rectangular"):
        thzcore.outage(scenario, UAV, [[1.0, 2.0], [3.0]])


def test_unknown_geometry_and_method(scenario):
    with pytest.raises(ValueError, match="geometry"):
        thzcore.outage(scenario, UAV, SBS, samples=10, geometry="flat")
    with pytest.raises(ValueError, match="method"):
        thzcore.outage(scenario, UAV, SBS, samples=10, method="guess")


@pytest.mark.parametrize("n", [0, -3, 10_000])
def test_array_size_out_of_range(n):
    with pytest.raises(ValueError, match=r"n = .* out of range"):
        thzcore.g0(n)
    with pytest.raises(ValueError):
        thzcore.array_gain(n, 0.0, 0.0)


def test_non_finite_pattern_argument():
    with pytest.raises(ValueError, match="psi_x"):
        thzcore.array_gain(20, [0.0, math.nan], [0.0, 0.0])


@pytest.mark.parametrize(
    "field, value",
    [
        ("n_uav", 0),
        ("n_sbs", [20, 20, 20]),
        ("pt_w", -1.0),
        ("fc_hz", math.nan),
        ("sigma_theta_deg", -1.0),
        ("k_abs", -1e-3),
        ("bandwidth_hz", 0.0),
        ("gamma_th_db", math.inf),
        ("los_a", 0.0),
        ("nlos_loss_db", -3.0),
        ("p_out_th", 1.0),
        ("h_min", 0.0),
        ("h_max", 20.0),
        ("v_max", 0.0),
        ("a_max", -4.0),
        ("dt", 0.0),
        ("m_u", 0),
        ("m_s_min", 7),
        ("t_max", 10.0),
    ],
)
def test_scenario_field_out_of_range_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        thzcore.Scenario(**{field: value})


def test_scenario_rejects_unknown_fields_and_wrong_types():
    with pytest.raises(TypeError):
        thzcore.Scenario(colour="red")
    with pytest.raises(ValueError, match="unknown Scenario field"):
        thzcore.Scenario.from_dict({"gamma_th": 3})
    with pytest.raises(TypeError, match="m_u"):
        thzcore.Scenario(m_u=6.0)
    with pytest.raises(TypeError):
        thzcore.Scenario(fc_hz="fast")


def test_antenna_assignment_is_checked(scenario):
    with pytest.raises(ValueError, match="antennas"):
        thzcore.outage(scenario, UAV, SBS, samples=10, antennas=[0])
    with pytest.raises(ValueError, match="twice"):
        thzcore.outage(scenario, UAV, SBS, samples=10, antennas=[1, 1])
    with pytest.raises(ValueError, match="antennas"):
        thzcore.outage(scenario, UAV, SBS, samples=10, antennas=[0, 6])


def test_sinr_angle_arrays_must_match(scenario):
    with pytest.raises(ValueError, match="theta_y"):
        thzcore.sinr(scenario, UAV, SBS, [0.0, 0.1], [0.0])
    with pytest.raises(ValueError, match="theta_x"):
        thzcore.sinr(scenario, UAV, SBS, [math.inf], [0.0])
