"""Bad input gets a clear error that names the problem, before anything compiles."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp

DMP = jaxdmp.DiscreteDMP(n_basis=10)
T = jnp.linspace(0.0, 1.0, 50)
Y = jnp.stack([T, T**2 + 1.0], axis=-1)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(y=T), r"y must have shape \(\.\.\., n_samples, n_dofs\)"),
        (dict(t=T[:-1]), r"t must have shape"),
        (dict(y=Y.at[3, 1].set(jnp.nan)), r"y contains NaN or inf \(first at index \(3, 1\)\)"),
        (dict(y=Y.at[0, 0].set(jnp.inf)), r"y contains NaN or inf"),
        (dict(t=T.at[10].set(T[9])), r"t must be strictly increasing; t\[10\]"),
        (dict(t=T[:8], y=Y[:8]), r"8 samples, fewer than needed for 10 basis functions"),
        (dict(tau=-1.0), r"tau must be > 0"),
        (dict(method="magic"), r"method must be one of"),
        (dict(yd=Y[:, :1]), r"yd must have the shape of y"),
    ],
)
def test_fit_rejects_bad_input(kwargs, message):
    args = dict(t=T, y=Y) | kwargs
    with pytest.raises(ValueError, match=message):
        jaxdmp.fit(DMP, **args)


def test_ijspeert_fit_refuses_goal_equal_to_start():
    y = jnp.stack([jnp.sin(jnp.pi * T) ** 2, T], axis=-1)  # DoF 0 returns to its start
    with pytest.raises(ValueError, match="pastor2009"):
        jaxdmp.fit(DMP, T, y)
    jaxdmp.fit(jaxdmp.DiscreteDMP(n_basis=10, formulation="pastor2009"), T, y)


def test_rhythmic_fit_needs_tau():
    with pytest.raises(ValueError, match="needs tau"):
        jaxdmp.fit(jaxdmp.RhythmicDMP(n_basis=10), T, Y)


def good_params():
    return jaxdmp.discrete_params(jnp.zeros((2, 10)), jnp.zeros(2), jnp.ones(2), 1.0)


@pytest.mark.parametrize(
    "change, kwargs, message",
    [
        (dict(tau=jnp.asarray(0.0)), {}, "tau must be > 0"),
        (dict(weights=jnp.zeros((2, 9))), {}, r"weights must have shape \(\.\.\., n_dofs, n_basis=10\)"),
        (dict(goal=jnp.ones(3)), {}, r"goal must have shape \(\.\.\., n_dofs=2\)"),
        (dict(goal=jnp.array([1.0, jnp.nan])), {}, "goal contains NaN"),
        ({}, dict(dt=0.0), "dt must be > 0"),
        ({}, dict(n_steps=0), "n_steps must be a positive int"),
        ({}, dict(method="rk45"), "method must be one of"),
        ({}, dict(perturbation=jnp.zeros((5, 2))), "perturbation must have shape"),
    ],
)
def test_rollout_rejects_bad_input(change, kwargs, message):
    params = good_params()._replace(**change)
    args = dict(n_steps=20, dt=0.01) | kwargs
    with pytest.raises(ValueError, match=message):
        jaxdmp.rollout(DMP, params, **args)


def test_wrong_parameter_type_and_settings():
    rhythmic = jaxdmp.rhythmic_params(jnp.zeros((2, 10)), jnp.zeros(2), 1.0)
    with pytest.raises(TypeError, match="DiscreteDMP takes DiscreteParams"):
        jaxdmp.rollout(DMP, rhythmic, n_steps=5, dt=0.01)
    with pytest.raises(ValueError, match="formulation must be one of"):
        jaxdmp.DiscreteDMP(formulation="schaal")
    with pytest.raises(ValueError, match="n_basis must be a positive int"):
        jaxdmp.RhythmicDMP(n_basis=0)
    assert np.isclose(jaxdmp.DiscreteDMP(alpha_z=20.0).beta_z, 5.0)
