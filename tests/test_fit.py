"""Imitation learning: exact recovery in the basis span, batching, resampling."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference


def rest_to_rest_demo(n=200):
    t = jnp.linspace(0.0, 1.0, n)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    y = jnp.stack([s + 0.3 * jnp.sin(2 * jnp.pi * t) ** 2, 2 * s - 0.2 * jnp.sin(3 * jnp.pi * t) * t],
                  axis=-1)
    return t, y


@pytest.mark.parametrize("form", ["ijspeert2013", "pastor2009"])
def test_forcing_term_in_the_span_is_fitted_exactly(x64, form):
    """Roll out known weights, fit the rollout (with its exact yd, ydd): same weights."""
    dmp = jaxdmp.DiscreteDMP(n_basis=8, formulation=form)
    w = 50.0 * jax.random.normal(jax.random.key(0), (2, 8))
    p = jaxdmp.discrete_params(w, start=[0.0, 1.0], goal=[1.0, -1.0], tau=1.0)
    traj = jaxdmp.rollout(dmp, p, n_steps=500, dt=2e-3, method="rk4")  # exact phase
    fitted = jaxdmp.fit(dmp, traj.t, traj.y, traj.yd, traj.ydd, method="ridge", ridge=0.0,
                        goal=p.goal, tau=1.0)
    np.testing.assert_allclose(fitted.weights, w, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fitted.start, p.start)


def test_rhythmic_forcing_in_the_span_is_fitted_exactly(x64):
    dmp = jaxdmp.RhythmicDMP(n_basis=6, alpha_z=4.0, beta_z=1.0)
    w = 10.0 * jax.random.normal(jax.random.key(1), (2, 6))
    p = jaxdmp.rhythmic_params(w, goal=[0.5, -0.5], tau=0.3, amplitude=[1.0, 2.0],
                               phase_offset=[0.0, 1.0])
    traj = jaxdmp.rollout(dmp, p, n_steps=2000, dt=1e-3)
    for method in ("ridge", "lwr"):
        fitted = jaxdmp.fit(dmp, traj.t, traj.y, traj.yd, traj.ydd, method=method, ridge=0.0,
                            goal=p.goal, tau=0.3, amplitude=p.amplitude,
                            phase_offset=p.phase_offset)
        if method == "ridge":
            np.testing.assert_allclose(fitted.weights, w, rtol=1e-6, atol=1e-6)
    # LWR recovers a constant forcing term exactly (every local model sees the same value)
    const = jaxdmp.rhythmic_params(jnp.full((2, 6), 3.0), goal=[0.0, 0.0], tau=0.3)
    traj = jaxdmp.rollout(dmp, const, n_steps=500, dt=1e-3)
    fitted = jaxdmp.fit(dmp, traj.t, traj.y, traj.yd, traj.ydd, method="lwr", goal=[0.0, 0.0],
                        tau=0.3)
    np.testing.assert_allclose(fitted.weights, 3.0, rtol=1e-8)


def test_fitted_rollout_reproduces_a_rest_to_rest_demo():
    t, y = rest_to_rest_demo()
    dmp = jaxdmp.DiscreteDMP(n_basis=20, formulation="pastor2009")
    errors = {}
    for method in ("lwr", "ridge", "gradient"):
        p = jaxdmp.fit(dmp, t, y, method=method)
        traj = jaxdmp.rollout(dmp, p, n_steps=199, dt=float(t[1] - t[0]), method="rk4")
        errors[method] = float(jnp.sqrt(jnp.mean((traj.y - y) ** 2)))
    assert errors["ridge"] < 2e-3
    assert errors["lwr"] < 5e-2
    assert errors["gradient"] <= errors["ridge"]


def test_fit_batches_demonstrations_like_a_loop():
    t, y = rest_to_rest_demo(100)
    demos = jnp.stack([y, 2.0 * y + 1.0, y[:, ::-1]])  # (3, 100, 2)
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    batch = jaxdmp.fit(dmp, t, demos, method="ridge")
    assert batch.weights.shape == (3, 2, 10)
    for i in range(3):
        single = jaxdmp.fit(dmp, t, demos[i], method="ridge")
        np.testing.assert_allclose(batch.weights[i], single.weights, rtol=1e-4, atol=1e-3)
    # Ijspeert weights are invariant to an affine change of the demonstration
    np.testing.assert_allclose(batch.weights[1], batch.weights[0], rtol=1e-3, atol=1e-2)


def test_irregular_sampling_is_resampled():
    t, y = rest_to_rest_demo(400)
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    reference = jaxdmp.fit(dmp, t, y, method="ridge")
    t_irr = jnp.sort(jax.random.uniform(jax.random.key(2), (600,), minval=0.0, maxval=1.0))
    t_irr = t_irr.at[0].set(0.0).at[-1].set(1.0)
    y_irr = jax.vmap(lambda c: jnp.interp(t_irr, t, c), 1, 1)(y)
    irregular = jaxdmp.fit(dmp, t_irr, y_irr, method="ridge", n_samples=400)
    a = jaxdmp.rollout(dmp, reference, n_steps=500, dt=2e-3).y
    b = jaxdmp.rollout(dmp, irregular, n_steps=500, dt=2e-3).y
    np.testing.assert_allclose(a, b, atol=5e-3)


def test_fit_is_jittable_and_vmappable():
    t, y = rest_to_rest_demo(100)
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    jitted = jax.jit(lambda y_: jaxdmp.fit(dmp, t, y_, method="ridge").weights)
    np.testing.assert_allclose(jitted(y), jaxdmp.fit(dmp, t, y, method="ridge").weights,
                               rtol=1e-5, atol=1e-4)
    vm = jax.vmap(jitted)(jnp.stack([y, y + 1.0]))
    assert vm.shape == (2, 2, 10)


def test_finite_differences_of_a_polynomial(x64):
    t = jnp.linspace(0.0, 1.0, 101)
    y = (t**2)[:, None]
    d = jaxdmp.finite_difference(y, 0.01)
    np.testing.assert_allclose(d[1:-1, 0], 2 * t[1:-1], atol=1e-12)
