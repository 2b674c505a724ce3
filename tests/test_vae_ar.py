"""Autoregressive VAE: architecture, decode semantics, tiny training, resume, save/load round trip."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages import artifact
from stages.errors import ArtifactError
from stages.robot.representation import CONTACT, rel_to_abs
from stages.vae import ar_model, ar_train, load_latent_model, store
from stages.vae.ar_latent import ArLatentModel
from stages.vae.data import load_split
from stages.vae.evaluation import local_abs, start_at

TINY = {"encoder_hidden": [32, 16], "decoder_hidden": [16, 32, 32]}


def tiny_cfg(**train):
    cfg = ar_train.default_config()
    cfg["model"].update(TINY)
    cfg["train"].update({"epochs": 3, "batch_size": 64, "rollouts": 3, "lr_start": 3e-3, "lr_end": 1e-3,
                         "schedule": [1.0, 0.0, 0.0], **train})
    return cfg


def _dense_sizes(tree):
    return {k: v["kernel"].shape for k, v in tree.items()}


def test_thesis_architecture_parameter_count():
    cfg = ar_model.default_model_config()
    params = jax.eval_shape(lambda k: ar_model.init_params(cfg, k), jax.random.PRNGKey(0))  # shapes only
    enc, dec = _dense_sizes(params["encoder"]), _dense_sizes(params["decoder"])
    # encoder: [ctx 2 x 35, o 20 x 22] -> 1024-256-128-64 -> 2 x 16
    assert [enc[f"Dense_{i}"] for i in range(5)] == [(510, 1024), (1024, 256), (256, 128), (128, 64), (64, 32)]
    # decoder: context into every hidden layer but the last, z into every layer and the output
    assert [dec[f"Dense_{i}"] for i in range(6)] == [
        (70 + 16, 64), (64 + 70 + 16, 128), (128 + 70 + 16, 256), (256 + 70 + 16, 1024), (1024 + 16, 1024),
        (1024 + 16, 440)]
    n = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(params))
    sizes = list(enc.values()) + list(dec.values())
    assert n == sum(a * b + b for a, b in sizes)
    nc = jax.eval_shape(lambda k: ar_model.init_params({**cfg, "contact_in_context": False}, k), jax.random.PRNGKey(0))
    assert nc["decoder"]["Dense_0"]["kernel"].shape == (62 + 16, 64)


@pytest.fixture(scope="module")
def tiny(synthetic_dataset):
    data = load_split(synthetic_dataset, "train")
    cfg = tiny_cfg()
    states = []
    res = ar_train.train(cfg, data, checkpoint=states.append)
    return cfg, data, res, states


def test_schedule_and_slices():
    cfg = ar_train.default_config()
    assert ar_train.slice_length(cfg) == 162
    assert [ar_train.p_autoreg(cfg, e) for e in (0, 59, 60, 100, 159, 160, 399)] == pytest.approx([0, 0, 0, 0.4, 0.99, 1, 1])


def test_output_is_a_delta_to_the_last_context_step(tiny):
    cfg, data, res, _ = tiny
    params = jax.tree.map(jnp.asarray, res.params)
    out = dict(params["decoder"])
    last = sorted(out, key=lambda k: int(k.split("_")[1]))[-1]
    out[last] = jax.tree.map(jnp.zeros_like, out[last])
    zeroed = {**params, "decoder": out}
    ctx = jnp.asarray(data.ctx[0, 10:12])
    rel, logits, nxt = ar_model.decode_step(zeroed, cfg["model"], res.norm, ctx, jnp.ones(16))
    np.testing.assert_allclose(np.asarray(rel[:, :18]), np.tile(np.asarray(ctx[-1, :18]), (20, 1)), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(rel[:, 18:]), 0.5)
    assert nxt.shape == (2, 35)


def test_no_contact_variant_ignores_context_contact(tiny):
    cfg, data, res, _ = tiny
    mcfg = {**cfg["model"], "contact_in_context": False}
    params = ar_model.init_params(mcfg, jax.random.PRNGKey(3))
    ctx = jnp.asarray(data.ctx[0, 10:12])
    flipped = ctx.at[:, CONTACT].set(1.0 - ctx[:, CONTACT])
    a = ar_model.decode_step(params, mcfg, res.norm, ctx, jnp.ones(16))[0]
    b = ar_model.decode_step(params, mcfg, res.norm, flipped, jnp.ones(16))[0]
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    c = ar_model.decode_step(res.params, cfg["model"], res.norm, flipped, jnp.ones(16))[0]
    assert not np.allclose(np.asarray(c), np.asarray(ar_model.decode_step(res.params, cfg["model"], res.norm, ctx, jnp.ones(16))[0]))


def test_tiny_training_loss_falls(tiny):
    _, _, res, states = tiny
    total = res.curves["total"]
    assert len(total) == 3 and res.done
    assert total[-1] < 0.8 * total[0], total
    assert states and int(states[-1]["epoch"]) == 3


def test_resume_reproduces_uninterrupted_run(tiny, synthetic_dataset):
    cfg, data, res, _ = tiny
    part = ar_train.train({**cfg, "train": {**cfg["train"], "epochs": 3}}, data, time_budget_s=1e-9,
                   checkpoint=(saved := []).append)
    assert not part.done and part.step == 1
    rest = ar_train.train(cfg, data, resume=saved[-1])
    for a, b in zip(jax.tree.leaves(rest.params), jax.tree.leaves(res.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert rest.curves["total"] == res.curves["total"]


def _model(tiny):
    cfg, data, res, _ = tiny
    return ArLatentModel(jax.tree.map(jnp.asarray, res.params), res.norm, cfg["model"]), data


def test_decode_jit_vmap_grad_and_abs_integration(tiny):
    model, data = _model(tiny)
    assert model.param_dim(100) == 80 and model.horizon_steps(100) == 100
    assert model.param_dim(101) == 96 and model.horizon_steps(101) == 120
    rel = data.rel[0, : data.lengths[0]]
    start = start_at(local_abs(rel, data.dt), 20, data.dt)
    z = jax.random.normal(jax.random.PRNGKey(0), (4, model.param_dim(60)))
    dec = jax.jit(jax.vmap(lambda zz: model.decode(zz, start, 60)))(z)
    assert dec.rel.shape == (4, 60, 22) and dec.abs.feet_pos.shape == (4, 60, 4, 3) and dec.latents.shape == (4, 3, 16)
    expect = rel_to_abs(dec.rel[1], jnp.asarray(start.base_pos[:2]), jnp.asarray(start.base_rpy[2]))
    np.testing.assert_allclose(np.asarray(dec.abs.base_pos[1]), np.asarray(expect.base_pos), atol=1e-5)
    # step 0 is one step ahead of the current pose
    step = np.linalg.norm(np.asarray(dec.abs.base_pos[:, 0, :2]) - start.base_pos[:2], axis=-1)
    np.testing.assert_allclose(step, 0.02 * np.linalg.norm(np.asarray(dec.rel[:, 0, :2]), axis=-1), rtol=1e-4, atol=1e-7)
    g = jax.jit(jax.grad(lambda zz: jnp.sum(model.decode(zz, start, 60).abs.base_pos[-1, :2] ** 2)))(z[0])
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
    # encode -> decode through the planner API reconstructs the future at least as well as the prior mean
    fut = rel[21:81]
    zz = model.encode(fut, context=start.context)
    err_enc = np.mean((np.asarray(model.decode(zz, start, 60).rel) - fut) ** 2)
    err_zero = np.mean((np.asarray(model.decode(jnp.zeros_like(zz), start, 60).rel) - fut) ** 2)
    assert err_enc < err_zero


def test_save_load_round_trip_identical(tiny, tmp_path, synthetic_dataset):
    cfg, data, res, _ = tiny
    model, _ = _model(tiny)
    path = tmp_path / "ar.h5"
    m = artifact.make_manifest("vae", config=cfg, seed=0, inputs={"dataset": synthetic_dataset})
    mid = store.write_vae(path, m, model="autoregressive", model_config=cfg["model"], params=res.params,
                          norm={"mean": np.asarray(res.norm.mean), "std": np.asarray(res.norm.std)}, curves=res.curves)
    loaded = load_latent_model(path)
    assert loaded.kind == "autoregressive" and loaded.model_id == mid
    assert artifact.read_manifest(path).metrics["model_id"] == mid
    rel = data.rel[1, : data.lengths[1]]
    start = start_at(local_abs(rel, data.dt), 30, data.dt)
    z = jax.random.normal(jax.random.PRNGKey(5), (model.param_dim(40),))
    a, b = model.decode(z, start, 40), loaded.decode(z, start, 40)
    np.testing.assert_array_equal(np.asarray(a.rel), np.asarray(b.rel))
    np.testing.assert_array_equal(np.asarray(a.abs.feet_pos), np.asarray(b.abs.feet_pos))
    # the id is a content hash: writing the same model again gives the same id
    m2 = artifact.make_manifest("vae", config=cfg, seed=0)
    assert store.write_vae(tmp_path / "again.h5", m2, model="autoregressive", model_config=cfg["model"],
                           params=res.params, norm={"mean": np.asarray(res.norm.mean), "std": np.asarray(res.norm.std)}) == mid
    with pytest.raises(ArtifactError, match="expected 'vae'"):
        load_latent_model(synthetic_dataset)
    with pytest.raises(ArtifactError, match="spline"):
        store.read_vae(path, expect_model="spline")
