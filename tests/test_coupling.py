"""Coupling terms (jaxdmp.coupling): obstacle avoidance against movement_primitives, its
margin and goal, zero without obstacles, batching and gradients."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp.dmp import coupling

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference

DMP = jaxdmp.DiscreteDMP(n_basis=10)


def straight(d, batch=()):
    """Zero weights from the origin to (1, ..., 1): a straight line, 1 s."""
    return jaxdmp.discrete_params(jnp.zeros(batch + (d, 10)), jnp.zeros(d), jnp.ones(d), 1.0)


def min_distance(y, obstacles):
    return np.min(np.linalg.norm(np.asarray(y)[..., :, None, :] - np.asarray(obstacles)[..., None, :, :],
                                 axis=-1), axis=(-2, -1))


@pytest.mark.parametrize("d", [2, 3])
def test_the_acceleration_is_movement_primitives(d):
    from movement_primitives.dmp._coupling_terms import (
        obstacle_avoidance_acceleration_2d,
        obstacle_avoidance_acceleration_3d,
    )

    ref = obstacle_avoidance_acceleration_2d if d == 2 else obstacle_avoidance_acceleration_3d
    rng = np.random.default_rng(d)
    y, yd, o = (rng.normal(size=(64, d)) for _ in range(3))
    ours = coupling.steering_angle(jnp.asarray(y), jnp.asarray(yd), jnp.asarray(o)[:, None],
                                   1000.0, 20.0 / math.pi)
    expected = np.stack([ref(*a) for a in zip(y, yd, o, strict=True)])
    np.testing.assert_allclose(ours, expected, rtol=2e-4, atol=1e-3)


@pytest.mark.parametrize("d", [2, 3])
def test_a_coupled_rollout_is_movement_primitives(d):
    from movement_primitives.dmp import (
        DMP as Reference,
    )
    from movement_primitives.dmp import (
        CouplingTermObstacleAvoidance2D,
        CouplingTermObstacleAvoidance3D,
    )

    obstacle = np.array([0.5, 0.45, 0.55][:d])
    term = (CouplingTermObstacleAvoidance2D if d == 2 else CouplingTermObstacleAvoidance3D)(obstacle)
    ref = Reference(n_dims=d, execution_time=1.0, dt=1e-3, n_weights_per_dim=10, int_dt=1e-3)
    ref.configure(start_y=np.zeros(d), goal_y=np.ones(d))
    _, expected = ref.open_loop(run_t=2.0, coupling_term=term, step_function="rk4")
    tr = jaxdmp.rollout(DMP, straight(d), n_steps=2000, dt=1e-3, method="rk4",
                        coupling=coupling.ObstacleAvoidance(jnp.asarray(obstacle)[None]))
    np.testing.assert_allclose(tr.y, expected, atol=1e-4)


@pytest.mark.parametrize("d", [2, 3])
def test_rollouts_keep_a_margin_and_still_reach_the_goal(d):
    """Sixteen rollouts, each with its own two obstacles within 5 cm of the straight
    path: the free paths pass within 5 cm, the coupled ones keep 10 cm and end at the
    goal."""
    key = jax.random.key(d)
    along = jax.random.uniform(key, (16, 2, 1), minval=0.3, maxval=0.7)
    off = jax.random.uniform(jax.random.fold_in(key, 1), (16, 2, d), minval=-0.03, maxval=0.03)
    obstacles = along * jnp.ones(d) + off
    params = straight(d, (16,))
    free = jaxdmp.rollout(DMP, params, n_steps=2000, dt=1e-3)
    tr = jaxdmp.rollout(DMP, params, n_steps=2000, dt=1e-3,
                        coupling=coupling.ObstacleAvoidance(obstacles))
    assert tr.y.shape == (16, 2001, d)
    assert np.all(min_distance(free.y, obstacles) < 0.05)
    assert np.all(min_distance(tr.y, obstacles) > 0.1)
    np.testing.assert_allclose(tr.y[:, -1], np.ones((16, d)), atol=2e-3)


def test_with_no_obstacle_the_coupling_is_zero():
    none = coupling.ObstacleAvoidance(jnp.zeros((0, 2)))
    params = jaxdmp.discrete_params(30.0 * jax.random.normal(jax.random.key(0), (2, 10)),
                                    jnp.zeros(2), jnp.ones(2), 1.0)
    state = jaxdmp.initial_state(DMP, params)._replace(z=jnp.asarray([0.3, -0.2]))
    assert np.all(np.asarray(none.terms(DMP, params, state).z) == 0.0)
    a = jaxdmp.rollout(DMP, params, n_steps=500, dt=1e-3, method="rk4")
    b = jaxdmp.rollout(DMP, params, n_steps=500, dt=1e-3, method="rk4", coupling=none)
    np.testing.assert_allclose(b.y, a.y, atol=1e-5)
    np.testing.assert_allclose(b.ydd, a.ydd, rtol=1e-4, atol=1e-2)


def test_step_takes_the_coupling_and_it_is_differentiable():
    obstacles = jnp.asarray([[0.5, 0.45]])
    params = straight(2)
    state = jaxdmp.initial_state(DMP, params)._replace(z=jnp.asarray([0.5, 0.5]))
    stepped = jaxdmp.step(DMP, params, state, 1e-3, coupling=coupling.ObstacleAvoidance(obstacles))
    plain = jaxdmp.step(DMP, params, state, 1e-3)
    assert float(jnp.linalg.norm(stepped.z - plain.z)) > 0  # it steers

    def clearance(o):  # a smooth minimum distance of the coupled path to the obstacle
        tr = jaxdmp.rollout(DMP, params, n_steps=1000, dt=1e-3,
                            coupling=coupling.ObstacleAvoidance(o[None]))
        dist = jnp.linalg.norm(tr.y - o, axis=-1)
        return -0.01 * jax.nn.logsumexp(-dist / 0.01)

    g = jax.grad(clearance)(obstacles[0])
    assert np.all(np.isfinite(g)) and float(jnp.linalg.norm(g)) > 0


def test_bad_obstacles_are_named():
    with pytest.raises(ValueError, match="2-D or 3-D"):
        coupling.steering_angle(jnp.zeros(4), jnp.ones(4), jnp.zeros((1, 4)), 1.0, 1.0)
    with pytest.raises(ValueError, match=r"obstacles must be \(\.\.\., n_obstacles, 2\)"):
        jaxdmp.rollout(DMP, straight(2), n_steps=10, dt=1e-3,
                       coupling=coupling.ObstacleAvoidance(jnp.zeros((1, 3))))


def test_the_example_script_runs_and_draws(tmp_path, script):
    example = script("obstacle_avoidance")
    out = example.main(["--out", str(tmp_path / "oa.png")])
    assert min(out["clearance"]) > 0.05 > max(out["free_clearance"]) and out["goal_error"] < 1e-3
    assert (tmp_path / "oa.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_phase_coupling_synchronises_at_the_closed_form_rate():
    """A rhythmic DMP coupled to a measured oscillator of the same period:
    tan(psi / 2) = tan(psi0 / 2) exp(-k t / tau) for the phase difference psi."""
    dmp = jaxdmp.RhythmicDMP(n_basis=6)
    tau, k, dt = 0.5, 2.0, 1e-3
    params = jaxdmp.rhythmic_params(jnp.zeros((1, 6)), jnp.zeros(1), tau)
    psi0 = jnp.asarray([0.5, 1.5, 2.5])  # three runs at once
    state = jaxdmp.initial_state(dmp, params)._replace(phase=psi0, y=jnp.zeros((3, 1)),
                                                       z=jnp.zeros((3, 1)))
    step = jax.jit(lambda s, m: jaxdmp.dmp.integrate._step(dmp, params, s, dt, "rk4",
                                                        coupling.PhaseCoupling(m, k)))
    measured = jnp.zeros(3)
    for _ in range(1000):  # 1 s = 2 tau; the measured phase held at each step's midpoint
        state = step(state, measured + 0.5 * dt / tau)
        measured = jnp.mod(measured + dt / tau, 2 * jnp.pi)
    psi = jnp.angle(jnp.exp(1j * (state.phase - measured)))
    expected = 2 * jnp.arctan(jnp.tan(psi0 / 2) * jnp.exp(-k * 1.0 / tau))
    np.testing.assert_allclose(psi, expected, atol=1e-4)


def test_phase_stopping_holds_the_phase_while_the_error_is_large():
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    params = straight(2)
    state = jaxdmp.initial_state(dmp, params)
    stuck = coupling.PhaseStopping(jnp.asarray([-1.0, -1.0]), alpha_e=1e4)  # 1.4 m behind
    free_state, held_state = state, state
    for _ in range(200):
        free_state = jaxdmp.step(dmp, params, free_state, 1e-3)
        held_state = jaxdmp.step(dmp, params, held_state, 1e-3, coupling=stuck)
    assert float(free_state.phase) < 0.45  # x = exp(-alpha_x 0.2): 0.40
    assert float(held_state.phase) > 0.999  # it waits (rate divided by 1 + 2e4)
    # no error: the plain canonical system
    exact = coupling.PhaseStopping(state.y, alpha_e=1e4).terms(dmp, params, state)
    assert float(exact.phase) == 0.0


def test_a_phase_reset_lands_on_its_phase():
    dmp = jaxdmp.RhythmicDMP(n_basis=6)
    params = jaxdmp.rhythmic_params(jnp.zeros((3, 1, 6)), jnp.zeros((3, 1)), 0.5)
    state = jaxdmp.initial_state(dmp, params)._replace(phase=jnp.asarray([0.3, 2.0, 5.0]))
    out = coupling.reset_phase(state, jnp.asarray([True, False, True]), jnp.pi)
    np.testing.assert_array_equal(out.phase, [np.float32(np.pi), 2.0, np.float32(np.pi)])
    np.testing.assert_array_equal(out.y, state.y)


# --- balance feedback: posture, foot placement, slope lean -----------------------------

RHYTHMIC = jaxdmp.RhythmicDMP(n_basis=4)
# two legs whose hips are DoFs 0 and 1 of four (the walker's order); leg 1's hip is
# mirrored, so its shifts change sign
LEGS = jnp.asarray([[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0]])
K = RHYTHMIC.alpha_z * RHYTHMIC.beta_z


def rhythmic_state(batch=()):
    p = jaxdmp.rhythmic_params(jnp.zeros(batch + (4, 4)), jnp.zeros(batch + (4,)),
                               jnp.full(batch, 0.1))
    return p, jaxdmp.initial_state(RHYTHMIC, p)


def test_posture_shifts_the_stance_hips_by_its_closed_form():
    p, s = rhythmic_state()
    c = coupling.Posture(pitch=jnp.asarray(0.1), pitch_rate=jnp.asarray(-0.5),
                         stance=jnp.asarray([1.0, 0.0]), legs=LEGS, kp=2.0, kd=0.3,
                         target=jnp.asarray(-0.05))
    shift = 2.0 * (-0.05 - 0.1) - 0.3 * (-0.5)  # kp (target - pitch) - kd rate
    np.testing.assert_allclose(c.terms(RHYTHMIC, p, s).z, K * np.array([shift, 0, 0, 0]),
                               rtol=1e-6)
    swapped = c._replace(stance=jnp.asarray([0.0, 1.0]))  # the other leg, mirrored
    np.testing.assert_allclose(swapped.terms(RHYTHMIC, p, s).z, K * np.array([0, -shift, 0, 0]),
                               rtol=1e-6)


def test_foot_placement_shifts_the_swing_hips_by_its_closed_form():
    p, s = rhythmic_state()
    c = coupling.FootPlacement(offset=jnp.asarray(0.12), velocity=jnp.asarray(0.9),
                               swing=jnp.asarray([0.0, 1.0]), legs=LEGS, cd=1.5, cv=0.4,
                               offset_ref=0.02, velocity_ref=0.7)
    shift = 1.5 * (0.12 - 0.02) + 0.4 * (0.9 - 0.7)
    np.testing.assert_allclose(c.terms(RHYTHMIC, p, s).z, K * np.array([0, -shift, 0, 0]),
                               rtol=1e-6)


def test_the_slope_lean_and_its_pitch_target():
    p, s = rhythmic_state()
    lean = coupling.SlopeLean(slope=jnp.asarray(0.1), legs=LEGS, k=0.5)
    np.testing.assert_allclose(lean.terms(RHYTHMIC, p, s).z, K * 0.05 * np.array([1, -1, 0, 0]),
                               rtol=1e-6)
    np.testing.assert_allclose(coupling.slope_lean_target(jnp.asarray(0.1), 0.5), -0.05)


def test_the_slope_shift_moves_each_goal_by_its_own_gain():
    p, s = rhythmic_state((2,))
    k = jnp.asarray([0.5, -1.0, 2.0, 0.0])
    c = coupling.SlopeShift(slope=jnp.asarray([0.1, -0.05]), k=k)
    want = K * np.array([[0.05, -0.1, 0.2, 0.0], [-0.025, 0.05, -0.1, 0.0]])
    np.testing.assert_allclose(c.terms(RHYTHMIC, p, s).z, want, rtol=1e-6)
    # the DMP settles at g + k slope (zero weights: a fixed point)
    traj = jaxdmp.rollout(RHYTHMIC, *rhythmic_state()[:1], n_steps=400, dt=0.005,
                          coupling=coupling.SlopeShift(jnp.asarray(0.1), k))
    np.testing.assert_allclose(traj.y[-1], 0.1 * np.asarray(k), atol=1e-4)


def test_balance_terms_are_zero_without_an_error():
    p, s = rhythmic_state()
    zero = jnp.zeros(())
    terms = (coupling.Posture(jnp.asarray(0.2), zero, jnp.ones(2), LEGS, 3.0, 0.2,
                              jnp.asarray(0.2)),
             coupling.FootPlacement(jnp.asarray(0.05), jnp.asarray(0.8), jnp.ones(2), LEGS,
                                    2.0, 0.5, 0.05, 0.8),
             coupling.SlopeLean(zero, LEGS, 1.0),
             coupling.SlopeShift(zero, jnp.asarray([1.0, -2.0, 0.5, 3.0])),
             # gains of zero: nothing, whatever the errors
             coupling.Posture(jnp.asarray(0.3), jnp.asarray(1.0), jnp.ones(2), LEGS),
             coupling.FootPlacement(jnp.asarray(0.3), jnp.asarray(1.0), jnp.ones(2), LEGS))
    for c in terms:
        np.testing.assert_array_equal(c.terms(RHYTHMIC, p, s).z, np.zeros(4))
    # and a stepped DMP with them is the uncoupled one
    free = jaxdmp.step(RHYTHMIC, p, s, 0.01)
    coupled = jaxdmp.step(RHYTHMIC, p, s, 0.01, coupling=coupling.Sum(terms))
    np.testing.assert_array_equal(coupled.y, free.y)


def test_a_goal_shift_moves_the_limit_cycle_by_it():
    """K delta on tau dz: the DMP settles at g + delta (zero weights: a fixed point)."""
    p, s = rhythmic_state()
    c = coupling.SlopeLean(slope=jnp.asarray(0.2), legs=LEGS, k=1.0)
    traj = jaxdmp.rollout(RHYTHMIC, p, n_steps=400, dt=0.005, coupling=c)
    np.testing.assert_allclose(traj.y[-1], [0.2, -0.2, 0.0, 0.0], atol=1e-4)


def test_the_sum_of_couplings_adds_their_terms_and_batches():
    p, s = rhythmic_state((3,))
    pitch = jnp.asarray([0.0, 0.1, -0.2])
    post = coupling.Posture(pitch, jnp.zeros(3), jnp.ones((3, 2)), LEGS, 1.0)
    place = coupling.FootPlacement(jnp.asarray([0.1, 0.0, 0.2]), jnp.zeros(3),
                                   jnp.ones((3, 2)), LEGS, cd=2.0)
    phase = coupling.PhaseCoupling(jnp.asarray([1.0, 0.0, 2.0]), 2.0)
    total = coupling.Sum((post, place, phase)).terms(RHYTHMIC, p, s)
    parts = [c.terms(RHYTHMIC, p, s) for c in (post, place, phase)]
    np.testing.assert_allclose(total.z, parts[0].z + parts[1].z, rtol=1e-6)
    np.testing.assert_allclose(total.phase, parts[2].phase, rtol=1e-6)
    assert total.z.shape == (3, 4)


def test_balance_gains_have_finite_gradients():
    p, s = rhythmic_state()

    def final(gains):
        kp, kd, cd, cv, k = gains[:5]
        c = coupling.Sum((
            coupling.Posture(jnp.asarray(0.1), jnp.asarray(0.3), jnp.asarray([1.0, 0.0]), LEGS,
                             kp, kd, coupling.slope_lean_target(jnp.asarray(0.05), k)),
            coupling.FootPlacement(jnp.asarray(0.1), jnp.asarray(0.5), jnp.asarray([0.0, 1.0]),
                                   LEGS, cd, cv),
            coupling.SlopeShift(jnp.asarray(0.05), gains[5:9]),
            coupling.SlipResponse(jnp.asarray(0.2), jnp.asarray([0.0, 1.0]), LEGS, gains[9],
                                  gains[10])))
        traj = jaxdmp.rollout(RHYTHMIC, p, n_steps=50, dt=0.01, coupling=c)
        return jnp.sum(traj.y[-1] ** 2) + traj.phase[-1]

    g = jax.grad(final)(jnp.asarray([1.0, 0.1, 1.0, 0.2, 0.5, 0.3, -0.2, 0.4, 0.1, 0.3, 0.5]))
    assert np.all(np.isfinite(g)) and np.all(g != 0)


def test_the_slip_response_shortens_and_slows_the_steps_by_its_closed_form():
    p, s = rhythmic_state()
    c = coupling.SlipResponse(slip=jnp.asarray(0.2), swing=jnp.asarray([0.0, 1.0]), legs=LEGS,
                              k_step=0.5, k_cadence=1.5)
    t = c.terms(RHYTHMIC, p, s)
    # the swing leg's hip (leg 1, mirrored) moves its foot back by k_step slip = 0.1 rad
    np.testing.assert_allclose(t.z, K * np.array([0, 0.1, 0, 0]), rtol=1e-6)
    np.testing.assert_allclose(t.phase, -0.3, rtol=1e-6)  # tau dphi = 1 - k_cadence slip
    # the slowing is clipped: the phase never stops or reverses
    fast = c._replace(slip=jnp.asarray(5.0)).terms(RHYTHMIC, p, s)
    np.testing.assert_allclose(fast.phase, -coupling.SlipResponse.MAX_SLOWING)
    # no slip, or no gains: nothing
    for quiet in (c._replace(slip=jnp.zeros(())),
                  coupling.SlipResponse(jnp.asarray(0.4), jnp.ones(2), LEGS)):
        t = quiet.terms(RHYTHMIC, p, s)
        np.testing.assert_array_equal(t.z, np.zeros(4))
        assert float(t.phase) == 0.0
    # stepped: the phase advances at (1 - k_cadence slip) / tau
    free = jaxdmp.step(RHYTHMIC, p, s, 0.01)
    slowed = jaxdmp.step(RHYTHMIC, p, s, 0.01, coupling=c)
    np.testing.assert_allclose(slowed.phase / free.phase, 0.7, rtol=1e-5)


def _rotation_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_contact_slip_reads_sliding_and_not_rolling():
    """A round foot of radius r: rolling without slipping (its centre moves r dtheta, it
    turns by dtheta) reads 0; sliding at v reads v; sinking or lifting reads 0; sliding
    sideways counts too (the horizontal speed)."""
    r, dt, dtheta = 0.2, 0.01, 0.05
    up = jnp.asarray([0.0, 0.0, 1.0])
    center = np.array([[0.3, 0.1, r], [-0.1, -0.1, r]])
    point = center - np.array([0.0, 0.0, r])
    rot = np.stack([_rotation_y(0.3), np.eye(3)])

    def slip(center_next, rot_next):
        return np.asarray(coupling.contact_slip(jnp.asarray(point), jnp.asarray(center),
                                                jnp.asarray(rot), jnp.asarray(center_next),
                                                jnp.asarray(rot_next), up, dt))

    # rolling forward: about +y, a positive turn carries the bottom point backwards, so
    # the centre moves forward by r dtheta
    roll = np.stack([_rotation_y(dtheta) @ m for m in rot])
    # (over a finite turn the point follows the cycloid: r (dtheta - sin dtheta) / dt,
    # 4e-4 m/s here)
    cycloid = r * (dtheta - math.sin(dtheta)) / dt
    np.testing.assert_allclose(slip(center + [r * dtheta, 0.0, 0.0], roll), cycloid, rtol=0.05)
    np.testing.assert_allclose(slip(center + [0.004, 0.0, 0.0], rot), 0.4, rtol=1e-4)
    np.testing.assert_allclose(slip(center + [0.0, 0.0, -0.001], rot), 0.0, atol=1e-4)
    np.testing.assert_allclose(slip(center + [0.003, 0.004, 0.0], rot), 0.5, rtol=1e-4)
    # batched over episodes, and finite gradients at rest
    batch = jnp.broadcast_to(jnp.asarray(point), (3,) + point.shape)
    assert coupling.contact_slip(batch, batch + r * up, jnp.asarray(rot), batch + r * up,
                                 jnp.asarray(rot), up, dt).shape == (3, 2)
    g = jax.grad(lambda x: jnp.sum(coupling.contact_slip(
        jnp.asarray(point), jnp.asarray(center), jnp.asarray(rot), x, jnp.asarray(rot), up,
        dt)))(jnp.asarray(center))
    assert np.all(np.isfinite(g))


@pytest.mark.parametrize("degrees", [-6.0, 0.0, 3.0])
def test_the_ground_slope_of_feet_on_an_incline(degrees):
    """Feet on a plane inclined by theta, measured against a gravity tilted by theta (the
    suite's slopes): the slope is theta, whichever foot is ahead."""
    th = math.radians(degrees)
    up = jnp.asarray([math.sin(th), 0.0, math.cos(th)])
    forward = jnp.asarray([math.cos(th), 0.0, -math.sin(th)])
    points = jnp.asarray([[0.3, 0.1, 0.05], [-0.1, -0.1, 0.05]])  # on the floor, z = radius
    for landed in ([1.0, 0.0], [0.0, 1.0]):
        slope, valid = coupling.ground_slope(points, up, forward, jnp.ones(2), jnp.asarray(landed))
        assert bool(valid)
        np.testing.assert_allclose(slope, th, atol=1e-6)
    _, valid = coupling.ground_slope(points, up, forward, jnp.asarray([1.0, 0.0]),
                                     jnp.asarray([1.0, 0.0]))
    assert not bool(valid)  # no other foot down: no measurement
    est = coupling.low_pass(jnp.asarray(0.0), jnp.asarray(th), jnp.asarray(True), 0.3)
    np.testing.assert_allclose(est, 0.3 * th, atol=1e-7)


@pytest.mark.parametrize("degrees", [-6.0, 0.0, 3.0])
def test_the_normal_slope_of_a_floor_under_tilted_gravity(degrees):
    """The floor's normal (world z), of either sign, against a gravity tilted by theta
    (the suite's slopes): the slope is theta; a sideways part of the normal does not
    count; batched, with finite gradients."""
    th = math.radians(degrees)
    up = jnp.asarray([math.sin(th), 0.0, math.cos(th)])
    forward = jnp.asarray([math.cos(th), 0.0, -math.sin(th)])
    z = jnp.asarray([0.0, 0.0, 1.0])
    np.testing.assert_allclose(coupling.normal_slope(z, up, forward), th, atol=1e-6)
    np.testing.assert_allclose(coupling.normal_slope(-z, up, forward), th, atol=1e-6)
    sideways = jnp.asarray([0.0, math.sin(0.3), math.cos(0.3)])  # tilted about x
    np.testing.assert_allclose(coupling.normal_slope(sideways, up, forward), th, atol=1e-6)
    # a plane that rises by phi along x, under upright gravity: phi
    phi = 0.1
    rising = jnp.asarray([[-math.sin(phi), 0.0, math.cos(phi)]] * 3)
    upright, x = jnp.asarray([0.0, 0.0, 1.0]), jnp.asarray([1.0, 0.0, 0.0])
    np.testing.assert_allclose(coupling.normal_slope(rising, upright, x), [phi] * 3, atol=1e-6)
    g = jax.grad(lambda n: coupling.normal_slope(n, up, forward))(jnp.asarray([0.1, 0.0, 1.0]))
    assert np.all(np.isfinite(g))
