"""CMA-ES (evosax) loop: convergence against pycma's figures, NaN safety, determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp import es


def sphere(x):
    return jnp.sum(x**2)


def rosenbrock(x):
    return jnp.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)


def evaluations_to_target(fn, popsize, seed, target=1e-8, max_generations=2000):
    x0 = jnp.full(10, 0.5)
    opt = es.cma_es(x0, sigma=0.5, popsize=popsize)
    key = jax.random.key(seed)
    state = es.init(opt, x0, key)
    step = jax.jit(lambda s, g: es.generation(opt, fn, s, jax.random.fold_in(key, g)))
    for g in range(max_generations):
        state, m = step(state, g)
        if m.best_so_far < target:
            return (g + 1) * popsize
    return np.inf


@pytest.mark.parametrize("fn, bound", [(sphere, 1400 * 1.3), (rosenbrock, 5200 * 1.3)],
                         ids=["sphere", "rosenbrock"])
def test_reaches_1e_8_in_10d_within_pycma_figures(x64, fn, bound):
    """pycma needs about 1,400 (sphere) and 5,200 (Rosenbrock) evaluations at lambda = 10."""
    evals = [evaluations_to_target(fn, 10, s) for s in range(3)]
    assert np.mean(evals) < bound, evals


@pytest.mark.slow
def test_large_population_is_not_slower_than_pycma(x64):
    cma = pytest.importorskip("cma")

    def pycma_evals(seed):
        ref = cma.CMAEvolutionStrategy(np.full(10, 0.5), 0.5, dict(
            popsize=100, ftarget=1e-8, verbose=-9, seed=seed + 1, tolfun=0, tolx=0,
            tolfunhist=0, tolstagnation=int(1e9)))
        ref.optimize(lambda x: float(np.sum(np.asarray(x) ** 2)))
        return ref.result.evaluations

    ours = np.mean([evaluations_to_target(sphere, 100, s) for s in range(3)])
    theirs = np.mean([pycma_evals(s) for s in range(3)])
    assert ours <= 1.15 * theirs, (ours, theirs)


def test_constants_match_pycma_formulas():
    """Independent check of our pycma constants against pycma's own numbers (n = 10)."""
    cma = pytest.importorskip("cma")
    for popsize in (10, 100):
        ours = es.cma_es(jnp.zeros(10), sigma=1.0, popsize=popsize, constants="pycma").params
        ref = cma.CMAEvolutionStrategy(np.zeros(10), 1.0, dict(popsize=popsize, verbose=-9))
        np.testing.assert_allclose(ours.c_std, ref.adapt_sigma.cs, rtol=1e-5)
        np.testing.assert_allclose(ours.d_std, ref.adapt_sigma.damps, rtol=1e-5)
        np.testing.assert_allclose(ours.c_mu, ref.sp.cmu, rtol=1e-5)
        np.testing.assert_allclose(np.sum(np.asarray(ours.weights)[popsize // 2:]),
                                   np.sum(np.asarray(ref.sp.weights)[popsize // 2:]), rtol=1e-4)


def test_nan_and_inf_costs_rank_worst_and_do_not_corrupt_the_state():
    def cost(x):  # half the space diverges
        c = jnp.sum((x - 1.0) ** 2)
        return jnp.where(x[0] > 1.5, jnp.nan, jnp.where(x[1] > 1.5, -jnp.inf, c))

    res = jaxdmp.minimize(cost, jnp.zeros(4), sigma=1.0, generations=60, popsize=8,
                            key=jax.random.key(0))
    assert np.all(np.isfinite(np.asarray(res.state.mean)))
    assert np.all(np.isfinite(np.asarray(res.state.C)))
    assert int(res.history.n_failed.sum()) > 0
    assert float(res.best_cost) < 1e-3
    np.testing.assert_allclose(res.best_params, 1.0, atol=0.05)


def test_all_candidates_failing_leaves_the_mean_in_place():
    res = jaxdmp.minimize(lambda x: jnp.nan * jnp.sum(x), jnp.ones(3), sigma=0.5,
                            generations=3, popsize=6, key=jax.random.key(1))
    np.testing.assert_allclose(res.mean, 1.0)
    assert np.isinf(float(res.best_cost))


def test_same_key_same_result_and_scan_equals_loop():
    kw = dict(sigma=0.3, generations=12, popsize=6, key=jax.random.key(2))
    a = jaxdmp.minimize(rosenbrock, jnp.zeros(5), **kw)
    b = jaxdmp.minimize(rosenbrock, jnp.zeros(5), **kw)
    c = jaxdmp.minimize(rosenbrock, jnp.zeros(5), scan=True, **kw)
    np.testing.assert_array_equal(a.best_params, b.best_params)
    np.testing.assert_allclose(a.history.best_cost, c.history.best_cost, rtol=1e-5)
    np.testing.assert_allclose(a.best_params, c.best_params, rtol=1e-4, atol=1e-6)


def test_continuing_from_a_state_equals_one_run():
    kw = dict(sigma=0.3, popsize=6, key=jax.random.key(3))
    full = jaxdmp.minimize(sphere, jnp.ones(4), generations=10, **kw)
    first = jaxdmp.minimize(sphere, jnp.ones(4), generations=4, **kw)
    rest = jaxdmp.minimize(sphere, jnp.ones(4), generations=6, state=first.state,
                             start_generation=4, **kw)
    np.testing.assert_array_equal(full.best_params, rest.best_params)
    np.testing.assert_array_equal(full.state.mean, rest.state.mean)


def test_pytree_parameters_and_default_popsize():
    x0 = {"w": jnp.zeros((2, 3)), "g": jnp.zeros(2)}
    res = jaxdmp.minimize(lambda p: jnp.sum((p["w"] - 1) ** 2) + jnp.sum(p["g"] ** 2), x0,
                            sigma=0.5, generations=80, key=jax.random.key(4))
    assert res.best_params["w"].shape == (2, 3)
    assert es.default_popsize(8) == 10 and es.default_popsize(16) == 12
    assert float(res.best_cost) < 1e-2


def test_bad_settings():
    with pytest.raises(ValueError, match="popsize must be an int >= 2"):
        es.cma_es(jnp.zeros(3), sigma=1.0, popsize=1)
    with pytest.raises(ValueError, match="sigma must be > 0"):
        es.cma_es(jnp.zeros(3), sigma=0.0)


@pytest.mark.parametrize("popsize", [7, 8])  # 7 does not divide over 2 devices: padded
def test_sharded_evaluation_equals_one_device(popsize):
    """The population split over the CPU devices (conftest sets up two) gives the same
    costs, in the same order, and the same CMA-ES generation as one device."""
    assert jax.device_count() >= 2
    mesh = es.population_mesh()
    pop = jax.random.normal(jax.random.key(0), (popsize, 5))
    for cost in (rosenbrock, es.stochastic(lambda x, k: sphere(x) + jax.random.uniform(k),
                                                 batch_size=2)):
        key = jax.random.key(1)
        one = jax.jit(lambda p, c=cost, k=key: es.evaluate(c, p, k))(pop)
        many = jax.jit(lambda p, c=cost, k=key: es.evaluate(c, p, k, mesh))(pop)
        np.testing.assert_allclose(many, one, rtol=1e-6)
    opt = es.cma_es(jnp.zeros(5), sigma=0.5, popsize=popsize)
    state = es.init(opt, jnp.zeros(5), jax.random.key(2))
    key = jax.random.fold_in(jax.random.key(3), 0)
    a, ga = jax.jit(lambda s: es.generation(opt, rosenbrock, s, key))(state)
    b, gb = jax.jit(lambda s: es.generation(opt, rosenbrock, s, key, mesh))(state)
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-6)
    assert float(gb.best_cost) == pytest.approx(float(ga.best_cost), rel=1e-6)
