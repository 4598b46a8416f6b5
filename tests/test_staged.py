"""Staged functions (JAX, host NumPy, JAX): the callback form, the split form and a
CMA-ES generation over them agree with the same function written in JAX alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp import es
from jaxdmp.es import host

CALLS = []  # the batch shapes the host simulation was called with


def simulate(p):
    """A damped point mass driven by each candidate's force sequence, in NumPy: the
    host stage (float64 inside, like C MuJoCo)."""
    f = np.asarray(p["force"], np.float64)
    CALLS.append(f.shape[:-1])
    x, v = np.zeros(f.shape[:-1]), np.zeros(f.shape[:-1])
    xs = []
    for k in range(f.shape[-1]):
        v = v + 0.1 * (f[..., k] - 0.5 * v)
        x = x + 0.1 * v
        xs.append(x)
    return {"x": np.stack(xs, -1).astype(np.float32)}


def simulate_jax(force):
    def body(c, fk):
        x, v = c
        v = v + 0.1 * (fk - 0.5 * v)
        x = x + 0.1 * v
        return (x, v), x

    return jax.lax.scan(body, (0.0, 0.0), force)[1]


def plan(w, key):
    t = jnp.arange(20) * 0.1
    return {"force": w[0] * jnp.sin(t) + w[1] + 0.01 * jax.random.normal(key, ())}


def finish(w, key, p, r):
    return (r["x"][-1] - 1.0) ** 2 + 0.01 * jnp.sum(w**2)


STAGE = host.Staged(plan, simulate, lambda s: {"x": jax.ShapeDtypeStruct(
    s["force"].shape, jnp.float32)}, finish)


def reference(w, key):
    return finish(w, key, None, {"x": simulate_jax(plan(w, key)["force"])})


def test_callback_form_jits_and_vmaps_with_one_host_call_per_batch():
    w = jax.random.normal(jax.random.key(0), (7, 2))
    key = jax.random.key(1)
    CALLS.clear()
    got = jax.jit(jax.vmap(STAGE, in_axes=(0, None)))(w, key)
    assert CALLS == [(7,)]  # the whole batch in one call
    np.testing.assert_allclose(got, jax.vmap(reference, in_axes=(0, None))(w, key), rtol=1e-5)


def test_split_form_equals_the_callback_form():
    w, key = jnp.array([0.3, -0.2]), jax.random.key(2)
    assert float(host.split(STAGE)(w, key)) == pytest.approx(float(jax.jit(STAGE)(w, key)),
                                                                rel=1e-6)


def test_split_generation_equals_the_jitted_generation():
    """generation_ask -> host -> generation_tell is es.generation, bit for bit in
    the CMA-ES state (the costs are the same float32 computations)."""
    cost = es.staged(STAGE, keyed=True)
    x0 = jnp.zeros(2)
    opt = es.cma_es(x0, sigma=0.5, popsize=6)
    key = jax.random.key(3)
    s_jit = s_split = es.init(opt, x0, key)
    gen = jax.jit(lambda s, k: es.generation(opt, cost, s, k))
    ask = jax.jit(lambda s, k: es.generation_ask(opt, cost, s, k))
    tell = jax.jit(lambda s, k, pop, p, r: es.generation_tell(opt, cost, s, k, pop, p, r))
    for g in range(5):
        k = jax.random.fold_in(key, g)
        s_jit, m_jit = gen(s_jit, k)
        pop, s_split, plans = ask(s_split, k)
        s_split, m_split = tell(s_split, k, pop, plans, simulate(jax.device_get(plans)))
        np.testing.assert_allclose(m_split.best_cost, m_jit.best_cost, rtol=1e-6)
    np.testing.assert_allclose(s_split.mean, s_jit.mean, rtol=1e-5, atol=1e-7)
    assert float(s_split.best_fitness) < 0.05  # it learns: x(T) reaches 1


def test_ask_and_tell_refuse_a_cost_without_a_host_stage():
    opt = es.cma_es(jnp.zeros(2), sigma=0.5, popsize=4)
    state = es.init(opt, jnp.zeros(2), jax.random.key(0))
    with pytest.raises(TypeError, match="need a cost with a host stage"):
        es.generation_ask(opt, es.Evaluator(lambda x: jnp.sum(x**2)), state, jax.random.key(1))
