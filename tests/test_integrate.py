"""Integration: closed forms of the unforced systems, and the integrators' orders."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp.dmp import integrate

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference


def unforced(tau=0.5, alpha_z=25.0):
    dmp = jaxdmp.DiscreteDMP(n_basis=5, alpha_z=alpha_z)
    p = jaxdmp.discrete_params(jnp.zeros((1, 5)), start=jnp.zeros(1), goal=jnp.ones(1), tau=tau)
    return dmp, p


def closed_form(t, tau=0.5, alpha_z=25.0):
    """Zero weights: tau^2 ydd = alpha_z (alpha_z / 4 (g - y) - tau yd), critically damped
    at omega = alpha_z / (2 tau); from rest at 0 towards g = 1."""
    w = alpha_z / (2 * tau)
    return 1.0 - (1.0 + w * t) * np.exp(-w * t)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_unforced_discrete_dmp_is_the_critically_damped_closed_form(method):
    dmp, p = unforced()
    dt, n = 1e-3, 1000
    traj = jaxdmp.rollout(dmp, p, n_steps=n, dt=dt, method=method)
    exact = closed_form(np.arange(n + 1) * dt)
    err = np.max(np.abs(np.asarray(traj.y[:, 0]) - exact))
    # Euler: O(dt) global error; RK4's O(dt^4) = 1e-12 is below float32 rounding over
    # 1000 steps (about 1e-6), so it is held to that
    assert err < (5e-3 if method == "euler" else 3e-6), err
    # the phase path is the integrator's own solution of tau dx = -alpha_x x (what n
    # calls of step give): Euler's recursion, or RK4's, close to the exponential
    a, k = np.log(100.0) * dt / 0.5, np.arange(n + 1)
    factor = 1 - a if method == "euler" else 1 - a + a**2 / 2 - a**3 / 6 + a**4 / 24
    np.testing.assert_allclose(np.asarray(traj.phase), factor**k, rtol=1e-4)
    if method == "rk4":
        np.testing.assert_allclose(np.asarray(traj.phase), np.exp(-a * k), rtol=1e-4)


@pytest.mark.parametrize(("method", "order", "dts"), [("euler", 1, (5e-3, 2.5e-3)),
                                                      ("rk4", 4, (2e-2, 1e-2))])
def test_integrators_converge_at_their_order(method, order, dts):
    """Halving dt divides the error at t = 0.2 s (omega t = 5) by 2^order."""
    dmp, p = unforced()
    errors = []
    for dt in dts:
        n = round(0.2 / dt)
        y = np.asarray(jaxdmp.rollout(dmp, p, n_steps=n, dt=dt, method=method).y[-1, 0])
        errors.append(abs(float(y) - closed_form(0.2)))
    rate = np.log2(errors[0] / errors[1])
    assert abs(rate - order) < 0.3, (errors, rate)


def test_rhythmic_phase_advances_at_one_over_tau():
    dmp = jaxdmp.RhythmicDMP(n_basis=6)
    p = jaxdmp.rhythmic_params(jnp.zeros((2, 6)), goal=jnp.zeros(2), tau=0.25)
    traj = jaxdmp.rollout(dmp, p, n_steps=400, dt=1e-3)
    np.testing.assert_allclose(np.asarray(traj.phase), np.asarray(traj.t) / 0.25, rtol=1e-5,
                               atol=1e-6)


def test_unchecked_rollout_equals_the_checked_one():
    dmp, p = unforced()
    a = jaxdmp.rollout(dmp, p, n_steps=50, dt=1e-2, method="rk4")
    b = integrate.rollout_unchecked(dmp, p, None, 1e-2, 50, "rk4", None, 1.0, True)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
