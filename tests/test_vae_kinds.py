"""The VAE kind registry (stages.vae.kinds): every registered kind is complete and usable end to end."""

import subprocess
import sys

import jax
import numpy as np
import pytest

from stages.errors import UsageError
from stages.plan.start import standing_history
from stages.plan.testing import untrained_stored
from stages.vae import kinds
from stages.vae.api import start_state_from_abs


def test_names_and_unknown_kind():
    assert kinds.NAMES == ("autoregressive", "spline")
    with pytest.raises(UsageError, match=r"--model must be one of autoregressive, spline, got 'vq'"):
        kinds.get("vq")


@pytest.mark.parametrize("name", kinds.NAMES)
def test_every_kind_is_complete(name):
    kind = kinds.get(name)
    assert kind.name == name and kind.unit in ("epoch", "iteration")
    cfg = kind.default_config()
    kind.validate(cfg)
    assert cfg["model"] == kind.default_model_config()
    assert kind.total_steps(cfg) == {"autoregressive": 400, "spline": 14000}[name]  # Tables A.2, A.3


@pytest.mark.parametrize("name", kinds.NAMES)
def test_every_kind_decodes_an_untrained_model(name):
    """The kind's latent model of a (tiny, untrained) stored model: the planner's decode contract."""
    stored = untrained_stored(name, size="tiny")
    model = kinds.get(name).latent_model(stored)
    assert model.kind == name
    H = 20
    start = start_state_from_abs(standing_history())
    z = 0.1 * np.ones(model.param_dim(H), np.float32)
    dec = jax.jit(lambda zz: model.decode(zz, start, H))(z)
    T = model.horizon_steps(H)
    assert dec.rel.shape == (T, 22) and dec.abs.base_pos.shape == (T, 3)
    assert np.all(np.isfinite(np.asarray(dec.rel)))


def test_kind_specific_options():
    kinds.check_options("autoregressive", ["--epochs", "--no-contact-context"])
    kinds.check_options("spline", ["--iterations"])
    with pytest.raises(UsageError, match=r"^--iterations is for --model spline; the autoregressive model takes "
                                         r"--epochs, --no-contact-context$"):
        kinds.check_options("autoregressive", ["--epochs", "--iterations"])
    with pytest.raises(UsageError, match=r"^--no-contact-context is for --model autoregressive; the spline model "
                                         r"takes --iterations$"):
        kinds.check_options("spline", ["--no-contact-context"])


def test_names_without_jax_and_vae_without_mujoco():
    """The names are known without importing JAX; training and evaluating a VAE need no MuJoCo or Drake."""
    code = ("import sys; from stages.vae import kinds; assert 'jax' not in sys.modules, 'jax'; "
            "import stages.vae.run, stages.vae.plots; [kinds.get(n) for n in kinds.NAMES]; "
            "bad = [m for m in ('mujoco', 'pydrake', 'brax', 'matplotlib') if m in sys.modules]; assert not bad, bad")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
