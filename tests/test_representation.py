import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stages.robot import representation
from stages.robot.rotations import wrap_angle

DT = 0.02


def random_abs(seed: int, T: int, yaw_rate_scale: float = 1.0) -> representation.AbsTrajectory:
    """A smooth random walk of the base with feet near the hips and random contacts."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi) + np.cumsum(rng.normal(0, 0.05 * yaw_rate_scale, T)) + np.linspace(0, 4 * np.pi * yaw_rate_scale, T)
    yaw = wrap_angle(yaw)
    v = np.cumsum(rng.normal(0, 0.01, (T, 2)), 0)
    xy = rng.normal(0, 5, 2) + np.cumsum(v, 0) * DT
    z = 0.3 + 0.01 * np.sin(np.arange(T) * 0.3)
    rp = rng.normal(0, 0.05, (T, 2))
    base_pos = np.column_stack([xy, z])
    rel_feet = np.array([[0.19, 0.14, 0.022], [0.19, -0.14, 0.022], [-0.19, 0.14, 0.022], [-0.19, -0.14, 0.022]])
    rel_feet = rel_feet + rng.normal(0, 0.02, (T, 4, 3))
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    feet_xy = np.einsum("tij,tfj->tfi", Rz, rel_feet[..., :2]) + xy[:, None]
    feet = np.concatenate([feet_xy, rel_feet[..., 2:]], -1)
    contact = rng.random((T, 4)) < 0.6
    return representation.abs_from_arrays(base_pos, np.column_stack([rp, yaw]), feet, contact)


def assert_abs_close(a: representation.AbsTrajectory, b: representation.AbsTrajectory, atol=1e-6):
    np.testing.assert_allclose(a.base_pos, b.base_pos, atol=atol)
    np.testing.assert_allclose(a.base_rpy[..., :2], b.base_rpy[..., :2], atol=atol)
    np.testing.assert_allclose(wrap_angle(a.base_rpy[..., 2] - b.base_rpy[..., 2]), 0, atol=atol)
    np.testing.assert_allclose(a.feet_pos, b.feet_pos, atol=atol)
    np.testing.assert_allclose(a.contact, b.contact, atol=atol)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), T=st.integers(2, 900), spin=st.floats(0.0, 3.0))
def test_abs_rel_abs_roundtrip(seed, T, spin):
    traj = random_abs(seed, T, spin)
    rel = representation.abs_to_rel(traj, DT)
    assert rel.shape == (T, representation.REL_DIM)
    back = representation.rel_to_abs_from_first(rel, traj.base_pos[0, :2], traj.base_rpy[0, 2], DT)
    assert_abs_close(back, traj)


def test_rel_to_abs_from_previous_pose_matches_tail():
    traj = random_abs(3, 200, 2.0)
    rel = representation.abs_to_rel(traj, DT)
    k = 57
    tail = representation.rel_to_abs(rel[k + 1 :], traj.base_pos[k, :2], traj.base_rpy[k, 2], DT)
    assert_abs_close(tail, representation.AbsTrajectory(*(f[k + 1 :] for f in traj)))


def test_yaw_wraparound_gives_small_rates():
    T = 100
    traj = random_abs(0, T)
    yaw = wrap_angle(np.pi - 0.2 + np.arange(T) * 0.01)  # crosses +pi -> -pi
    traj = traj._replace(base_rpy=np.column_stack([traj.base_rpy[:, :2], yaw]))
    rel = representation.abs_to_rel(traj, DT)
    np.testing.assert_allclose(rel[:, representation.YAW_RATE], 0.5, atol=1e-9)
    back = representation.rel_to_abs_from_first(rel, traj.base_pos[0, :2], yaw[0], DT)
    assert np.all(np.diff(back.base_rpy[:, 2]) > 0)  # continuous, not wrapped
    assert_abs_close(back, traj)


def test_velocity_is_in_yaw_frame():
    T = 10
    yaw = np.full(T, np.pi / 2)
    pos = np.column_stack([np.zeros(T), np.arange(T) * 0.01, np.full(T, 0.3)])  # moving +y world = forward
    traj = representation.abs_from_arrays(pos, np.column_stack([np.zeros((T, 2)), yaw]), np.zeros((T, 4, 3)), np.ones((T, 4)))
    rel = representation.abs_to_rel(traj, DT)
    np.testing.assert_allclose(rel[:, representation.VEL_XY], np.tile([0.5, 0.0], (T, 1)), atol=1e-12)
    np.testing.assert_allclose(rel[:, representation.Z], 0.3)


def test_context_form():
    traj = random_abs(5, 50)
    rel = representation.abs_to_rel(traj, DT)
    ctx = representation.rel_to_context(rel, DT)
    assert ctx.shape == (50, representation.CTX_DIM) and len(representation.CTX_NAMES) == representation.CTX_DIM and len(representation.REL_NAMES) == representation.REL_DIM
    np.testing.assert_array_equal(ctx[:, : representation.REL_DIM], rel)
    np.testing.assert_allclose(ctx[10, representation.Z_VEL], (rel[10, representation.Z] - rel[9, representation.Z]) / DT)
    np.testing.assert_allclose(ctx[10, representation.FEET_VEL], (rel[10, representation.FEET] - rel[9, representation.FEET]) / DT)
    np.testing.assert_allclose(ctx[0, representation.REL_DIM :], ctx[1, representation.REL_DIM :])  # first step copies the second


def test_batched_and_jax_jit():
    import jax
    import jax.numpy as jnp

    trajs = [random_abs(s, 120, 1.0) for s in range(4)]
    batch = representation.AbsTrajectory(*(np.stack(f) for f in zip(*trajs, strict=True)))
    rel = representation.abs_to_rel(batch, DT)
    assert rel.shape == (4, 120, 22)
    np.testing.assert_allclose(rel[2], representation.abs_to_rel(trajs[2], DT))
    f = jax.jit(lambda r, xy, yaw: representation.rel_to_abs(r, xy, yaw, DT))
    out = f(jnp.asarray(rel[:, 1:], jnp.float32), jnp.asarray(batch.base_pos[:, 0, :2], jnp.float32),
            jnp.asarray(batch.base_rpy[:, 0, 2], jnp.float32))
    ref = representation.rel_to_abs(rel[:, 1:], batch.base_pos[:, 0, :2], batch.base_rpy[:, 0, 2], DT)
    np.testing.assert_allclose(np.asarray(out.feet_pos), ref.feet_pos, atol=2e-4)
    jrel = representation.abs_to_rel(representation.AbsTrajectory(*(jnp.asarray(x, jnp.float32) for x in batch)), DT)
    np.testing.assert_allclose(np.asarray(jrel), rel, atol=1e-3)
    straight = jnp.asarray(rel[0], jnp.float32).at[:, representation.YAW_RATE].set(0.0)
    g = jax.grad(lambda r: representation.rel_to_abs(r, jnp.zeros(2), 0.0, DT).base_pos[-1, 0])(straight)
    assert float(g[0, 0]) == pytest.approx(DT, rel=1e-3)  # moving forward at step 0 moves the end point
