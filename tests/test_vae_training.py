"""The training scaffolding both VAE loops share (stages.vae.training): state round trip, loop, throughput."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from stages.vae.spline_model import MinMaxNorm
from stages.vae.training import TrainState, fit, norm_arrays, steady_seconds

KEYS = ("total", "kl")


def _state():
    params = {"w": jnp.arange(6.0).reshape(2, 3), "b": jnp.ones(3)}
    norm = MinMaxNorm(jnp.zeros(22), jnp.ones(22))
    return TrainState.create(params, optax.adam(0.1), norm, KEYS), optax.adam(0.1)


def _step(by):
    """A fake loop step: one Adam update towards 0, ``by`` steps further, curves = the step count."""

    def step_fn(st):
        opt = optax.adam(0.1)
        grads = jax.tree.map(jnp.ones_like, st.params)
        updates, opt_state = opt.update(grads, st.opt_state, st.params)
        nxt = st.step + by
        return st.advance(optax.apply_updates(st.params, updates), opt_state, nxt, {"total": nxt, "kl": -nxt}), {"n": nxt}

    return step_fn


def test_checkpoint_restores_the_state():
    state, opt = _state()
    state, _ = _step(2)(state)
    saved = state.checkpoint("iteration")
    assert saved["iteration"] == 2 and set(saved) == {"params", "opt_state", "iteration", "curves", "norm"}
    assert saved["curves"]["total"].dtype == np.float64 and set(saved["norm"]) == {"lo", "hi"}
    back = TrainState.restore(saved, opt, MinMaxNorm, KEYS, "iteration")
    assert back.step == 2 and back.curves == {"total": [2.0], "kl": [-2.0]}
    for a, b in zip(jax.tree.leaves((back.params, back.opt_state, back.norm)),
                    jax.tree.leaves((state.params, state.opt_state, state.norm)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree.structure(back.opt_state) == jax.tree.structure(state.opt_state)
    np.testing.assert_array_equal(norm_arrays(state.norm)["hi"], np.ones(22, np.float32))


def test_fit_runs_to_the_total_and_reports_each_step():
    state, _ = _state()
    calls, ckpts = [], []
    out, times = fit(state, 7, _step(3), step_key="epoch", checkpoint_every_s=1e9,
                     progress=lambda done, total, terms: calls.append((done, total, terms["n"])), checkpoint=ckpts.append)
    assert out.step == 9 and out.curves["total"] == [3, 6, 9] and len(times) == 3
    assert calls == [(3, 7, 3), (6, 7, 6), (7, 7, 9)]  # progress never passes the total
    assert [c["epoch"] for c in ckpts] == [9]  # only at the end (the interval is never reached)


def test_fit_stops_on_its_time_budget_with_a_checkpoint():
    state, _ = _state()
    ckpts = []
    out, times = fit(state, 7, _step(3), step_key="epoch", checkpoint_every_s=1e9, checkpoint=ckpts.append,
                     time_budget_s=1e-9)
    assert out.step == 3 and len(times) == 1 and [c["epoch"] for c in ckpts] == [3]
    again, _ = fit(out, 7, _step(3), step_key="epoch", checkpoint_every_s=0.0, checkpoint=ckpts.append)
    assert again.step == 9 and [c["epoch"] for c in ckpts] == [3, 6, 9]  # every step at interval 0


def test_steady_seconds_leaves_out_the_compiling_step():
    assert steady_seconds([5.0, 1.0, 3.0]) == pytest.approx(2.0)
    assert steady_seconds([4.0]) == 4.0
    assert steady_seconds([]) is None
