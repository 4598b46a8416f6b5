"""How the physics step's small dots and sums lower on the CPU (jaxdmp.cpu.fused): as
XLA loop code inside the scope, agreeing with XLA's own lowering to float rounding, and
unchanged outside it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax
from jaxdmp_envs import walker

from jaxdmp.cpu import fused, scope, speedups

pytestmark = [pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU lowering"),
              pytest.mark.skipif("fused" not in speedups.enabled(),
                                 reason="the speed-ups are off (JAXDMP_CPU_SPEEDUPS=off)")]

# (lhs shape, rhs shape, dimension numbers): MJX's patterns, vmapped over 128 episodes
DOTS = [
    ((128, 7, 12), (128, 12, 7), (((2,), (1,)), ((0,), (0,)))),  # the walker's J^T D J
    ((128, 12, 7), (128, 7), (((2,), (1,)), ((0,), (0,)))),  # J v
    ((128, 7, 3, 3), (128, 7, 3), (((3,), (2,)), ((0, 1), (0, 1)))),  # rotations
    ((4, 7), (128, 7), (((1,), (1,)), ((), ()))),  # a model matrix against a batch
    ((128, 6, 7, 3), (6, 3), (((3,), (1,)), ((1,), (0,)))),  # mixed batch and free axes
    ((128, 7, 6), (128, 6, 7), (((), ()), ((0,), (0,)))),  # no contraction: outer
    ((7, 0), (128, 0), (((1,), (1,)), ((), ()))),  # empty contraction
]


def _operands(lhs_shape, rhs_shape):
    ka, kb = jax.random.split(jax.random.key(0))
    return jax.random.normal(ka, lhs_shape), jax.random.normal(kb, rhs_shape)


def _ynn_calls(fn, *args) -> int:
    return jax.jit(fn).lower(*args).compile().as_text().count('"__ynn_fusion"')


@pytest.mark.parametrize("lhs_shape, rhs_shape, dn", DOTS)
def test_dot_agrees_with_dot_general(lhs_shape, rhs_shape, dn):
    a, b = _operands(lhs_shape, rhs_shape)
    want = np.asarray(lax.dot_general(a, b, dn, precision=lax.Precision.HIGHEST))
    got = np.asarray(jax.jit(lambda a, b: fused.dot(a, b, dn))(a, b))
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_dot_macs_counts_work_per_batch_element():
    assert fused.dot_macs((128, 7, 12), (128, 12, 7), DOTS[0][2]) == 7 * 12 * 7
    assert fused.dot_macs((4, 7), (128, 7), DOTS[3][2]) == 4 * 7 * 128


def test_the_sum_is_exact_where_addition_is():
    x = jnp.array([[-0.0, -0.0], [0.0, -0.0], [jnp.inf, 1.0], [-jnp.inf, jnp.inf],
                   [jnp.nan, 1.0], [2.0 ** 24, 1.0]], jnp.float32)
    got = np.asarray(jax.jit(lambda x: fused._sum(x, (1,)))(x))
    want = np.asarray(jax.jit(lambda x: jnp.sum(x, 1))(x))  # XLA's reduce, from +0
    assert np.array_equal(np.signbit(got), np.signbit(want))  # signed zeros
    np.testing.assert_array_equal(got, want)  # inf, nan, and rounding as a + b


def _physics_like(a, b, c):
    """A Hessian product and a line-search-sized sum: what XLA hands to YNNPACK."""
    return jnp.einsum("bij,bjk->bik", a, b), jnp.sum(c * c, axis=-1)


def _args():
    a, b = _operands((128, 7, 12), (128, 12, 7))
    return a, b, jax.random.normal(jax.random.key(1), (128, 3, 12))


def test_inside_the_scope_no_library_call_outside_xla_unchanged():
    args = _args()
    outside = _ynn_calls(_physics_like, *args)
    if outside == 0:
        pytest.skip("this jaxlib hands neither operation to YNNPACK")

    def scoped(*xs):
        with scope():
            return jax.jit(_physics_like)(*xs)  # a nested jit, as MJX's functions are

    assert _ynn_calls(scoped, *args) == 0
    assert _ynn_calls(_physics_like, *args) == outside  # the lowering cache keeps both
    with fused.library_ops():
        assert _ynn_calls(scoped, *args) == outside
    # each rule alone: the other operation stays the library call it was
    dot_only, sum_only = (lambda a, b, c: _physics_like(a, b, c)[0],
                          lambda a, b, c: _physics_like(a, b, c)[1])
    for part, kept in (("dots", sum_only), ("sums", dot_only)):
        with fused.only(part):
            assert _ynn_calls(scoped, *args) == _ynn_calls(kept, *args) > 0
    with pytest.raises(ValueError, match="part must be one of"):
        fused.only("cholesky")
    for got, want in zip(jax.jit(scoped)(*args), jax.jit(_physics_like)(*args), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


@pytest.fixture(scope="module")
def walker_steps():
    """20 control steps of 128 perturbed walker starts, compiled with and without the
    fused lowering."""
    env = walker.Walker()
    q = env.stand + 0.1 * jax.random.normal(jax.random.key(2), (128, env.stand.size))

    def run(q):
        d = jax.vmap(env.reset_to)(q).pipeline_state
        d = jax.lax.fori_loop(0, 20, lambda _, d: jax.vmap(env.pipeline_step)(d, q), d)
        return d.qpos

    fn = jax.jit(run).lower(q).compile()
    with fused.library_ops():
        library = jax.jit(run).lower(q).compile()
    return fn, library, q


def test_the_walkers_step_calls_no_library_and_agrees_with_xlas_lowering(walker_steps):
    fn, library, q = walker_steps
    assert '"__ynn_fusion"' not in fn.as_text()
    ours, xla = np.asarray(fn(q)), np.asarray(library(q))
    assert np.all(np.isfinite(ours))
    np.testing.assert_allclose(ours, xla, atol=1e-4)
