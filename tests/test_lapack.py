"""Batched LAPACK calls on the CPU stay below jaxlib's split (jaxdmp_envs.lapack)."""

import re

import jax
import jax.numpy as jnp
import jaxdmp_envs  # noqa: F401  (installs the lowering)
import numpy as np
import pytest
from jax._src.lax import linalg
from jaxdmp_envs import lapack

pytestmark = pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU lowering")


def _spd(batch, n):
    a = jax.random.normal(jax.random.key(0), batch + (n, n))
    return jnp.einsum("...ij,...kj->...ik", a, a) + n * jnp.eye(n)


def _solve(h):
    """MJX's pattern: factor, then solve (a Cholesky and two triangular solves)."""
    c = jax.scipy.linalg.cho_factor(h)
    return jax.scipy.linalg.cho_solve(c, jnp.ones(h.shape[:-1])[..., None])[..., 0]


def _calls(fn, x):
    """(target, batch of its first operand) of every LAPACK custom call in fn's program."""
    text = jax.jit(fn).lower(x).as_text()
    return [(name, int(dims[0]) if len(dims) > 2 else 1)
            for name, dims in ((m.group(1), m.group(2).split("x")[:-1]) for m in re.finditer(
                r"custom_call @(lapack_\w+)\(.*?\) .*?: \(tensor<([0-9x]+x?f32)>", text))]


def test_the_split_threshold_of_jaxlib():
    # the quadruped's mass matrix (nv = 18): 1944 per matrix, so a vmapped batch of 145
    # (the robustness suite's) splits, and a training chunk of 32 does not
    assert lapack.matrix_cost(linalg.cholesky_p, (18, 18)) == 1944
    assert lapack.sub_batch(linalg.cholesky_p, (18, 18)) == 102
    assert 145 * 1944 >= lapack.SPLIT_WORK > 32 * 1944
    assert lapack.matrix_cost(linalg.triangular_solve_p, (18, 18), (18, 1)) == 324
    assert lapack.matrix_cost(linalg.triangular_solve_p, (18, 18), (4, 18),
                              left_side=False) == 4 * 18 * 18


def test_a_batch_below_the_split_is_one_call_as_before():
    assert lapack.install()  # idempotent: installing again changes nothing
    calls = _calls(_solve, _spd((32,), 18))
    assert sorted(calls) == [("lapack_spotrf_ffi", 32), ("lapack_strsm_ffi", 32),
                             ("lapack_strsm_ffi", 32)]


def test_a_batch_above_the_split_runs_in_sub_batches_bit_identical():
    n, batch = 40, (3, 7)  # 21,333 per matrix: at most 9 per call, 21 matrices in all
    h = _spd(batch, n)
    chunk = lapack.sub_batch(linalg.cholesky_p, (n, n))
    assert chunk == 9
    calls = _calls(_solve, h)
    assert {name for name, _ in calls} == {"lapack_spotrf_ffi", "lapack_strsm_ffi"}
    assert all(b * lapack.matrix_cost(linalg.cholesky_p, (n, n)) < lapack.SPLIT_WORK
               for name, b in calls if name == "lapack_spotrf_ffi")
    out = np.asarray(jax.jit(_solve)(h))
    one = jax.jit(_solve)
    ref = np.stack([np.stack([np.asarray(one(h[i, j])) for j in range(7)]) for i in range(3)])
    assert np.array_equal(out, ref)
    exact = np.linalg.solve(np.asarray(h, np.float64), np.ones(batch + (n, 1)))[..., 0]
    np.testing.assert_allclose(out, exact, rtol=1e-4)


def test_not_positive_definite_gives_nan_in_that_matrix_only():
    h = _spd((20,), 40).at[11].set(-jnp.eye(40))  # above the split
    chol = np.asarray(jax.jit(jnp.linalg.cholesky)(h))
    assert np.isnan(chol[11][np.tril_indices(40)]).all()
    assert np.isfinite(np.delete(chol, 11, axis=0)).all()


def test_vmap_and_grad_through_sub_batches():
    h = _spd((12,), 40)

    def total(x):
        return jnp.sum(_solve(x))

    g = jax.jit(jax.grad(total))(h)
    eps = 1e-2
    d = jnp.zeros_like(h).at[:, 0, 0].set(eps)
    fd = (jax.vmap(total)(h + d) - jax.vmap(total)(h - d)) / (2 * eps)
    np.testing.assert_allclose(g[:, 0, 0], fd, rtol=5e-2, atol=1e-5)
