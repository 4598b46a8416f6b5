"""DMPs that end in motion (jaxdmp.final_velocity): the end-point velocity, rest after
tau, batching, and agreement with movement_primitives' DMPWithFinalVelocity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp.dmp import final_velocity as F

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference

T = np.linspace(0.0, 1.0, 101)
DEMO = np.stack([T**3, 2 * T**3 - T**4, np.sin(T**3)], -1)  # at rest at 0, moving at 1 s
DMP = F.FinalVelocityDMP(n_basis=20, overlap=0.8)


@pytest.fixture(scope="module")
def params():
    return F.fit(DMP, T, DEMO)


def test_the_demo_is_reproduced_and_passes_its_goal_at_its_velocity(params):
    tr = F.rollout(DMP, params, n_steps=1000, dt=1e-3)
    np.testing.assert_allclose(tr.y[::10], DEMO, atol=2e-3)
    demo_velocity = np.gradient(DEMO, T, axis=0)[-1]  # (3, 2, 3 cos 1) up to the differences
    np.testing.assert_allclose(params.goal_velocity, demo_velocity, rtol=1e-3)
    np.testing.assert_allclose(tr.yd[-1], demo_velocity, rtol=1e-2, atol=1e-2)


def test_new_goals_and_goal_velocities_are_met_at_tau_then_it_comes_to_rest(params):
    """Measured over 8 random goals and velocities up to 3 units/s: the velocity at tau
    within 0.008, the position within 0.001; two durations later at rest at the goal."""
    gv = jax.random.uniform(jax.random.key(0), (8, 3), minval=-3.0, maxval=3.0)
    g = params.goal + jax.random.uniform(jax.random.key(1), (8, 3), minval=-0.5, maxval=0.5)
    tr = F.rollout(DMP, params._replace(goal=g, goal_velocity=gv), n_steps=3000, dt=1e-3)
    assert tr.y.shape == (8, 3001, 3)
    np.testing.assert_allclose(tr.yd[:, 1000], gv, atol=2e-2)
    np.testing.assert_allclose(tr.y[:, 1000], g, atol=5e-3)
    np.testing.assert_allclose(tr.y[:, -1], g, atol=1e-3)
    np.testing.assert_allclose(tr.yd[:, -1], 0.0, atol=1e-3)


def test_the_moving_goal_is_the_quintic_with_its_end_conditions(params):
    p = params._replace(goal_velocity=jnp.asarray([1.0, -2.0, 0.5]))
    g, gd, gdd = F.moving_goal(p, jnp.asarray([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(g[0], p.start, atol=1e-6)
    np.testing.assert_allclose(g[1], p.goal, atol=1e-6)
    np.testing.assert_allclose(gd[1], p.goal_velocity, atol=1e-5)
    np.testing.assert_allclose(gdd[1], 0.0, atol=1e-4)
    np.testing.assert_allclose(np.stack([gd[0], gdd[0], gd[2], gdd[2]]), 0.0, atol=1e-6)


def test_batched_fits_equal_one_at_a_time_and_bad_input_is_named():
    demos = np.stack([DEMO, 2.0 * DEMO])
    both = F.fit(DMP, T, demos)
    second = F.fit(DMP, T, demos[1])
    np.testing.assert_allclose(both.weights[1], second.weights, rtol=1e-4, atol=1e-3)
    with pytest.raises(ValueError, match=r"y \(\.\.\., n, n_dofs\); got \(101,\) and \(100, 3\)"):
        F.fit(DMP, T, DEMO[:-1])
    with pytest.raises(ValueError, match="goal_velocity"):
        F.rollout(DMP, second._replace(goal_velocity=jnp.full(3, jnp.inf)), n_steps=5, dt=1e-3)


@pytest.mark.parametrize("new_goal", [False, True])
def test_agrees_with_movement_primitives(params, new_goal):
    """The same model as movement_primitives' DMPWithFinalVelocity, both at 1 ms. It
    takes the goal's acceleration from the demo (here about 6, 0 and -3.9 units/s^2 at
    the end) where this module takes 0, and differences the demo one-sidedly. Measured:
    the rollouts differ by at most 2.5e-3 units (demo goal) and 2.2e-3 (a new goal and
    goal velocity); this module reproduces the demo to 0.6e-3, the reference to
    2.5e-3."""
    from movement_primitives.dmp import DMPWithFinalVelocity

    ref = DMPWithFinalVelocity(n_dims=3, execution_time=1.0, dt=1e-3, n_weights_per_dim=20,
                               int_dt=1e-3)
    ref.imitate(T, DEMO)
    p = params
    if new_goal:
        g, gv = DEMO[-1] + np.array([0.3, -0.2, 0.1]), np.array([2.0, 3.0, -1.0])
        ref.configure(goal_y=g, goal_yd=gv)
        p = params._replace(goal=jnp.asarray(g, jnp.float32), goal_velocity=jnp.asarray(gv, jnp.float32))
    _, expected = ref.open_loop()
    tr = F.rollout(DMP, p, n_steps=1000, dt=1e-3)
    assert float(np.max(np.abs(np.asarray(tr.y) - expected))) < 5e-3


def test_the_example_script_runs_and_draws(tmp_path, script):
    example = script("final_velocity")
    out = example.main(["--out", str(tmp_path / "fv.png")])
    assert out["max_velocity_error"] < 2e-2 and out["demo_error"] < 2e-3
    assert (tmp_path / "fv.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
