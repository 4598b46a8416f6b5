"""Properties of the DMP dynamics: attractor, invariances, limit cycle."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp

# compared with references (closed forms, movement_primitives): CI runs them
# again with the CPU speed-ups off
pytestmark = pytest.mark.reference

DT = 2e-3
FORMS = ["ijspeert2013", "pastor2009"]


def random_discrete(key, dmp, n_dofs=3, scale=200.0):
    k1, k2, k3 = jax.random.split(key, 3)
    return jaxdmp.discrete_params(
        weights=scale * jax.random.normal(k1, (n_dofs, dmp.n_basis)),
        start=jax.random.uniform(k2, (n_dofs,), minval=-1, maxval=1),
        goal=jax.random.uniform(k3, (n_dofs,), minval=1, maxval=2),
        tau=1.0,
    )


@pytest.mark.parametrize("form", FORMS)
def test_discrete_converges_to_goal(form):
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation=form)
    params = random_discrete(jax.random.key(0), dmp)
    traj = jaxdmp.rollout(dmp, params, n_steps=1500, dt=DT, method="rk4")  # 3 tau
    np.testing.assert_allclose(traj.y[-1], params.goal, atol=1e-3)
    np.testing.assert_allclose(traj.yd[-1], 0.0, atol=1e-2)
    assert np.abs(traj.y - params.goal).max() > 0.5  # it did move


def test_ijspeert_self_similar_under_new_start_and_goal():
    """Same weights, new (y0, g): the movement is the old one mapped affinely."""
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation="ijspeert2013")
    p = random_discrete(jax.random.key(1), dmp)
    q = p._replace(start=p.start - 0.7, goal=3.0 * p.goal)
    a, b = (jaxdmp.rollout(dmp, x, n_steps=500, dt=DT, method="rk4") for x in (p, q))
    ratio = (q.goal - q.start) / (p.goal - p.start)
    np.testing.assert_allclose(b.y, q.start + ratio * (a.y - p.start), atol=2e-4)


def test_pastor_invariant_under_translation():
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation="pastor2009")
    p = random_discrete(jax.random.key(2), dmp, scale=2.0)
    q = p._replace(start=p.start + 5.0, goal=p.goal + 5.0)
    a, b = (jaxdmp.rollout(dmp, x, n_steps=500, dt=DT, method="rk4") for x in (p, q))
    np.testing.assert_allclose(b.y, a.y + 5.0, atol=1e-4)


def test_pastor_reaches_a_goal_equal_to_start():
    """Where Ijspeert's forcing vanishes (g = y0), Pastor's still shapes the path."""
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation="pastor2009")
    p = random_discrete(jax.random.key(3), dmp, scale=2.0)._replace(goal=jnp.zeros(3),
                                                                    start=jnp.zeros(3))
    traj = jaxdmp.rollout(dmp, p, n_steps=1500, dt=DT, method="rk4")
    assert np.abs(traj.y).max() > 0.05
    np.testing.assert_allclose(traj.y[-1], 0.0, atol=1e-3)


@pytest.mark.parametrize("form", FORMS)
def test_time_scaling_stretches_the_rollout(form):
    """tau -> 2 tau with the same weights gives y'(2t) = y(t) and yd'(2t) = yd(t)/2."""
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation=form)
    p = random_discrete(jax.random.key(4), dmp)
    a = jaxdmp.rollout(dmp, p, n_steps=500, dt=DT, method="rk4")
    b = jaxdmp.rollout(dmp, p._replace(tau=2.0 * p.tau), n_steps=1000, dt=DT, method="rk4")
    np.testing.assert_allclose(b.y[::2], a.y, atol=1e-4)
    np.testing.assert_allclose(b.yd[::2], a.yd / 2, atol=1e-3)


@pytest.mark.parametrize("form", FORMS)
def test_recovers_from_a_push(form):
    dmp = jaxdmp.DiscreteDMP(n_basis=10, formulation=form)
    p = random_discrete(jax.random.key(5), dmp)
    push = jnp.zeros((1500, 3)).at[250].set(jnp.array([0.5, -0.5, 0.3]))
    free = jaxdmp.rollout(dmp, p, n_steps=1500, dt=DT, method="rk4")
    pushed = jaxdmp.rollout(dmp, p, n_steps=1500, dt=DT, method="rk4", perturbation=push)
    gap = np.abs(np.asarray(pushed.y - free.y)).max(axis=-1)
    assert gap[252] > 0.25  # the push moved it
    assert gap[-1] < 1e-3 * gap[252]  # and the attractor pulled it back
    np.testing.assert_allclose(pushed.y[-1], p.goal, atol=1e-3)


def rhythmic_setup(n_dofs=2, tau=0.2):
    dmp = jaxdmp.RhythmicDMP(n_basis=8, alpha_z=10.0)
    w = 30.0 * jax.random.normal(jax.random.key(6), (n_dofs, 8))
    return dmp, jaxdmp.rhythmic_params(w, goal=jnp.arange(n_dofs) * 1.0, tau=tau)


def test_rhythmic_is_periodic_with_period_2pi_tau():
    dmp, p = rhythmic_setup()
    period_steps = round(2 * np.pi * 0.2 / 1e-3)
    dt = 2 * np.pi * 0.2 / period_steps
    traj = jaxdmp.rollout(dmp, p, n_steps=6 * period_steps, dt=dt, method="rk4")
    last, before = traj.y[-period_steps:], traj.y[-2 * period_steps:-period_steps]
    np.testing.assert_allclose(last, before, atol=1e-4)
    assert np.ptp(np.asarray(last), axis=0).min() > 0.05  # it oscillates


def test_rhythmic_returns_to_its_limit_cycle_after_a_push():
    dmp, p = rhythmic_setup()
    n = 5000
    push = jnp.zeros((n, 2)).at[1500].set(jnp.array([1.0, -1.0]))
    free = jaxdmp.rollout(dmp, p, n_steps=n, dt=1e-3, method="rk4")
    pushed = jaxdmp.rollout(dmp, p, n_steps=n, dt=1e-3, method="rk4", perturbation=push)
    gap = np.abs(np.asarray(pushed.y - free.y)).max(axis=-1)
    assert gap[1502] > 0.5
    assert gap[-500:].max() < 1e-3


def test_phase_offset_shifts_a_dof_along_the_cycle():
    """Two DoFs with equal weights, offsets 0 and pi: on the limit cycle the second
    is the first delayed by half a period."""
    dmp = jaxdmp.RhythmicDMP(n_basis=8, alpha_z=10.0)
    w = jnp.tile(30.0 * jax.random.normal(jax.random.key(7), (1, 8)), (2, 1))
    p = jaxdmp.rhythmic_params(w, goal=jnp.zeros(2), tau=0.2, phase_offset=jnp.array([0, np.pi]))
    half = 400
    dt = np.pi * 0.2 / half
    y = jaxdmp.rollout(dmp, p, n_steps=10 * half, dt=dt, method="rk4").y
    np.testing.assert_allclose(y[-half:, 1], y[-2 * half:-half, 0], atol=1e-4)


def test_batched_rollout_equals_a_loop_of_single_rollouts():
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    keys = jax.random.split(jax.random.key(8), 4)
    singles = [random_discrete(k, dmp) for k in keys]
    singles = [s._replace(tau=jnp.asarray(0.5 + 0.25 * i)) for i, s in enumerate(singles)]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *singles)
    traj = jaxdmp.rollout(dmp, batch, n_steps=300, dt=DT)
    assert traj.y.shape == (4, 301, 3)
    for i, s in enumerate(singles):
        np.testing.assert_allclose(traj.y[i], jaxdmp.rollout(dmp, s, n_steps=300, dt=DT).y,
                                   rtol=1e-5, atol=1e-5)
    # vmap gives the same as leading dimensions
    vm = jax.vmap(lambda q: jaxdmp.rollout(dmp, q, n_steps=300, dt=DT).y)(batch)
    np.testing.assert_allclose(vm, traj.y, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("kind", ["discrete", "rhythmic"])
def test_vmap_over_weights_equals_single_rollouts(kind, method):
    """jax.vmap over weights alone (tau, goal and phase shared), as a population of
    gaits is evaluated. Before the fix, RK4's stage forcing, computed as one reshaped
    (3 n_steps) path, came out of vmap mixed up between batch elements for long
    rollouts (1200 steps: element 2 got element 1's forcing; 200 steps were fine)."""
    if kind == "discrete":
        dmp = jaxdmp.DiscreteDMP(n_basis=8)
        base = random_discrete(jax.random.key(3), dmp)
    else:
        dmp = jaxdmp.RhythmicDMP(n_basis=8, alpha_z=25.0)
        base = jaxdmp.rhythmic_params(jnp.zeros((3, 8)), jnp.zeros(3), 0.3, 150.0,
                                      jnp.array([0.0, 1.0, 3.0]))
    scale = 0.1 if kind == "rhythmic" else 1.0
    w = base.weights + scale * jax.random.normal(jax.random.key(4), (5,) + base.weights.shape)

    def y(weights):
        return jaxdmp.rollout(dmp, base._replace(weights=weights), n_steps=1200, dt=0.01,
                              method=method).y

    vm = jax.jit(jax.vmap(y))(w)
    for i in range(5):
        np.testing.assert_allclose(vm[i], y(w[i]), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_vmapped_rhythmic_rollout_of_long_horizons(method):
    """A population of gaits of 2000 steps under jit(vmap), as the walker's chunks
    evaluate them. XLA:CPU (jaxlib 0.10.2) miscompiles the forcing term's fused
    multiply-and-reduce ``sum(psi * w, -1)`` at these sizes: members 4 and 5 of 6 got
    forcing terms wrong by up to 270 (0.5 rad in y) from the second step on, while 1000
    steps were fine. The forcing is a contraction (einsum) instead."""
    dmp = jaxdmp.RhythmicDMP(n_basis=4, alpha_z=25.0)
    w = 0.3 * jax.random.normal(jax.random.key(0), (6, 4, 4))

    def y(weights):
        p = jaxdmp.rhythmic_params(weights, jnp.zeros(4), 0.1, 156.25, jnp.zeros(4))
        return jaxdmp.rollout(dmp, p, n_steps=2000, dt=0.01, method=method,
                              derivatives=False).y

    vm = jax.jit(jax.vmap(y))(w)
    single = jax.jit(y)
    for i in range(6):
        np.testing.assert_allclose(vm[i], single(w[i]), rtol=1e-5, atol=1e-5)


def test_broadcasting_one_weight_set_over_many_goals():
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    p = random_discrete(jax.random.key(9), dmp)
    goals = jnp.linspace(1.0, 2.0, 5)[:, None] * jnp.ones(3)
    traj = jaxdmp.rollout(dmp, p._replace(goal=goals), n_steps=1500, dt=DT, method="rk4")
    assert traj.y.shape == (5, 1501, 3)
    np.testing.assert_allclose(traj.y[:, -1], goals, atol=1e-3)


def test_step_matches_rollout():
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    p = random_discrete(jax.random.key(10), dmp)
    traj = jaxdmp.rollout(dmp, p, n_steps=3, dt=DT, method="rk4")
    s = jaxdmp.initial_state(dmp, p)
    for k in range(3):
        s = jaxdmp.step(dmp, p, s, DT, method="rk4")
        np.testing.assert_allclose(s.y, traj.y[k + 1], rtol=1e-6)
        np.testing.assert_allclose(s.z / p.tau, traj.yd[k + 1], rtol=1e-5, atol=1e-5)


def test_gradient_through_rollout_matches_finite_differences(x64):
    dmp = jaxdmp.DiscreteDMP(n_basis=6)
    p = random_discrete(jax.random.key(11), dmp, n_dofs=2)

    def loss(w, tau):
        traj = jaxdmp.rollout(dmp, p._replace(weights=w, tau=tau), n_steps=200, dt=5e-3,
                              method="rk4")
        return jnp.sum(jnp.sin(traj.y) ** 2) * 5e-3

    gw, gt = jax.grad(loss, argnums=(0, 1))(p.weights, jnp.asarray(1.0))
    assert np.all(np.isfinite(gw)) and np.isfinite(gt)
    eps = 1e-6
    for idx in [(0, 0), (1, 3), (0, 5)]:
        e = jnp.zeros_like(p.weights).at[idx].set(eps)
        fd = (loss(p.weights + e, 1.0) - loss(p.weights - e, 1.0)) / (2 * eps)
        np.testing.assert_allclose(gw[idx], fd, rtol=1e-5, atol=1e-9)
    fd_tau = (loss(p.weights, 1.0 + eps) - loss(p.weights, 1.0 - eps)) / (2 * eps)
    np.testing.assert_allclose(gt, fd_tau, rtol=1e-5)


def test_euler_converges_to_rk4_at_first_order(x64):
    dmp = jaxdmp.DiscreteDMP(n_basis=10)
    p = random_discrete(jax.random.key(12), dmp)
    ref = jaxdmp.rollout(dmp, p, n_steps=1000, dt=2.5e-4, method="rk4").y[-1]  # t = 0.25 s
    errs = [np.abs(jaxdmp.rollout(dmp, p, n_steps=n // 4, dt=1.0 / n).y[-1] - ref).max()
            for n in (1000, 2000)]
    assert 1.8 < errs[0] / errs[1] < 2.2  # halving dt halves the error


KINDS = [jaxdmp.DiscreteDMP(n_basis=6, formulation="ijspeert2013"),
         jaxdmp.DiscreteDMP(n_basis=6, formulation="pastor2009"),
         jaxdmp.RhythmicDMP(n_basis=6)]


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("dmp", KINDS, ids=["ijspeert", "pastor", "rhythmic"])
@pytest.mark.parametrize("tau", [jnp.asarray(0.7), jnp.array([0.5, 0.9, 1.3])],
                         ids=["shared-tau", "tau-per-rollout"])
def test_open_loop_rollout_equals_a_loop_of_steps(x64, method, dmp, tau):
    """The rollout precomputes the forcing along the closed-form phase path; the
    reference is the generic closed-loop step function, called step after step."""
    w = 40.0 * jax.random.normal(jax.random.key(13), (3, 2, 6))
    if dmp.kind == "discrete":
        p = jaxdmp.discrete_params(w, start=jnp.zeros(2), goal=jnp.array([1.0, -0.5]), tau=tau)
    else:
        p = jaxdmp.rhythmic_params(w, goal=jnp.ones(2), tau=tau, phase_offset=[0.0, 2.0])
    push = jnp.zeros((40, 3, 2)).at[20].set(0.1)
    traj = jaxdmp.rollout(dmp, p, n_steps=40, dt=0.01, method=method, perturbation=push)
    s = jaxdmp.initial_state(dmp, p)
    for k in range(40):
        np.testing.assert_allclose(traj.y[:, k], s.y, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(traj.phase[:, k], s.phase, rtol=1e-10, atol=1e-12)
        s = jaxdmp.step(dmp, p, s, 0.01, method=method)
        s = s._replace(y=s.y + push[k])
    np.testing.assert_allclose(traj.y[:, -1], s.y, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dmp", KINDS, ids=["ijspeert", "pastor", "rhythmic"])
def test_positions_only_rollout_is_the_full_rollouts_y(dmp):
    w = 40.0 * jax.random.normal(jax.random.key(14), (4, 2, 6))
    if dmp.kind == "discrete":
        p = jaxdmp.discrete_params(w, start=jnp.zeros(2), goal=jnp.array([1.0, -0.5]), tau=0.8)
    else:
        p = jaxdmp.rhythmic_params(w, goal=jnp.ones(2), tau=0.3, phase_offset=[0.0, 2.0])
    for method in ("euler", "rk4"):
        full = jaxdmp.rollout(dmp, p, n_steps=300, dt=0.01, method=method)
        y_only = jaxdmp.rollout(dmp, p, n_steps=300, dt=0.01, method=method, derivatives=False)
        assert y_only.yd is None and y_only.ydd is None
        np.testing.assert_allclose(y_only.y, full.y, rtol=1e-6, atol=1e-6)  # fusions differ
        np.testing.assert_array_equal(y_only.phase, full.phase)


def test_in_place_and_stacked_scans_agree_in_value_and_derivative():
    """The forward pass writes into carried buffers; derivatives come from the stacked
    form (custom_jvp). Both must give the same trajectory, and grad through either the
    same gradient."""
    from jaxdmp.dmp import integrate

    dmp = jaxdmp.DiscreteDMP(n_basis=6, formulation="ijspeert2013")
    p = random_discrete(jax.random.key(15), dmp, n_dofs=2)
    w = p.weights + jax.random.normal(jax.random.key(16), (3,) + p.weights.shape)
    q = p._replace(weights=w)
    traj = jaxdmp.rollout(dmp, q, n_steps=200, dt=5e-3, method="rk4")
    tangent = jax.tree.map(jnp.zeros_like, q)._replace(weights=jnp.ones_like(w))
    primal, deriv = jax.jvp(
        lambda r: jaxdmp.rollout(dmp, r, n_steps=200, dt=5e-3, method="rk4"), (q,), (tangent,))
    for a, b in zip((traj.y, traj.yd, traj.ydd), (primal.y, primal.yd, primal.ydd), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    # the rollout is linear in the weights: the derivative along them is a rollout's difference
    zero = jaxdmp.rollout(dmp, q._replace(weights=jnp.zeros_like(w)), n_steps=200, dt=5e-3,
                          method="rk4")
    one = jaxdmp.rollout(dmp, q._replace(weights=jnp.ones_like(w)), n_steps=200, dt=5e-3,
                         method="rk4")
    np.testing.assert_allclose(deriv.y, one.y - zero.y, rtol=1e-4, atol=1e-5)
    assert integrate._integrate_fast.__class__.__name__ == "custom_jvp"


def test_sharded_batch_rollout_equals_one_device():
    """conftest gives the suite 2 CPU devices: the batch split over both."""
    assert len(jax.devices()) >= 2
    dmp = jaxdmp.DiscreteDMP(n_basis=8, formulation="pastor2009")
    p = random_discrete(jax.random.key(17), dmp)
    batch = p._replace(weights=p.weights + jax.random.normal(jax.random.key(18),
                                                             (6,) + p.weights.shape))
    sharded = jaxdmp.shard_batch(batch)
    assert len(sharded.weights.sharding.device_set) == len(jax.devices())
    assert len(sharded.tau.sharding.device_set) == len(jax.devices())  # replicated
    a = jaxdmp.rollout(dmp, batch, n_steps=100, dt=DT)
    b = jaxdmp.rollout(dmp, sharded, n_steps=100, dt=DT)
    assert len(b.y.sharding.device_set) == len(jax.devices())
    np.testing.assert_allclose(np.asarray(b.y), np.asarray(a.y), rtol=1e-6, atol=1e-6)
    # each device integrates its own half: the scan carries 3 of the 6 rollouts (the
    # initial state is made inside the jit; made outside, it ran replicated)
    from jaxdmp.dmp import integrate

    hlo = integrate.rollout_unchecked.lower(dmp, sharded, None, DT, 100, "euler", None, 1.0,
                                   True).compile().as_text()
    loops = [line for line in hlo.splitlines() if " while(" in line]
    assert loops and all("f32[3,101,3]" in line and "f32[6," not in line for line in loops)
    odd = jaxdmp.shard_batch(jax.tree.map(lambda x: x[:5] if np.ndim(x) else x, batch))
    assert odd.weights.sharding.is_fully_replicated  # 5 does not split over 2
