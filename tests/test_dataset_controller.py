"""Units of the locomotion stack: commands, gait, swing, MPC, WBC, quality measures."""

import numpy as np
import pytest

from stages.dataset.commands import CommandParams, command_at, command_schedule
from stages.dataset.gait import SWING_TABLE, GaitParams, TrotGait
from stages.dataset.quality import settled_mask, summarise, trajectory_sums
from stages.dataset.swing import raibert_foothold, smoothstep, swing_point
from stages.robot import constants as C

# ---------------------------------------------------------------------------------------------- commands


def test_command_schedule_follows_table_a1():
    p = CommandParams()
    first = np.array([0.1, -0.2, 0.3, 0.3])
    cmds, interp = command_schedule(np.random.default_rng(3), 400.0, p, initial=first)
    assert cmds.shape == (4001, 4) and interp.shape == (4001,)
    assert np.all(np.abs(cmds[:, :2]) <= 0.35) and np.all(np.abs(cmds[:, 2]) <= 0.8)
    assert np.all((cmds[:, 3] >= 0.28) & (cmds[:, 3] <= 0.32))
    changes = np.nonzero(np.any(np.diff(cmds, axis=0) != 0, axis=1))[0] + 1
    assert np.all(cmds[: changes[0]] == first)
    # ramps are 13 ticks long, then the target holds for at least 1 tick (wait 14 ticks from the sample)
    runs = np.split(changes, np.nonzero(np.diff(changes) > 1)[0] + 1)
    assert len(runs) > 100
    assert all(len(r) == 13 for r in runs[:-1])
    starts = np.array([r[0] for r in runs])
    assert np.all(np.diff(starts) >= 14)
    # within a ramp the steps are equal (linear interpolation)
    r = runs[0]
    steps = np.diff(cmds[r[0] - 1 : r[-1] + 1], axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)
    # sampling probability 0.06 per free tick: mean gap 14 + (1 - 0.06) / 0.06 ticks
    assert abs(np.mean(np.diff(starts)) - (14 + 0.94 / 0.06)) < 3.0


def test_command_at_is_zero_order_hold():
    cmds = np.arange(12.0).reshape(3, 4)
    assert np.all(command_at(cmds, 0.0, 10.0) == cmds[0])
    assert np.all(command_at(cmds, 0.0999, 10.0) == cmds[0])
    assert np.all(command_at(cmds, 0.1, 10.0) == cmds[1])
    assert np.all(command_at(cmds, 5.0, 10.0) == cmds[2])


def test_command_schedule_is_deterministic():
    p = CommandParams()
    a = command_schedule(np.random.default_rng(7), 15.0, p, np.zeros(4) + 0.3)[0]
    b = command_schedule(np.random.default_rng(7), 15.0, p, np.zeros(4) + 0.3)[0]
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------------------------------- gait


def test_trot_alternates_diagonal_pairs_with_adapted_double_support():
    gp = GaitParams()
    g = TrotGait(gp)
    slow, fast = np.array([0.0, 0.0, 0.0, 0.3]), np.array([0.35, 0.0, 0.0, 0.3])
    assert g.double_support(slow) == pytest.approx(gp.double_support_max)
    assert g.double_support(fast) == pytest.approx(gp.double_support_min)
    mid = 0.5 * (gp.double_support_min + gp.double_support_max)  # yaw 0.7 rad/s * lever 0.25 m = half speed_ref
    assert g.double_support(np.array([0.0, 0.0, 0.7, 0.3])) == pytest.approx(mid)
    t = np.arange(0, 8.8, 0.002)  # 20 periods
    contacts = []
    for ti in t:
        g.advance(ti, fast)
        contacts.append(g.contact_now())
    c = np.array(contacts)
    assert np.array_equal(c[:, 0], c[:, 3]) and np.array_equal(c[:, 1], c[:, 2])  # diagonal pairs
    assert not np.any(~c[:, 0] & ~c[:, 1])  # never both pairs in the air
    period = 2 * (gp.swing_time + gp.double_support_min)
    assert c[:, 0].mean() == pytest.approx(1 - gp.swing_time / period, abs=0.005)


def test_gait_prediction_matches_what_happens():
    g = TrotGait(GaitParams())
    cmd = np.array([0.2, 0.0, 0.3, 0.3])
    g.advance(0.37, cmd)
    times = 0.37 + 0.01 * np.arange(40)
    predicted = g.contacts_at(times, cmd)
    td, lo = g.next_touchdown(0.37, cmd), g.next_liftoff(0.37, cmd)
    actual = []
    for ti in times:
        g.advance(ti, cmd)
        actual.append(g.contact_now())
    assert np.array_equal(predicted, np.array(actual))
    assert np.all(td > 0.37) and np.all(td - lo == pytest.approx(GaitParams().swing_time))
    assert SWING_TABLE.sum() == 4


# ---------------------------------------------------------------------------------------------- swing


def test_smoothstep_and_swing_point():
    x = np.linspace(0, 1, 101)
    s, ds, dds = smoothstep(x)
    np.testing.assert_allclose(np.gradient(s, x)[2:-2], ds[2:-2], atol=1e-3)
    np.testing.assert_allclose(np.gradient(ds, x)[2:-2], dds[2:-2], atol=1e-3)
    start, target = np.array([0.0, 0.0, 0.022]), np.array([0.1, -0.05, 0.022])
    p0, v0, _ = swing_point(start, target, 0.07, 0.0, 0.2)
    p1, v1, _ = swing_point(start, target, 0.07, 1.0, 0.2)
    pm, _, _ = swing_point(start, target, 0.07, 0.5, 0.2)
    np.testing.assert_allclose(p0, start)
    np.testing.assert_allclose(p1, target)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    assert pm[2] == pytest.approx(0.022 + 0.07)
    # velocity is the time derivative of position
    ps = np.array([swing_point(start, target, 0.07, u, 0.2)[0] for u in np.linspace(0, 1, 401)])
    vs = np.array([swing_point(start, target, 0.07, u, 0.2)[1] for u in np.linspace(0, 1, 401)])
    np.testing.assert_allclose(np.gradient(ps, 0.2 / 400, axis=0)[5:-5], vs[5:-5], atol=2e-3)


def test_raibert_foothold_at_rest_is_under_the_shoulder():
    f = raibert_foothold(np.array([0.19, 0.14]), np.array([1.0, 2.0]), np.pi / 2, np.zeros(3),
                         np.array([0, 0, 0, 0.3]), 0.1, 0.3)
    np.testing.assert_allclose(f, [1.0 - 0.14, 2.0 + 0.19, C.FOOT_RADIUS], atol=1e-12)
    # moving forward: half a stance ahead of the shoulder, clipped at max_offset
    f = raibert_foothold(np.array([0.19, 0.14]), np.zeros(2), 0.0, np.array([0.3, 0, 0]),
                         np.array([0.3, 0, 0, 0.3]), 0.0, 0.3)
    assert f[0] == pytest.approx(0.19 + 0.5 * 0.3 * 0.3)


# ---------------------------------------------------------------------------------------------- MPC / WBC


@pytest.fixture(scope="module")
def dyn():
    from stages.dataset.dynamics import RobotDynamics

    return RobotDynamics()


def _standing():
    from stages.dataset.rollout import initial_qpos

    return initial_qpos(0.3, 0.4), np.zeros(C.NV)


def test_mpc_standing_supports_the_weight(dyn):
    from stages.dataset.mpc import MpcParams, SrbdMpc

    p = MpcParams()
    mpc = SrbdMpc(p, dyn.mass, dyn.inertia)
    qpos, qvel = _standing()
    T = dyn.terms(qpos, qvel)
    from stages.robot.rotations import quat_to_rpy

    x0 = np.concatenate([quat_to_rpy(qpos[3:7]), T.com, np.zeros(6)])
    xref = np.tile(x0, (p.horizon, 1))
    r = np.broadcast_to(T.feet - T.com, (p.horizon, 4, 3))
    contact = np.ones((p.horizon, 4), bool)
    contact[5:, [0, 3]] = False  # a swing of FL + RR later in the horizon
    sol = mpc.solve(x0, xref, contact, r)
    assert sol.status.startswith("solved")
    F = sol.forces
    np.testing.assert_allclose(F[0].sum(0), [0, 0, dyn.mass * 9.81], atol=0.5)
    assert np.all(F[~contact] == pytest.approx(0.0, abs=1e-3))
    fz = F[..., 2]
    assert np.all(fz >= -1e-3)
    assert np.all(np.abs(F[..., :2]) <= p.mu * fz[..., None] + 1e-2)
    np.testing.assert_allclose(sol.states[:, 5], x0[5], atol=2e-3)  # height held


def test_wbc_standing_reproduces_the_forces_within_limits(dyn):
    from stages.dataset.wbc import WbcParams, WholeBodyController

    qpos, qvel = _standing()
    qpos[2] += 0.01
    T = dyn.terms(qpos, qvel)
    w = WholeBodyController(WbcParams())
    f_mpc = np.zeros((4, 3))
    f_mpc[:, 2] = dyn.mass * 9.81 / 4
    res = w.solve(T, qvel, np.ones(4, bool), f_mpc, np.zeros((4, 3)), np.zeros(6))
    assert res.status.startswith("solved")
    np.testing.assert_allclose(res.forces, f_mpc, atol=1.0)
    assert np.all(np.abs(res.tau) <= C.TORQUE_LIMITS + 1e-9)
    # the torques are consistent with the equations of motion: M qdd + h = S^T tau + J^T f
    gen = T.M @ res.qdd + T.h - T.J.reshape(12, 18).T @ res.forces.ravel()
    np.testing.assert_allclose(gen[:6], 0.0, atol=1e-6)
    np.testing.assert_allclose(gen[6:], res.tau, atol=1e-6)
    # and the stance feet do not accelerate
    np.testing.assert_allclose(T.J @ res.qdd + T.Jdqd, 0.0, atol=1e-6)


# ---------------------------------------------------------------------------------------------- quality


def test_quality_measures_by_hand():
    T, fps = 100, 50
    cmd = np.tile([0.2, 0.0, 0.5, 0.3], (T, 1))
    cmd[:10] = [0.0, 0.0, 0.0, 0.3]  # a change at sample 10: samples 10..34 are not settled
    arrays = {
        "command": cmd,
        "base_rpy": np.zeros((T, 3)),
        "base_quat": np.tile([1.0, 0, 0, 0], (T, 1)),
        "base_linvel": np.tile([0.3, 0.0, 0.0], (T, 1)),  # 0.1 m/s too fast
        "base_angvel": np.tile([0.0, 0.0, 0.3], (T, 1)),  # 0.2 rad/s too slow
        "base_pos": np.tile([0.0, 0.0, 0.32], (T, 1)),  # 2 cm too high
        "feet_pos": np.zeros((T, 4, 3)),
        "contact": np.ones((T, 4), bool),
    }
    arrays["feet_pos"][:, 0, 0] = np.arange(T) * 0.001  # foot 0 slides at 0.05 m/s
    m = settled_mask(cmd, fps, 0.5)
    # the recording's first 0.5 s and the 0.5 s after the change at sample 10 are not settled
    assert not m[:35].any() and m[35:].all()
    q = summarise([trajectory_sums(arrays, fps)])
    assert q["settled_fraction"] == pytest.approx(0.65)
    assert q["vel_rmse"] == pytest.approx(0.1)
    assert q["yaw_rate_rmse"] == pytest.approx(0.2)
    assert q["height_rmse"] == pytest.approx(0.02)
    assert q["slip_speed"] == pytest.approx(0.05 / 4)
