"""Property-based tests of the library's inputs (Hypothesis): random shapes, dtypes
(integers and float16 included), NaN and inf, empty arrays, tau and dt at their bounds,
and batch dimensions that do not broadcast, through fit, rollout, step and
jaxdmp.minimize. Each input gets a finite result or a ValueError / TypeError that
names the argument: never a crash, a hang or a silent NaN."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxdmp

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
DTYPES = [np.float32, np.float16, np.int32, np.int64, np.float64]
SPECIAL = [0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e-30, 1e30]
ARGUMENTS = ("t", "y", "yd", "ydd", "tau", "dt", "n_steps", "weights", "goal", "start",
             "amplitude", "phase_offset", "n_samples", "sigma", "popsize", "generations",
             "x0", "state", "batch", "method", "params", "demonstration", "basis", "shape")


def names_an_argument(exc: Exception) -> bool:
    text = str(exc)
    return any(re.search(rf"\b{a}\b", text) for a in ARGUMENTS)


def finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(x, np.float64))))
               for x in jax.tree.leaves(tree) if np.size(x))


def outcome(fn):
    """Run ``fn``: a finite result, or a ValueError/TypeError naming an argument."""
    try:
        out = fn()
    except (ValueError, TypeError) as exc:
        assert names_an_argument(exc), f"{type(exc).__name__} names no argument: {exc}"
        return "error"
    assert finite(out), "a silent NaN or inf"
    return "ok"


def arrays(shape, dtype, fill):
    a = np.random.default_rng(abs(hash((shape, fill))) % 2**32).normal(size=shape)
    if fill is not None and a.size:
        a.flat[0] = fill
    return a.astype(dtype) if np.issubdtype(dtype, np.floating) else np.round(a * 3).astype(dtype)


@SETTINGS
@given(n=st.integers(0, 12), dofs=st.integers(0, 3), batch=st.sampled_from([(), (2,), (2, 1)]),
       dtype=st.sampled_from(DTYPES), fill=st.sampled_from([None] + SPECIAL),
       kind=st.sampled_from(["discrete", "rhythmic"]), tau=st.sampled_from([None, 0.0, -1.0,
                                                                             1e-6, 0.5, np.inf]))
def test_fit_gives_finite_parameters_or_names_the_argument(n, dofs, batch, dtype, fill, kind,
                                                           tau):
    dmp = jaxdmp.DiscreteDMP(n_basis=4, formulation="pastor2009") if kind == "discrete" else \
        jaxdmp.RhythmicDMP(n_basis=4)
    t = np.linspace(0.0, 1.0, n).astype(dtype if np.issubdtype(dtype, np.floating) else np.float32)
    y = arrays(batch + (n, dofs), dtype, fill)
    if kind == "rhythmic" and tau is None:
        tau = 0.2
    outcome(lambda: jaxdmp.fit(dmp, t, y, tau=tau))


@SETTINGS
@given(dofs=st.integers(1, 3), wbatch=st.sampled_from([(), (3,), (2, 1)]),
       gbatch=st.sampled_from([(), (3,), (2,), (1, 4)]), dtype=st.sampled_from(DTYPES),
       fill=st.sampled_from([None] + SPECIAL), tau=st.sampled_from([1.0, 0.0, -0.5, 1e-3, np.nan]),
       dt=st.sampled_from([1e-3, 0.0, -1e-3, np.nan, 0.5]), n_steps=st.sampled_from([1, 20, 0, -3]),
       kind=st.sampled_from(["discrete", "rhythmic"]))
def test_rollout_and_step_give_finite_states_or_name_the_argument(dofs, wbatch, gbatch, dtype,
                                                                  fill, tau, dt, n_steps, kind):
    w = arrays(wbatch + (dofs, 5), dtype, fill)
    g = arrays(gbatch + (dofs,), np.float32, None)
    if kind == "discrete":
        dmp = jaxdmp.DiscreteDMP(n_basis=5, formulation="pastor2009")

        def params():
            return jaxdmp.discrete_params(w, start=np.zeros(dofs, np.float32), goal=g, tau=tau)
    else:
        dmp = jaxdmp.RhythmicDMP(n_basis=5)

        def params():
            return jaxdmp.rhythmic_params(w, goal=g, tau=tau)

    outcome(lambda: jaxdmp.rollout(dmp, params(), n_steps=n_steps, dt=dt))

    def one_step():
        p = params()
        return jaxdmp.step(dmp, p, jaxdmp.initial_state(dmp, p), dt)

    outcome(one_step)


def test_a_stable_rollout_at_the_edge_of_the_step_size_stays_finite():
    """dt just below the Euler stability bound of the transformation system (2 tau /
    alpha_z for the critically damped system's double pole) stays bounded."""
    dmp = jaxdmp.DiscreteDMP(n_basis=5)
    p = jaxdmp.discrete_params(jnp.zeros((1, 5)), start=jnp.zeros(1), goal=jnp.ones(1), tau=1.0)
    traj = jaxdmp.rollout(dmp, p, n_steps=200, dt=0.07)
    assert finite(traj) and abs(float(traj.y[-1, 0]) - 1.0) < 1e-3


@SETTINGS
@given(shape=st.sampled_from([(0,), (1,), (3,), (2, 2)]), dtype=st.sampled_from(DTYPES),
       fill=st.sampled_from([None, np.nan, np.inf]), sigma=st.sampled_from([0.5, 0.0, -1.0, np.nan]),
       popsize=st.sampled_from([None, 1, 2, 6]), generations=st.sampled_from([1, 3, 0]),
       cost_kind=st.sampled_from(["sphere", "nan", "inf"]))
def test_minimize_gives_a_finite_result_or_names_the_argument(shape, dtype, fill, sigma, popsize,
                                                             generations, cost_kind):
    x0 = arrays(shape, dtype, fill)

    def cost(x):
        c = jnp.sum(jnp.asarray(x, jnp.float32) ** 2)
        return {"sphere": c, "nan": c * jnp.nan, "inf": c + jnp.inf}[cost_kind]

    def run():
        r = jaxdmp.minimize(cost, x0, sigma=sigma, generations=generations, popsize=popsize,
                              key=jax.random.key(0))
        # all candidates failing is a result, not a crash: the mean stays where it was
        return r.mean if cost_kind != "sphere" else (r.mean, r.best_cost)

    outcome(run)


@pytest.mark.parametrize("bad", [np.zeros((2, 3)), np.zeros(3), np.zeros((4, 5))])
def test_batch_dimensions_that_do_not_broadcast_are_named(bad):
    dmp = jaxdmp.DiscreteDMP(n_basis=5)
    p = jaxdmp.discrete_params(np.zeros((3, 2, 5)), start=np.zeros(2), goal=bad[..., :2]
                               if bad.shape[-1] >= 2 else bad, tau=np.ones(4))
    with pytest.raises(ValueError) as e:
        jaxdmp.rollout(dmp, p, n_steps=3, dt=0.1)
    assert names_an_argument(e.value)
