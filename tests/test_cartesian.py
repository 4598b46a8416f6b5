"""Cartesian pose DMPs (jaxdmp.cartesian): unit quaternions, goals, demos, batching, and
agreement with movement_primitives' CartesianDMP."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp.dmp import cartesian as C

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference

T = np.linspace(0.0, 1.0, 101)
S = 10 * T**3 - 15 * T**4 + 6 * T**5  # a minimum-jerk profile: at rest at both ends
AXIS = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _qmul(a, b):
    return np.asarray(C.quat_multiply(jnp.asarray(a), jnp.asarray(b)))


DEMO_Y = np.stack([np.sin(np.pi * S) + S, S**2, 0.3 * np.cos(2 * S)], -1)
DEMO_Q = np.stack([_qmul(_axis_angle([0, 0, 1], 0.8 * s),
                         _axis_angle(AXIS, 1.5 * np.sin(0.5 * np.pi * s) + 0.2)) for s in S])


def angle(a, b):
    """The largest rotation angle (rad) between two quaternion arrays."""
    return float(np.max(np.linalg.norm(np.asarray(C.orientation_error(jnp.asarray(a),
                                                                         jnp.asarray(b))), axis=-1)))


@pytest.fixture(scope="module", params=["ijspeert2013", "pastor2009"])
def fitted(request):
    dmp = C.CartesianDMP(n_basis=20, formulation=request.param)
    params = C.fit(dmp, T, DEMO_Y, DEMO_Q)
    return dmp, params, C.rollout(dmp, params, n_steps=1000, dt=1e-3)


def test_log_and_exp_are_inverse_and_q_equals_minus_q():
    v = jax.random.normal(jax.random.key(0), (64, 3))
    v = v / jnp.linalg.norm(v, axis=-1, keepdims=True) * jnp.linspace(0.0, 3.0, 64)[:, None]
    q = C.quat_exp(v)
    np.testing.assert_allclose(jnp.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(C.quat_log(q), v, atol=2e-5)
    np.testing.assert_allclose(C.quat_log(-q), v, atol=2e-5)
    # the error takes the shorter rotation: at most pi
    assert float(jnp.max(jnp.linalg.norm(C.quat_log(C.quat_exp(4.0 * v)), axis=-1))) <= np.pi + 1e-5


def test_the_quaternion_keeps_unit_norm_and_reaches_the_goal(fitted):
    dmp, params, _ = fitted
    key = jax.random.key(1)
    goals = C.quat_exp(jax.random.uniform(key, (16, 3), minval=-1.5, maxval=1.5))
    p = params._replace(q_goal=goals, weights=jnp.broadcast_to(params.weights, (16, 6, 20)))
    tr = C.rollout(dmp, p, n_steps=3000, dt=1e-3)  # three durations
    assert tr.q.shape == (16, 3001, 4)
    assert float(jnp.max(jnp.abs(jnp.linalg.norm(tr.q, axis=-1) - 1.0))) < 1e-6
    assert angle(tr.q[:, -1], goals) < 1e-3
    np.testing.assert_allclose(tr.y[:, -1], np.broadcast_to(DEMO_Y[-1], (16, 3)), atol=1e-3)
    assert float(jnp.max(jnp.linalg.norm(tr.omega[:, -1], axis=-1))) < 1e-2


def test_q_and_minus_q_are_the_same_goal(fitted):
    dmp, params, tr = fitted
    other = C.rollout(dmp, params._replace(q_goal=-params.q_goal), n_steps=1000, dt=1e-3)
    assert angle(other.q, tr.q) < 1e-5
    np.testing.assert_allclose(other.y, tr.y, atol=1e-6)


def test_the_demo_is_reproduced(fitted):
    _, _, tr = fitted
    np.testing.assert_allclose(tr.y[::10], DEMO_Y, atol=5e-3)  # m
    assert angle(tr.q[::10], DEMO_Q) < 5e-3  # rad


def test_a_new_goal_orientation_generalises_smoothly():
    """Goals rotated by 0 ... 0.6 rad from the demo's: each is reached, the paths move
    continuously with the goal (no jump between neighbouring goals), and the angular
    accelerations stay of the demo's size."""
    dmp = C.CartesianDMP(n_basis=20, formulation="pastor2009")
    params = C.fit(dmp, T, DEMO_Y, DEMO_Q)
    angles = np.linspace(0.0, 0.6, 13)
    goals = np.stack([_qmul(_axis_angle([0, 1, 0], a), DEMO_Q[-1]) for a in angles])
    p = params._replace(q_goal=jnp.asarray(goals, jnp.float32),
                        weights=jnp.broadcast_to(params.weights, (13, 6, 20)))
    tr = C.rollout(dmp, p, n_steps=1500, dt=1e-3)
    assert angle(tr.q[:, -1], goals) < 5e-3
    steps = [angle(tr.q[i + 1], tr.q[i]) for i in range(12)]  # path change per 0.05 rad
    assert max(steps) < 0.08 and max(steps) / min(steps) < 1.5
    acc = np.linalg.norm(np.diff(np.asarray(tr.omega), axis=1) / 1e-3, axis=-1).max(axis=1)
    assert acc.max() < 1.5 * acc[0]


def test_batched_equals_one_at_a_time_and_jits():
    dmp = C.CartesianDMP(n_basis=8)
    key = jax.random.key(2)
    w = 50.0 * jax.random.normal(key, (2, 3, 6, 8))
    p = jaxdmp.cartesian_params(w, jnp.zeros(3), jnp.ones(3), [1.0, 0, 0, 0],
                                C.quat_exp(jnp.asarray([0.3, -0.2, 0.5])), 0.8)
    tr = C.rollout(dmp, p, n_steps=200, dt=2e-3)
    assert tr.y.shape == (2, 3, 201, 3) and tr.q.shape == (2, 3, 201, 4)
    one = C.rollout(dmp, p._replace(weights=w[1, 2]), n_steps=200, dt=2e-3)
    np.testing.assert_allclose(tr.y[1, 2], one.y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tr.q[1, 2], one.q, rtol=1e-5, atol=1e-6)
    # step is a pure function: jit and grad through a short rollout
    s = C.initial_state(dmp, p)
    loss = jax.jit(jax.grad(lambda w: jnp.sum(C.step(dmp, p._replace(weights=w), s, 2e-3).eta)))
    assert np.all(np.isfinite(loss(w)))


def test_bad_input_names_the_argument():
    dmp = C.CartesianDMP(n_basis=8)
    p = jaxdmp.cartesian_params(jnp.zeros((6, 8)), jnp.zeros(3), jnp.ones(3), [1.0, 0, 0, 0],
                                [1.0, 0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="weights must have shape"):
        C.rollout(dmp, p._replace(weights=jnp.zeros((3, 8))), n_steps=10, dt=1e-3)
    with pytest.raises(ValueError, match="q_goal"):
        C.rollout(dmp, p._replace(q_goal=jnp.full(4, jnp.nan)), n_steps=10, dt=1e-3)
    with pytest.raises(ValueError, match="dt"):
        C.rollout(dmp, p, n_steps=10, dt=1.0)
    with pytest.raises(ValueError, match=r"y must be \(\.\.\., n, 3\)"):
        C.fit(dmp, T, DEMO_Y[:, :2], DEMO_Q)


@pytest.mark.parametrize("new_goal", [False, True])
def test_agrees_with_movement_primitives(new_goal):
    """movement_primitives' CartesianDMP with smooth scaling is this module's
    "pastor2009" (its forcing term is K times ours, which the fit absorbs), with its
    overlap of 0.8. Both run at 1 ms (theirs: RK4 for the position, Euler for the
    orientation; ours semi-implicit Euler). Measured: with the reference's own weights
    the poses differ by at most 3.9 mm and 4.1 mrad over a 1.5 m, 1.5 rad movement
    (4.3 mm and 4.9 mrad with the new goal), and with each side's fitted weights by the
    same: the fits agree, the integrators account for the gap. The reference reproduces
    the demo to 4.8 mm and 4.7 mrad, this module to 1.5 mm and 0.8 mrad. Tolerances:
    5 mm and 6 mrad with the same weights, twice that fitted."""
    from movement_primitives.dmp import CartesianDMP as Reference

    ref = Reference(execution_time=1.0, dt=1e-3, n_weights_per_dim=20, smooth_scaling=True)
    ref.imitate(T, np.hstack([DEMO_Y, DEMO_Q]))
    dmp = C.CartesianDMP(n_basis=20, formulation="pastor2009", overlap=0.8)
    params = C.fit(dmp, T, DEMO_Y, DEMO_Q)
    if new_goal:
        goal = DEMO_Y[-1] + np.array([0.2, -0.1, 0.3])
        q_goal = _qmul(_axis_angle([0, 1, 0], 0.7), DEMO_Q[-1])
        ref.configure(goal_y=np.concatenate([goal, q_goal]))
        params = params._replace(goal=jnp.asarray(goal, jnp.float32),
                                 q_goal=jnp.asarray(q_goal, jnp.float32))
    _, expected = ref.open_loop()
    tr = C.rollout(dmp, params, n_steps=1000, dt=1e-3)
    assert float(np.max(np.abs(np.asarray(tr.y) - expected[:, :3]))) < 1e-2
    assert angle(tr.q, expected[:, 3:]) < 1.2e-2
    # with the reference's own weights (times 1/K), the integrators alone
    k = dmp.alpha_z * dmp.beta_z
    w = np.vstack([ref.forcing_term_pos.weights_, ref.forcing_term_rot.weights_]) / k
    same = C.rollout(dmp, params._replace(weights=jnp.asarray(w, jnp.float32)), n_steps=1000,
                     dt=1e-3)
    assert float(np.max(np.abs(np.asarray(same.y) - expected[:, :3]))) < 5e-3
    assert angle(same.q, expected[:, 3:]) < 6e-3


def test_the_example_script_runs_and_draws(tmp_path, script):
    example = script("cartesian_pose")
    err = example.main(["--out", str(tmp_path / "pose.png")])
    assert err["position_m"] < 5e-3 and err["orientation_rad"] < 5e-3 and err["goal_rad"] < 1e-2
    assert (tmp_path / "pose.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
