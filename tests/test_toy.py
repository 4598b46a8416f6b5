"""The report's toy signal: its closed-form derivatives and its period."""

import jax.numpy as jnp
import numpy as np

from jaxdmp.tasks import toy


def test_derivatives_are_the_signals():
    t = jnp.linspace(0.0, 1.0, 20001, dtype=jnp.float32)
    y, yd, ydd = (np.asarray(a, np.float64) for a in toy.toy_signal(t))
    dt = float(t[1] - t[0])
    np.testing.assert_allclose(np.gradient(y, dt)[5:-5], yd[5:-5], atol=2e-3 * np.abs(yd).max())
    np.testing.assert_allclose(np.gradient(yd, dt)[5:-5], ydd[5:-5],
                               atol=2e-3 * np.abs(ydd).max())


def test_period_and_tau():
    t = jnp.linspace(0.0, 1.0, 101)
    for a, b in zip(toy.toy_signal(t), toy.toy_signal(t + toy.PERIOD), strict=True):
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-4)  # float32 at t ~ 1-2
    np.testing.assert_allclose(2 * np.pi * float(toy.TAU), toy.PERIOD, rtol=1e-6)
