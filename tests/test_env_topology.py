"""docs/model.md#network-dynamics: the change process draws its times and sizes in the stated ranges, and
the env applies each change at its drawn time."""

import numpy as np
import pytest

import thzcore
from thzcore.envs import TopologyProcess, UavThzEnv

SC = thzcore.Scenario()


def test_change_takes_effect_at_the_first_step_at_or_after_the_drawn_time():
    env = UavThzEnv(outage_method="mc", outage_samples=8, horizon_changes=4)
    _, info = env.reset(seed=21)
    due = info["next_change_s"]
    assert SC.t_min <= due <= SC.t_max
    seen = 0
    for _ in range(400):
        _, _, _, truncated, info = env.step(env.action_space.sample())
        t = info["time_s"]
        if info["changed"]:
            seen += 1
            # first control instant at or after the due time
            assert due <= t < due + SC.dt
            assert env.topology.changes[-1].time_s == due
            new_due = info["next_change_s"]
            assert SC.t_min <= new_due - due <= SC.t_max  # drawn from the due time
            due = new_due
        else:
            assert t < due
        assert info["topology_changes"] == seen
        assert info["time_to_change_s"] == pytest.approx(due - t)
        assert SC.m_s_min <= info["n_sbs"] <= SC.m_u
        assert info["active_mask"].sum() == info["n_sbs"]
        if truncated:
            break
    assert seen == 4 and truncated  # truncated exactly at the horizon_changes-th change


def test_change_sizes_stay_in_spec_ranges_and_survivors_keep_slot_and_position():
    sc = SC.replace(t_min=1.0, t_max=1.0)
    rng = np.random.default_rng(1)
    seen_md, seen_mc = set(), set()
    for _trial in range(40):
        proc = TopologyProcess(sc, rng)
        for k in range(1, 30):
            before_active = proc.active.copy()
            before_pos = proc.positions.copy()
            m_s = int(before_active.sum())
            (change,) = proc.advance_to(float(k))
            m_d, m_c = len(change.disconnected), len(change.connected)
            assert 0 <= m_d <= min(sc.m_d_max, m_s - sc.m_s_min)
            kept = m_s - m_d
            assert max(0, sc.m_s_min - kept) <= m_c <= sc.m_u - kept
            assert change.n_active == kept + m_c == proc.n_active
            assert sc.m_s_min <= proc.n_active <= sc.m_u
            survivors = before_active.copy()
            survivors[list(change.disconnected)] = False
            assert proc.active[survivors].all()
            np.testing.assert_array_equal(proc.positions[survivors], before_pos[survivors])
            assert not set(change.connected) & set(np.flatnonzero(survivors))  # new SBSs take free slots
            assert np.all((proc.positions >= 0.0) & (proc.positions <= sc.area_m))
            seen_md.add(m_d)
            seen_mc.add(m_c)
    assert seen_md == set(range(0, sc.m_d_max + 1))
    assert seen_mc == set(range(0, sc.m_u - sc.m_s_min + 1))


def test_initial_number_of_sbs_is_uniform_over_m_s_min_to_m_u():
    rng = np.random.default_rng(4)
    n = 4000
    counts = np.bincount([TopologyProcess(SC, rng).n_active for _ in range(n)], minlength=SC.m_u + 1)
    values = range(SC.m_s_min, SC.m_u + 1)
    assert counts[: SC.m_s_min].sum() == 0
    p = 1.0 / len(values)
    sigma = np.sqrt(n * p * (1 - p))
    for m in values:
        assert abs(counts[m] - n * p) < 5 * sigma


def test_change_intervals_are_uniform_between_t_min_and_t_max():
    proc = TopologyProcess(SC, np.random.default_rng(8))
    proc.advance_to(50_000.0)
    times = np.array([0.0] + [c.time_s for c in proc.changes])
    gaps = np.diff(times)
    assert gaps.min() >= SC.t_min and gaps.max() <= SC.t_max
    # U[a, b]: mean (a + b) / 2, std (b - a) / sqrt(12)
    se = (SC.t_max - SC.t_min) / np.sqrt(12.0) / np.sqrt(len(gaps))
    assert abs(gaps.mean() - 0.5 * (SC.t_min + SC.t_max)) < 5 * se
    assert gaps.std() == pytest.approx((SC.t_max - SC.t_min) / np.sqrt(12.0), rel=0.05)


def test_several_changes_due_within_one_step_are_all_applied():
    sc = SC.replace(t_min=0.3, t_max=0.4)
    env = UavThzEnv(sc, outage_method="mc", outage_samples=8, horizon_changes=100)
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["topology_changes"] >= 2  # dt = 1 s holds at least two 0.4 s gaps
    assert all(c.time_s <= 1.0 for c in env.topology.changes)
