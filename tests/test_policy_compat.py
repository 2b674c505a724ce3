"""The brax / JAX >= 0.10 compatibility shim (stages/policy/compat.py)."""

import jax
import jax.numpy as jnp
import numpy as np

from stages.policy import compat


def test_install_provides_device_put_replicated():
    compat.install()
    assert callable(jax.device_put_replicated)
    # brax's own replicate helper goes through it
    from brax.training import pmap

    tree = {"a": jnp.arange(3.0), "b": (jnp.ones((2, 2), jnp.int32), 0.5)}
    n = len(jax.local_devices())
    rep = pmap.bcast_local_devices(tree, n)
    assert rep["a"].shape == (n, 3) and rep["b"][0].shape == (n, 2, 2)
    np.testing.assert_array_equal(np.asarray(rep["a"][0]), [0.0, 1.0, 2.0])
    assert rep["b"][0].dtype == jnp.int32
    assert float(rep["b"][1][0]) == 0.5


def test_replicas_look_like_brax_pmap_outputs():
    """Same sharding (axis name 'i') and strong types as brax's pmapped outputs, so no recompiles."""
    compat.install()
    rep = compat.device_put_replicated({"x": 0.0, "y": jnp.zeros(2)}, jax.local_devices())
    assert not rep["x"].aval.weak_type
    out = jax.pmap(lambda t: jax.tree.map(lambda v: v + 1, t), axis_name=compat.BRAX_PMAP_AXIS)(rep)
    assert rep["y"].sharding == out["y"].sharding
    np.testing.assert_allclose(np.asarray(out["y"]), np.ones((len(jax.local_devices()), 2)))


def test_install_is_idempotent():
    compat.install()
    fn = jax.device_put_replicated
    compat.install()
    assert jax.device_put_replicated is fn
