"""Pure tests of CycleSampler: a received cycle turned back into a periodic C2 sampler."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from g2p_common.cycle import CycleError, CycleSampler, arrays_from_msg
from g2p_common.names import JOINT_NAMES
from trajectory_gen.tasks import make_task

FEATURES = (1.0, 0.8, 1.2, 0.9, 1.1, 0.7, 1.0, 1.3, 0.6, 1.0)


@pytest.mark.parametrize("kind, tol", [("trot", 1e-9), ("orbit", 1e-9)])
def test_sampler_reproduces_the_task_between_points(kind, tol):
    task = make_task(kind, features=FEATURES)
    cycle = task.cycle(360)
    sampler = CycleSampler.from_msg_arrays(cycle.times_s, cycle.q, cycle.qd, cycle.qdd)
    assert sampler.period_s == pytest.approx(task.period_s, abs=1e-12)
    t = np.linspace(-7.0, 11.0, 5001)
    for got, want, scale in zip(sampler.sample(t), task.sample(t), (1.0, 10.0, 100.0), strict=True):
        assert np.abs(got - want).max() < tol * scale


def test_coarse_cycle_still_close():
    # With only 20 points per period the quintic Hermite error stays small (order h^6).
    task = make_task("trot")
    cycle = task.cycle(20)
    sampler = CycleSampler.from_msg_arrays(cycle.times_s, cycle.q, cycle.qd, cycle.qdd)
    t = np.linspace(0.0, 3.6, 3001)
    assert np.abs(sampler.sample(t)[0] - task.sample(t)[0]).max() < 1e-5


def test_arbitrary_data_is_interpolated_exactly_and_c2_across_the_wrap():
    rng = np.random.default_rng(7)
    n, period = 12, 2.5
    times = np.sort(rng.uniform(0.05, period - 0.05, n - 1))
    times = np.concatenate([[0.0], times])
    q, qd, qdd = (rng.normal(size=(n, 3)) for _ in range(3))
    sampler = CycleSampler(times, q, qd, qdd, period)
    got = sampler.sample(times)
    for a, b in zip(got, (q, qd, qdd), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-10)
    eps = 1e-9
    # At t = period the curve returns to point 0 with its velocity and acceleration.
    for a, b, tol in zip(sampler.sample(period - eps), (q[0], qd[0], qdd[0]), (1e-7, 1e-6, 1e-4), strict=True):
        np.testing.assert_allclose(a, b, atol=tol)
    # Derivatives are consistent with the positions (finite differences inside a segment).
    t = np.array([0.3 * period, 0.71 * period])
    d = 1e-5
    fd = (sampler.sample(t + d)[0] - sampler.sample(t - d)[0]) / (2 * d)
    np.testing.assert_allclose(fd, sampler.sample(t)[1], atol=1e-5)


def _msg(cycle, names=JOINT_NAMES, kind="trot"):
    points = []
    for t, q, qd, qdd in zip(cycle.times_s, cycle.q, cycle.qd, cycle.qdd, strict=True):
        ns = round(t * 1e9)
        points.append(SimpleNamespace(
            positions=list(q), velocities=list(qd), accelerations=list(qdd),
            time_from_start=SimpleNamespace(sec=ns // 10**9, nanosec=ns % 10**9)))
    return SimpleNamespace(header=SimpleNamespace(frame_id=kind), joint_names=list(names), points=points)


def test_from_msg_reorders_joints_and_reads_the_kind():
    task = make_task("orbit", features=FEATURES)
    cycle = task.cycle(240)
    perm = [3, 1, 0, 2, 7, 6, 4, 5]
    shuffled = SimpleNamespace(times_s=cycle.times_s, q=cycle.q[:, perm], qd=cycle.qd[:, perm],
                               qdd=cycle.qdd[:, perm])
    msg = _msg(shuffled, names=[JOINT_NAMES[i] for i in perm], kind="orbit")
    sampler = CycleSampler.from_msg(msg)
    assert sampler.kind == "orbit"
    np.testing.assert_allclose(sampler.sample(1.0)[0], task.sample(1.0)[0], atol=1e-8)


@pytest.mark.parametrize("mutate, match", [
    (lambda m: setattr(m, "joint_names", m.joint_names[:7]), "8 joints"),
    (lambda m: setattr(m, "joint_names", ["x", *m.joint_names[1:]]), "8 joints"),
    (lambda m: setattr(m.points[5], "velocities", [0.0] * 7), "velocities has 7"),
    (lambda m: setattr(m.points[5], "accelerations", []), "accelerations has 0"),
    (lambda m: setattr(m, "points", m.points[:1]), "at least 2"),
])
def test_malformed_messages_are_refused(mutate, match):
    msg = _msg(make_task("trot").cycle(200))
    mutate(msg)
    with pytest.raises(CycleError, match=match):
        CycleSampler.from_msg(msg)


def test_bad_arrays_are_refused():
    c = make_task("trot").cycle(200)
    with pytest.raises(CycleError, match="equally spaced"):
        times = c.times_s.copy()
        times[50] += 1e-3
        CycleSampler.from_msg_arrays(times, c.q, c.qd, c.qdd)
    with pytest.raises(CycleError, match="start at t = 0"):
        CycleSampler.from_msg_arrays(c.times_s + 0.1, c.q, c.qd, c.qdd)
    with pytest.raises(CycleError, match="NaN"):
        q = c.q.copy()
        q[3, 2] = np.nan
        CycleSampler.from_msg_arrays(c.times_s, q, c.qd, c.qdd)
    with pytest.raises(CycleError, match="shape"):
        CycleSampler.from_msg_arrays(c.times_s, c.q[:-1], c.qd, c.qdd)
    with pytest.raises(CycleError, match="must exceed"):
        CycleSampler(c.times_s, c.q, c.qd, c.qdd, period_s=float(c.times_s[-1]))
    with pytest.raises(CycleError, match="increasing"):
        times = c.times_s.copy()
        times[10] = times[9]
        CycleSampler(times, c.q, c.qd, c.qdd, period_s=3.6)
    sampler = CycleSampler.from_msg_arrays(c.times_s, c.q, c.qd, c.qdd)
    with pytest.raises(CycleError, match="finite"):
        sampler.sample(float("inf"))


def test_arrays_from_msg_shapes():
    a = arrays_from_msg(_msg(make_task("trot").cycle(200)))
    assert a.q.shape == a.qd.shape == a.qdd.shape == (200, 8)
    assert a.kind == "trot"


@pytest.mark.parametrize("kind", ["trot", "orbit"])
def test_one_time_gives_the_same_bits_as_an_array_of_times(kind):
    # sample(float) takes a shorter path than sample(array); the values must be the same to the bit.
    task = make_task(kind, features=FEATURES)
    cycle = task.cycle(360)
    sampler = CycleSampler.from_msg_arrays(cycle.times_s, cycle.q, cycle.qd, cycle.qdd)
    rng = np.random.default_rng(3)
    times = np.concatenate([rng.uniform(-20.0, 200.0, 2000), cycle.times_s, cycle.times_s + 5 * sampler.period_s,
                            [0.0, -0.0, sampler.period_s, -sampler.period_s, 1e-300]])
    many = sampler.sample(times)
    for i, t in enumerate(times):
        for one, zero_d, row in zip(sampler.sample(float(t)), sampler.sample(np.float64(t)), many, strict=True):
            assert one.shape == (len(JOINT_NAMES),)
            np.testing.assert_array_equal(one, row[i])
            np.testing.assert_array_equal(zero_d, row[i])
    with pytest.raises(CycleError, match="finite"):
        sampler.sample(float("nan"))
    with pytest.raises(CycleError, match="finite"):
        sampler.sample(float("inf"))
