"""Latent spline VAE: architecture, tiny training, planner decode semantics, save/load round trip."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages import artifact
from stages.robot.representation import rel_to_abs
from stages.vae import load_latent_model, spline_model, spline_train, store
from stages.vae.data import load_split
from stages.vae.evaluation import local_abs, start_at
from stages.vae.spline_latent import SplineLatentModel


def test_thesis_architecture():
    cfg = spline_model.default_model_config()
    p = jax.eval_shape(lambda k: spline_model.init_params(cfg, k), jax.random.PRNGKey(0))
    enc = [p["encoder"][f"Dense_{i}"]["kernel"].shape for i in range(5)]
    assert enc == [(550, 256), (256, 256), (256, 64), (64, 32), (32, 20)]
    for name, out in (("decoder", 450), ("contact_decoder", 100)):
        dec = [p[name][f"Dense_{i}"]["kernel"].shape for i in range(5)]
        assert dec == [(10, 32), (32, 64), (64, 256), (256, 256), (256, out)]


@pytest.fixture(scope="module")
def tiny(synthetic_dataset):
    data = load_split(synthetic_dataset, "train")
    cfg = spline_train.default_config()
    cfg["model"].update(encoder_hidden=[64, 64, 32, 16], decoder_hidden=[16, 32, 64, 64])
    cfg["train"].update(iterations=150, chunk=50, lr=2e-3)
    res = spline_train.train(cfg, data)
    lat = spline_train.encode_dataset(res.params, cfg, res.norm, data)
    stats = spline_train.latent_statistics(lat, cfg["model"]["r_min"])
    model = SplineLatentModel(jax.tree.map(jnp.asarray, res.params), res.norm, cfg["model"], stats)
    return cfg, data, res, stats, model


def test_tiny_training_loss_falls(tiny):
    _, _, res, stats, _ = tiny
    c = res.curves
    assert c["iteration"] == [50.0, 100.0, 150.0]
    assert c["total"][-1] < 0.7 * c["total"][0]
    assert c["recon_spline"][-1] < c["recon_spline"][0]
    assert stats["dphase_std"] > 0 and np.isfinite(stats["logr_mean"])


def test_planner_decode_semantics(tiny):
    cfg, data, _, stats, model = tiny
    H = 60
    M = model.num_basis(H + 1)
    assert model.param_dim(H) == M * 8 + 2 * M + 1 and model.horizon_steps(H) == H
    rel = data.rel[0, : data.lengths[0]]
    start = start_at(local_abs(rel, data.dt), 10, data.dt)
    z = model.encode(rel[10 : 10 + H + 25])
    assert z.shape == (model.param_dim(H),)
    dec = jax.jit(lambda zz: model.decode(zz, start, H))(z)
    assert dec.rel.shape == (H, 22) and dec.latents.shape == (H + 1, 10)
    assert set(dec.aux) >= {"dphase", "dphase_mean", "dphase_std", "start_rel", "start_abs"}
    assert dec.aux["dphase"].shape == (H + 1,)
    assert float(dec.aux["dphase_mean"]) == pytest.approx(stats["dphase_mean"])
    # all H + 1 steps are integrated from the pose one step before the current one
    full = jnp.concatenate([dec.aux["start_rel"][None], dec.rel])
    yaw0, v0 = start.base_rpy[2], start.rel[:2]
    c, s = np.cos(yaw0), np.sin(yaw0)
    prev_xy = start.base_pos[:2] - 0.02 * np.array([c * v0[0] - s * v0[1], s * v0[0] + c * v0[1]])
    ref = rel_to_abs(full, jnp.asarray(prev_xy), jnp.asarray(yaw0 - 0.02 * start.rel[5]))
    np.testing.assert_allclose(np.asarray(dec.abs.base_pos), np.asarray(ref.base_pos[1:]), atol=1e-5)
    np.testing.assert_allclose(np.asarray(dec.aux["start_abs"].feet_pos), np.asarray(ref.feet_pos[0]), atol=1e-5)
    # encode -> decode tracks the encoded motion better than a zero parameter vector
    truth = rel[11 : 11 + H]
    assert np.mean((np.asarray(dec.rel) - truth) ** 2) < np.mean((np.asarray(model.decode(jnp.zeros_like(z), start, H).rel) - truth) ** 2)
    # vmap + grad
    zs = jnp.stack([z, z + 0.1])
    out = jax.jit(jax.vmap(lambda zz: model.decode(zz, start, H).abs.base_pos))(zs)
    assert out.shape == (2, H, 3)
    g = jax.grad(lambda zz: jnp.sum(model.decode(zz, start, H).abs.base_pos[-1, :2] ** 2))(z)
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
    # unfiltered decoding is available and differs
    raw = model.with_filter(False).decode(z, start, H)
    assert not np.allclose(np.asarray(raw.rel), np.asarray(dec.rel))


def test_save_load_round_trip_identical(tiny, tmp_path, synthetic_dataset):
    cfg, data, res, stats, model = tiny
    path = tmp_path / "spline.h5"
    m = artifact.make_manifest("vae", config=cfg, seed=0, inputs={"dataset": synthetic_dataset})
    mid = store.write_vae(path, m, model="spline", model_config=cfg["model"], params=res.params,
                          norm={"lo": np.asarray(res.norm.lo), "hi": np.asarray(res.norm.hi)}, stats=stats,
                          curves=res.curves)
    loaded = load_latent_model(path)
    assert loaded.kind == "spline" and loaded.model_id == mid and loaded.stats == pytest.approx(stats)
    rel = data.rel[2, : data.lengths[2]]
    start = start_at(local_abs(rel, data.dt), 5, data.dt)
    z = jax.random.normal(jax.random.PRNGKey(1), (model.param_dim(80),))
    a, b = model.decode(z, start, 80), loaded.decode(z, start, 80)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
