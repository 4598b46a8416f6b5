"""How much friction a gait needs: the ground reaction force's tangential share.

The *required coefficient of friction* of an instant (biomechanics' RCOF) is ``|F_t| /
F_n``, the ground's force on the robot, tangential over normal. A foot that needs more
than the ground's friction coefficient ``mu`` slides. In single support (one foot in
contact, with ``F_n`` at least :data:`MIN_NORMAL` of the robot's weight) the whole force
is that foot's, so the ratio is what the foot needs; double support is left out, where
the total's ratio would understate each foot's.

The force is the constraint force on the robot's root translations, MuJoCo's
``qfrc_constraint`` on the root's slide or free-joint DoFs, each along its world axis
(:func:`root_axes`). Only the contacts act there: joint limits and joint friction act on
their own joints' DoFs. The normal is the world's up, the floor's normal (a slope of the
suite tilts gravity, not the floor).

    rec = recorder(env)                                  # record(d) -> (force, contact)
    ep, _, _, _, (force, contact) = feedback.episode(..., record=rec)
    ratio, single = required(force, contact, fallen, weight_n(env.mj_model))
    share = share_above(ratio, single, 0.4)
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common
from jaxdmp_envs import feedback as closed_loop
from mujoco import mjx

MIN_NORMAL = 0.25  # single support counts where F_n >= this share of the robot's weight


def root_axes(mj_model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """The root body's translational DoFs and their world axes: ``(dofs (k,), axes (k,
    3))``, from its slide joints (their axes as the model gives them: the root's slides
    come before any rotation of it), or the three translations of a free joint.
    ValueError for a robot whose root does not translate."""
    dofs, axes = [], []
    for j in range(mj_model.njnt):
        if mj_model.jnt_bodyid[j] != 1:
            continue
        kind, adr = mj_model.jnt_type[j], int(mj_model.jnt_dofadr[j])
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            dofs += [adr, adr + 1, adr + 2]
            axes += list(np.eye(3))
        elif kind == mujoco.mjtJoint.mjJNT_SLIDE:
            dofs.append(adr)
            axes.append(np.asarray(mj_model.jnt_axis[j], np.float64))
    if not dofs:
        raise ValueError("the robot's root body has no slide or free joint: its ground "
                         "force is not one of its DoFs' constraint forces")
    return np.asarray(dofs), np.asarray(axes)


def weight_n(mj_model: mujoco.MjModel) -> float:
    """The robot's weight, N, on its own model."""
    return float(np.sum(mj_model.body_mass) * np.linalg.norm(mj_model.opt.gravity))


def recorder(env: common.GaitEnv) -> Callable:
    """``record(d) -> (force (3,) N, contact (n_feet,) bool)`` of an ``mjx.Data``: the
    ground's force on the robot in the world frame, and which feet are in contact (their
    nearest contact within ``feedback.DOWN``: on a heightfield, a foot that presses on
    it), for the episodes' ``record``."""
    dofs, axes = root_axes(env.mj_model)

    def record(d: mjx.Data):
        force = jnp.asarray(axes.T, d.qfrc_constraint.dtype) @ d.qfrc_constraint[dofs]
        return force, closed_loop.contact_distances(env, d) < closed_loop.DOWN

    return record


def required(force: jax.Array, contact: jax.Array, fallen: jax.Array, weight: float
             ) -> tuple[jax.Array, jax.Array]:
    """The required friction ``|F_t| / F_n`` (..., T) of an episode's ``force`` (..., T, 3)
    N, and where it counts (..., T) bool: single support (one foot of ``contact`` (..., T,
    n_feet)), ``F_n`` at least :data:`MIN_NORMAL` of ``weight`` N, and no fall yet
    (``fallen`` (..., T) > 0 from its first instant on)."""
    up = jnp.asarray([0.0, 0.0, 1.0], force.dtype)
    normal = force @ up
    tangential = jnp.linalg.norm(force - normal[..., None] * up, axis=-1)
    standing = jnp.cumsum((fallen > 0).astype(jnp.int32), axis=-1) == 0
    single = (jnp.sum(contact, axis=-1) == 1) & (normal >= MIN_NORMAL * weight) & standing
    return tangential / jnp.where(single, normal, 1.0), single


def share_above(ratio: jax.Array, single: jax.Array, mu: float) -> jax.Array:
    """The share (...) of the counted instants (``single``) whose ``ratio`` exceeds
    ``mu``; 0 where none counts."""
    n = jnp.sum(single, axis=-1)
    return jnp.sum(single & (ratio > mu), axis=-1) / jnp.maximum(n, 1)
