"""The warm start's hard trust region: its radius measured from the deterministic outage
around the refined anchor, and the ball that holds the actor's actions inside it."""

import numpy as np
import pytest

import thzcore
from thzcore.evaluation import start_point, topology
from thzcore.train.trust_radius import DIRECTIONS, trust_radius

SC = thzcore.Scenario()
# a tuning topology (not one of the reproduction topologies 1-5) and its refinement's
# point from the area centre (no oracle involved)
SEED = 2003


def _quadrature(points: np.ndarray, sbs: np.ndarray) -> np.ndarray:
    return np.array([thzcore.outage(SC, p, sbs, method="quadrature").max for p in points])


@pytest.fixture(scope="module")
def measured():
    from thzcore.refine import refine

    sbs = topology(SC, SEED)
    point = refine(SC, sbs, start_point(SC)).point
    return sbs, point, trust_radius(SC, sbs, point, rise=0.02)


def test_the_outage_stays_within_the_rise_inside_the_radius_and_crosses_just_outside(measured):
    """Checked point by point with ``thzcore.outage`` itself: along every direction the
    outage at 0.1 ... 1.0 of the radius is within 2 % of the anchor's, and along the
    direction that sets the radius it is above that a tolerance (0.02 m) past it."""
    sbs, point, r = measured
    f0 = thzcore.outage(SC, point, sbs, method="quadrature").max
    assert r.outage == pytest.approx(f0, rel=1e-12)
    assert 0.05 < r.radius_m < 8.0  # a crossing was found, the ball is not degenerate
    inside = (point + r.radius_m * np.linspace(0.1, 1.0, 4)[:, None, None] * DIRECTIONS[None]).reshape(-1, 3)
    assert np.all(_quadrature(inside, sbs) <= 1.02 * f0)
    k = int(np.argmin(r.per_direction_m))
    assert r.per_direction_m[k] == r.radius_m
    past = point + (r.radius_m + 0.02 + 1e-9) * DIRECTIONS[k]
    assert _quadrature(past[None], sbs)[0] > 1.02 * f0


def test_a_larger_rise_allows_a_larger_region_and_one_no_move_can_reach_stops_at_max_m(measured):
    sbs, point, r = measured
    wider = trust_radius(SC, sbs, point, rise=0.08)
    assert np.all(wider.per_direction_m >= r.per_direction_m) and wider.radius_m > r.radius_m
    # the outage is at most 1 everywhere: a rise past 1 / P_out can never be crossed
    never = trust_radius(SC, sbs, point, rise=1.0 / r.outage, max_m=2.0)
    assert never.radius_m == 2.0 and np.all(never.per_direction_m == 2.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rise": 0.0}, "rise"),
        ({"rise": float("nan")}, "rise"),
        ({"max_m": -1.0}, "max_m"),
        ({"tol_m": 9.0}, "tol_m"),
        ({"point": [1.0, 2.0]}, "point"),
        ({"point": [-5.0, 80.0, 60.0]}, "point"),
    ],
)
def test_bad_trust_radius_inputs_are_refused(kwargs, match):
    args = {"point": [80.0, 80.0, 60.0], **kwargs}
    with pytest.raises(ValueError, match=match):
        trust_radius(SC, topology(SC, SEED), **args)


def test_the_ball_pulls_outside_actions_onto_its_edge_in_metres_and_lets_the_gradient_through():
    torch = pytest.importorskip("torch")
    from thzcore.train.warm import TrustBall

    half = np.array([80.0, 80.0, 20.0])  # metres per normalised unit: x, y, z
    ball = TrustBall([0.0, 0.5, 0.0], half, 2.0)
    raw = torch.tensor(
        [
            [0.01, 0.5, 0.0],  # 0.8 m along x: inside, unchanged
            [0.0, 0.5, 0.5],  # 10 m up: onto the edge, 2 m up (0.1 normalised)
            [0.3 / 8.0, 0.5 + 0.4 / 8.0, 0.0],  # (3, 4, 0) m: 5 m, scaled by 2 / 5
        ],
        requires_grad=True,
    )
    got = ball.project(raw)
    want = torch.tensor([[0.01, 0.5, 0.0], [0.0, 0.5, 0.1], [0.3 / 8.0 * 0.4, 0.5 + 0.4 / 8.0 * 0.4, 0.0]])
    assert torch.allclose(got, want, atol=1e-6)
    (got * torch.tensor([1.0, 2.0, 3.0])).sum().backward()
    assert torch.equal(raw.grad, torch.tensor([[1.0, 2.0, 3.0]] * 3))
    with pytest.raises(ValueError, match="radius_m"):
        TrustBall([0.0, 0.0, 0.0], half, -1.0)
    with pytest.raises(ValueError, match="half_extent_m"):
        TrustBall([0.0, 0.0, 0.0], [1.0, 0.0, 1.0], 1.0)


@pytest.mark.timeout(300)
def test_the_warm_start_hovers_inside_the_measured_ball_and_would_not_without_it():
    """A two-episode warm start: the actor is still near the pilot's raw waypoint, metres
    from the refined anchor, so only the ball brings its greedy hover point within the
    measured radius of the anchor (``rise=inf``, the warm start before the ball, leaves it
    outside)."""
    pytest.importorskip("stable_baselines3")
    from thzcore.train import warm
    from thzcore.train.config import TD3Config

    tiny = TD3Config(episodes=2, episode_steps=3, batch_size=4, buffer_size=32, outage_method="mc", outage_samples=64)
    sbs = topology(SC, SEED)
    held = warm.run_warm(SC, sbs, tiny, "default", seed=0, run_dir=None, oracle=False, progress=False)
    free = warm.run_warm(SC, sbs, tiny, "default", seed=0, run_dir=None, oracle=False, progress=False, rise=np.inf)
    assert held["trust_rise"] == 0.02 and free["trust_radius_m"] is None and free["trust_region"] is None
    np.testing.assert_allclose(held["anchor_point"], free["anchor_point"])
    direct = trust_radius(SC, sbs, held["anchor_point"], rise=0.02)
    assert held["trust_radius_m"] == pytest.approx(direct.radius_m, rel=1e-12)
    # the hover point is where the tracker brings the UAV to rest, within its 0.05 m of the waypoint
    off = [float(np.linalg.norm(np.subtract(r["hover_point"], r["anchor_point"]))) for r in (held, free)]
    assert off[0] <= direct.radius_m + 0.05 < off[1]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rise": 0.0}, "rise"),
        ({"rise": 0.02, "anchor": "pilot"}, "rise"),
        ({"rise": 0.02, "trust": 0.0}, "rise"),
    ],
)
def test_bad_warm_rises_are_refused(kwargs, match):
    pytest.importorskip("stable_baselines3")
    from thzcore.train import warm
    from thzcore.train.config import TD3Config

    with pytest.raises(ValueError, match=match):
        warm.run_warm(SC, topology(SC, SEED), TD3Config(), "default", seed=0, run_dir=None, oracle=False, **kwargs)


def test_the_critic_judges_the_flown_action_and_the_proximal_term_the_actors_own():
    """``Q1(s, P(a)) - w ||a - a0||^2`` with ``P`` the ball: for ``q1 = 3 a_x``, anchor 0,
    weight 2 and a 0.5-unit ball, the raw action (1, 0, 0) is flown at (0.5, 0, 0):
    3 * 0.5 - 2 * 1 = -0.5, and its gradient along x is 3 (straight through) - 4 a_x = -1."""
    torch = pytest.importorskip("torch")
    from thzcore.train.warm import ProximalQ, TrustBall

    def q1(obs, actions):
        return 3.0 * actions[:, :1]

    def anchor(obs):
        return torch.zeros(obs.shape[0], 3)

    ball = TrustBall([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.5)
    raw = torch.tensor([[1.0, 0.0, 0.0], [0.2, 0.1, 0.0]], requires_grad=True)
    got = ProximalQ(q1, anchor, 2.0, project=ball.project)(torch.zeros(2, 1), raw)
    # second row inside the ball: 3 * 0.2 - 2 * (0.04 + 0.01)
    assert torch.allclose(got, torch.tensor([[-0.5], [0.5]]))
    got.sum().backward()
    assert torch.allclose(raw.grad, torch.tensor([[-1.0, 0.0, 0.0], [3.0 - 0.8, -0.4, 0.0]]))
