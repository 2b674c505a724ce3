"""Physics domain randomisation (thesis Table A.5) as a Brax ``randomization_fn``.

``make_randomization_fn(mj_model, cfg)`` returns ``fn(sys, rng) -> (batched_sys, in_axes)``: Brax binds
``rng`` to one key per environment, the training wrapper vmaps reset/step over the batched
``mjx.Model``. Per environment (uniform draws):

  foot and floor friction        U(friction)            (the feet have contact priority, so their value counts)
  joint friction loss            x U(frictionloss_scale)
  joint armature                 x U(armature_scale)
  base centre of mass            + U(-com_offset, com_offset) per axis, m
  all body masses                x U(mass_scale), then base mass + U(-base_mass_offset, +base_mass_offset) kg
  joint zero offsets             U(-joint_offset, joint_offset) rad: the servo and the observed joint
                                 angle see q + offset (actuator bias -kp * offset)
  passive joint damping          x U(damping_scale)     (Table A.5's "joint stiffness"; the model's is 0)
  PD gains                       kp x U(kp_scale), kd x U(kd_scale)
  gravity z                      U(gravity), m/s^2

The joint offset is recoverable from the model (:func:`joint_offset`), so the env observes it without
extra state.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.policy.model import FLOOR, body_id, geom_ids
from stages.robot import constants

_FIELDS = (
    "geom_friction", "dof_frictionloss", "dof_armature", "body_ipos", "body_mass", "dof_damping",
    "actuator_gainprm", "actuator_biasprm", "opt.gravity",
)


def joint_offset(sys: Any) -> Any:
    """Encoder zero offsets [12] (joint order) encoded in the actuator bias: offset = -bias0 / gain0."""
    off_act = -sys.actuator_biasprm[:, 0] / sys.actuator_gainprm[:, 0]
    return off_act[jnp.asarray(constants.JOINT_TO_ACTUATOR)]


def make_randomization_fn(mj_model: Any, cfg: dict[str, Any]):
    """The Brax randomisation callback for ``mj_model`` (the training model) and the ``randomization`` config."""
    base = body_id(mj_model, constants.BASE_BODY)
    fric_geoms = jnp.asarray(np.concatenate([geom_ids(mj_model, constants.FOOT_GEOMS), geom_ids(mj_model, (FLOOR,))]))
    kp0 = jnp.asarray(mj_model.actuator_gainprm[:, 0])
    kd0 = -jnp.asarray(mj_model.actuator_biasprm[:, 2])
    nj = constants.NUM_JOINTS

    def uniform(key: Any, lohi: Any, shape: tuple[int, ...] = ()) -> Any:
        lo, hi = lohi
        return jax.random.uniform(key, shape, minval=lo, maxval=hi)

    def randomize(sys: Any, rng: Any) -> tuple[Any, Any]:
        @jax.vmap
        def one(key: Any) -> dict[str, Any]:
            k = jax.random.split(key, 12)
            friction = sys.geom_friction.at[fric_geoms, 0].set(uniform(k[0], cfg["friction"]))
            frictionloss = sys.dof_frictionloss.at[6:].multiply(uniform(k[1], cfg["frictionloss_scale"], (nj,)))
            armature = sys.dof_armature.at[6:].multiply(uniform(k[2], cfg["armature_scale"], (nj,)))
            c = cfg["com_offset"]
            ipos = sys.body_ipos.at[base].add(uniform(k[3], (-c, c), (3,)))
            mass = sys.body_mass * uniform(k[4], cfg["mass_scale"], sys.body_mass.shape)
            b = cfg["base_mass_offset"]
            mass = mass.at[base].add(uniform(k[5], (-b, b)))
            damping = sys.dof_damping.at[6:].multiply(uniform(k[6], cfg["damping_scale"], (nj,)))
            kp = kp0 * uniform(k[7], cfg["kp_scale"], (nj,))
            kd = kd0 * uniform(k[8], cfg["kd_scale"], (nj,))
            o = cfg["joint_offset"]
            offset_act = uniform(k[9], (-o, o), (nj,))
            gain = sys.actuator_gainprm.at[:, 0].set(kp)
            bias = sys.actuator_biasprm.at[:, 0].set(-kp * offset_act).at[:, 1].set(-kp).at[:, 2].set(-kd)
            gravity = sys.opt.gravity.at[2].set(uniform(k[10], cfg["gravity"]))
            return dict(zip(_FIELDS, (friction, frictionloss, armature, ipos, mass, damping, gain, bias, gravity),
                            strict=True))

        values = one(rng)
        in_axes = jax.tree.map(lambda _: None, sys).tree_replace({f: 0 for f in _FIELDS})
        return sys.tree_replace(values), in_axes

    return randomize
