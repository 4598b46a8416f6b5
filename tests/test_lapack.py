"""How Cholesky factorizations and triangular solves lower on the CPU inside the physics
step's scope (jaxdmp.cpu.lapack): small matrices as unrolled XLA ops that agree with
LAPACK, large batches in sub-batches that stay below jaxlib's split; outside the
scope, as jaxlib lowers them."""

import functools
import itertools
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax._src.lax import linalg

from jaxdmp.cpu import lapack, scope, speedups

pytestmark = [pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU lowering"),
              pytest.mark.skipif("lapack" not in speedups.enabled(),
                                 reason="the speed-ups are off (JAXDMP_CPU_SPEEDUPS=off)")]


def scoped(fn):
    """``fn`` traced inside the physics step's scope, where the rules apply."""
    @functools.wraps(fn)
    def inside(*args):
        with scope():
            return fn(*args)

    return inside


def _spd(batch, n):
    a = jax.random.normal(jax.random.key(0), batch + (n, n))
    return jnp.einsum("...ij,...kj->...ik", a, a) + n * jnp.eye(n)


def _solve(h):
    """MJX's pattern: factor, then solve (a Cholesky and two triangular solves)."""
    c = jax.scipy.linalg.cho_factor(h)
    return jax.scipy.linalg.cho_solve(c, jnp.ones(h.shape[:-1])[..., None])[..., 0]


def _calls(fn, x, inside: bool = True):
    """(target, batch of its first operand) of every LAPACK custom call in fn's program,
    traced inside the scope (or outside)."""
    text = jax.jit(scoped(fn) if inside else fn).lower(x).as_text()
    return [(name, int(dims[0]) if len(dims) > 2 else 1)
            for name, dims in ((m.group(1), m.group(2).split("x")[:-1]) for m in re.finditer(
                r"custom_call @(lapack_\w+)\(.*?\) .*?: \(tensor<([0-9x]+x?f32)>", text))]


def _lapack(fn, *args):
    """``fn`` compiled with jaxlib's own lowerings (LAPACK calls)."""
    with lapack.small_kernels(False):
        return jax.jit(scoped(fn)).lower(*args).compile()(*args)


def test_small_matrices_lower_to_xla_ops_and_large_ones_to_lapack():
    small = _calls(_solve, _spd((32,), 7))  # the walker's Hessian: no LAPACK call
    assert small == []
    assert len(_calls(_solve, _spd((32,), 7), inside=False)) == 3  # outside: jaxlib's
    with lapack.small_kernels(False):
        assert len(_calls(_solve, _spd((32,), 7))) == 3
    assert len(_calls(_solve, _spd((32,), lapack.SMALL_ORDER + 1))) == 3
    assert lapack.is_small(linalg.cholesky_p, (lapack.SMALL_ORDER,) * 2)
    assert not lapack.is_small(linalg.cholesky_p, (7, 7), dtype=np.complex64)


@pytest.mark.parametrize("n", [1, 2, 7, lapack.SMALL_ORDER])
def test_small_cholesky_agrees_with_lapack_and_the_closed_form(n):
    h = _spd((5, 3), n)
    ours = np.asarray(jax.jit(scoped(jnp.linalg.cholesky))(h))
    np.testing.assert_allclose(ours, np.asarray(_lapack(jnp.linalg.cholesky, h)),
                               rtol=2e-6, atol=2e-6)
    assert np.array_equal(ours, np.tril(ours))
    np.testing.assert_allclose(ours @ np.swapaxes(ours, -1, -2), h, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(jax.jit(scoped(_solve))(h), _lapack(_solve, h), rtol=1e-5,
                               atol=1e-6)


def test_small_cholesky_reads_the_lower_triangle_and_gives_nan_where_not_definite():
    h = _spd((4,), 6)
    junk = h + jnp.triu(jnp.full((6, 6), 100.0), 1)  # the upper triangle is not read
    chol = jax.jit(scoped(lambda x: linalg.cholesky(x, symmetrize_input=False)))
    assert np.array_equal(chol(junk), chol(h))
    for bad in (chol(h.at[2].set(-jnp.eye(6))), _lapack(chol, h.at[2].set(-jnp.eye(6)))):
        bad = np.asarray(bad)  # ours, then LAPACK's: NaN in that matrix's triangle only
        assert np.isnan(bad[2][np.tril_indices(6)]).all()
        assert np.isfinite(np.delete(bad, 2, axis=0)).all()


@pytest.mark.parametrize("left_side,lower,transpose_a,unit_diagonal",
                         list(itertools.product([True, False], repeat=4)))
def test_small_triangular_solve_agrees_with_lapack(left_side, lower, transpose_a,
                                                   unit_diagonal):
    n, k = 7, 3
    a = jax.random.normal(jax.random.key(1), (4, n, n)) + 4 * jnp.eye(n)
    a = jnp.tril(a) if lower else jnp.triu(a)
    a = a + (jnp.triu if lower else jnp.tril)(jnp.full((n, n), 50.0), 1 if lower else -1)
    b = jax.random.normal(jax.random.key(2), (4, n, k) if left_side else (4, k, n))

    def solve(a, b):
        return linalg.triangular_solve(a, b, left_side=left_side, lower=lower,
                                       transpose_a=transpose_a, unit_diagonal=unit_diagonal)

    ours = np.asarray(jax.jit(scoped(solve))(a, b))
    np.testing.assert_allclose(ours, _lapack(solve, a, b), rtol=1e-5, atol=1e-5)
    t = np.asarray((jnp.tril if lower else jnp.triu)(a), np.float64)  # what is read
    if unit_diagonal:
        t[:, range(n), range(n)] = 1.0
    t = np.swapaxes(t, -1, -2) if transpose_a else t
    bb = np.asarray(b, np.float64)
    exact = (np.linalg.solve(t, bb) if left_side
             else np.swapaxes(np.linalg.solve(np.swapaxes(t, -1, -2), np.swapaxes(bb, -1, -2)), -1, -2))
    np.testing.assert_allclose(ours, exact, rtol=1e-4, atol=1e-4)


def test_small_kernels_under_grad_and_in_float64():
    h = _spd((6,), 5)

    def total(x):
        return jnp.sum(_solve(x) ** 2)

    g, g_ref = jax.jit(jax.grad(scoped(total)))(h), _lapack(jax.grad(total), h)
    np.testing.assert_allclose(g, g_ref, rtol=1e-4, atol=1e-6)
    with jax.enable_x64(True):
        h64 = jnp.asarray(h, jnp.float64)
        ours = jax.jit(scoped(_solve))(h64)
        assert ours.dtype == jnp.float64
        np.testing.assert_allclose(ours, np.linalg.solve(np.asarray(h64), np.ones((6, 5, 1)))[..., 0],
                                   rtol=1e-12)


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
    lapack.install()  # idempotent: installing again changes nothing
    calls = _calls(_solve, _spd((32,), 18))  # the quadruped's (above SMALL_ORDER)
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
    out = np.asarray(jax.jit(scoped(_solve))(h))
    one = jax.jit(_solve)
    ref = np.stack([np.stack([np.asarray(one(h[i, j])) for j in range(7)]) for i in range(3)])
    assert np.array_equal(out, ref)
    exact = np.linalg.solve(np.asarray(h, np.float64), np.ones(batch + (n, 1)))[..., 0]
    np.testing.assert_allclose(out, exact, rtol=1e-4)


def test_not_positive_definite_gives_nan_in_that_matrix_only():
    h = _spd((20,), 40).at[11].set(-jnp.eye(40))  # above the split
    chol = np.asarray(jax.jit(scoped(jnp.linalg.cholesky))(h))
    assert np.isnan(chol[11][np.tril_indices(40)]).all()
    assert np.isfinite(np.delete(chol, 11, axis=0)).all()


def test_vmap_and_grad_through_sub_batches():
    h = _spd((12,), 40)

    def total(x):
        return jnp.sum(_solve(x))

    g = jax.jit(jax.grad(scoped(total)))(h)
    eps = 1e-2
    d = jnp.zeros_like(h).at[:, 0, 0].set(eps)
    fd = (jax.vmap(total)(h + d) - jax.vmap(total)(h - d)) / (2 * eps)
    np.testing.assert_allclose(g[:, 0, 0], fd, rtol=5e-2, atol=1e-5)


def test_the_profiles_rolled_kernels_agree_with_lapack(script, monkeypatch):
    """``scripts/profile_step.py --rolled-order``: the quadruped's 18 x 18 factorizations
    and solves as loops over columns and rows, in place of LAPACK's calls."""
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    ps = script("profile_step")  # it imports bench_rollouts from its folder
    n = 18
    h = _spd((5,), n)
    junk = h + jnp.triu(jnp.full((n, n), 100.0), 1)  # the upper triangle is not read
    a = jax.random.normal(jax.random.key(1), (4, n, n)) + 4 * jnp.eye(n)
    chol = scoped(lambda x: linalg.cholesky(x, symmetrize_input=False))
    ref_chol, ref_solve = _lapack(chol, h), _lapack(_solve, h)
    refs = {}
    for flags in itertools.product([True, False], repeat=4):
        lt = jnp.tril(a) if flags[1] else jnp.triu(a)
        b = jax.random.normal(jax.random.key(2), (4, n, 3) if flags[0] else (4, 3, n))
        solve = functools.partial(linalg.triangular_solve, left_side=flags[0], lower=flags[1],
                                  transpose_a=flags[2], unit_diagonal=flags[3])
        refs[flags] = (solve, lt, b, _lapack(solve, lt, b))
    with ps._rolled_kernels(n):
        assert _calls(_solve, h) == []  # no LAPACK call left
        ours = np.asarray(jax.jit(chol)(h))
        assert np.array_equal(ours, np.asarray(jax.jit(chol)(junk)))
        bad = np.asarray(jax.jit(chol)(h.at[2].set(-jnp.eye(n))))
        np.testing.assert_allclose(jax.jit(scoped(_solve))(h), ref_solve, rtol=1e-4, atol=1e-6)
        solved = {f: np.asarray(jax.jit(scoped(s))(lt, b)) for f, (s, lt, b, _) in refs.items()}
    assert len(_calls(_solve, h)) == 3  # restored on leaving
    np.testing.assert_allclose(ours, ref_chol, rtol=2e-5, atol=2e-5)
    assert np.array_equal(ours, np.tril(ours))
    assert np.isnan(bad[2][np.tril_indices(n)]).all()
    assert np.isfinite(np.delete(bad, 2, axis=0)).all()
    for f, (_, _, _, ref) in refs.items():
        np.testing.assert_allclose(solved[f], ref, rtol=1e-4, atol=1e-4, err_msg=str(f))
