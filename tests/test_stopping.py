"""pycma's stop conditions (jaxdmp.es.stopping) in the training loop, and float64 runs."""

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp import es, tasks, training
from jaxdmp.es import Generation, stopping


def _task(cost, x0, criterion=None, sigma=0.5):
    return tasks.Task(name="t", x0=x0, cost=cost, metrics=lambda x: {"cost": cost(x)},
                      sigma=sigma, final="mean", criterion=criterion)


def sphere(x):
    return jnp.sum((x - 1.0) ** 2)


class _State:
    def __init__(self, std, C, p_c):
        self.std, self.C, self.p_c = np.float64(std), np.asarray(C, float), np.asarray(p_c, float)


def _history(best, median=None, worst=None, tied=None):
    best = np.asarray(best, float)
    n = len(best)
    gen = Generation(best, best, np.ones(n), np.minimum.accumulate(best), np.zeros(n, int),
                     best if median is None else np.asarray(median, float),
                     best if worst is None else np.asarray(worst, float),
                     np.ones(n, int) if tied is None else np.asarray(tied))
    return training.History(gen, np.zeros(n, bool), np.arange(n, dtype=float),
                            np.full(n, -1, np.int8))


def holds(history, state, name, lam=6, **tol):
    return name in stopping.holding(history, state, conditions=(name,), lam=lam,
                                    tol=stopping.Tolerances(**tol))


def test_parse_names_the_conditions():
    assert stopping.parse("none") == () and stopping.parse(None) == ()
    assert stopping.parse("tolx,criterion") == ("criterion", "tolx")
    assert stopping.parse("pycma") == stopping.NUMERICAL
    with pytest.raises(ValueError, match="unknown condition 'tolxx'"):
        stopping.parse("tolxx")


def test_tolx_needs_every_deviation_and_the_evolution_path_below_it():
    h = _history([1.0])
    assert holds(h, _State(1e-12, np.eye(3), np.zeros(3)), "tolx")
    assert not holds(h, _State(1e-12, np.diag([1, 1, 1e3]), np.zeros(3)), "tolx")
    assert not holds(h, _State(1e-12, np.eye(3), [0, 0, 100.0]), "tolx")


def test_tolfun_needs_the_population_and_the_recent_bests_flat():
    n, lam = 3, 6  # a window of int(10 + 30 n / lam) = 25 generations
    state = _State(1.0, np.eye(n), np.zeros(n))
    flat = [5.0] * 25
    assert holds(_history([9.0] + flat), state, "tolfun", lam)
    assert not holds(_history([9.0] + flat[1:]), state, "tolfun", lam)  # 9 in the window
    assert not holds(_history(flat, worst=[5.0] * 24 + [5.1]), state, "tolfun", lam)


def test_conditioncov_at_1e14():
    h = _history([1.0])
    assert holds(h, _State(1, np.diag([1.0, 1e15]), [0, 0]), "conditioncov")
    assert not holds(h, _State(1, np.diag([1.0, 1e13]), [0, 0]), "conditioncov")
    assert holds(h, _State(1, [[1.0, np.nan], [np.nan, 1.0]], [0, 0]), "conditioncov")


def test_flatfitness_after_two_generations_in_a_row_like_pycma():
    lam = 8  # flat: more than int(0.75 * 8) = 6 candidates tie with the best
    s = _State(1, np.eye(2), [0, 0])
    assert not holds(_history([1, 1], tied=[7, 6]), s, "flatfitness", lam)
    assert not holds(_history([1], tied=[8]), s, "flatfitness", lam)
    assert holds(_history([1, 1], tied=[7, 8]), s, "flatfitness", lam)
    # pycma on a constant function stops with tolfun at its 1st iteration and, without
    # tolfun, with tolflatfitness at its 2nd; so does train
    for opts, name, at in (({}, "tolfun", 1), ({"tolfun": 0, "tolfunhist": 0}, "flatfitness", 2)):
        es = cma.CMAEvolutionStrategy(np.zeros(2), 0.5, dict(opts, verbose=-9, popsize=lam,
                                                             seed=1))
        while not es.stop():
            es.tell(xs := es.ask(), [0.0] * len(xs))
        assert es.countiter == at and ("tol" + name if name == "flatfitness" else name) in es.stop()
        r = jaxdmp.train(_task(lambda x: 0.0 * x[0], jnp.zeros(2)), generations=10,
                         popsize=lam, key=jax.random.key(0), stop_on=name)
        assert r.stop == stopping.Stop(name, at, (name,))
        assert r.history.generation.n_tied_best.tolist() == [8] * at


def test_a_converged_sphere_stops_on_tolfun_then_tolx_in_float64():
    with jax.enable_x64(True):
        task = _task(sphere, jnp.zeros(3, jnp.float64))
        kw = dict(generations=2000, popsize=8, key=jax.random.key(1))
        fun = jaxdmp.train(task, stop_on="tolfun", **kw)
        x = jaxdmp.train(task, stop_on="tolx", **kw)
    assert fun.stop.reason == "tolfun" and x.stop.reason == "tolx"
    assert 20 < fun.stop.generation < x.stop.generation < 2000
    assert x.state.mean.dtype == jnp.float64
    # the generations before the stop did not meet it
    hist = x.history.generation
    assert float(hist.worst_cost[-1] - hist.best_cost[-1]) < 1e-11
    np.testing.assert_allclose(x.params, np.ones(3), atol=1e-9)
    # pycma stops the same problem with tolfun, and later with tolx
    es = cma.CMAEvolutionStrategy(np.zeros(3), 0.5, {"verbose": -9, "popsize": 8, "seed": 1,
                                                      "tolx": 0, "tolstagnation": 0})
    es.optimize(lambda v: float(np.sum((np.asarray(v) - 1) ** 2)))
    assert "tolfun" in es.stop()
    assert 0.5 < fun.stop.generation / es.countiter < 2.0


def test_stagnation_on_a_cost_of_pure_noise():
    n, lam = 2, 6
    t = stopping.tolstagnation(n, lam)
    assert t == int(100 + 100 * n**1.5 / lam)

    def noise(x, key):
        return jax.random.uniform(jax.random.fold_in(key, jnp.sum(
            jax.lax.bitcast_convert_type(x, jnp.int32))))

    task = _task(es.stochastic(noise), jnp.zeros(n))
    r = jaxdmp.train(task, generations=2000, popsize=lam, key=jax.random.key(2),
                     stop_on="tolstagnation")
    assert r.stop.reason == "tolstagnation" and 505 <= r.stop.generation < 2000
    so_far = r.history.generation.best_so_far
    assert so_far[-1] == so_far[-1 - t // 2]  # no improvement for tolstagnation / 2


def test_criterion_stop_and_resume_stop_where_the_uninterrupted_run_stops():
    task = _task(sphere, jnp.zeros(4), criterion=lambda m: m["cost"] < 0.1)
    kw = dict(generations=60, popsize=8, key=jax.random.key(3), stop_on="criterion")
    saved = []
    r = jaxdmp.train(task, checkpoint=saved.append, **kw)
    g = r.criterion_generation
    assert r.stop == stopping.Stop("criterion", g, ("criterion",)) and len(r.history) == g
    again = jaxdmp.train(task, resume=saved[g // 2], **kw)
    assert again.stop == r.stop
    np.testing.assert_array_equal(again.state.mean, r.state.mean)
    # a run resumed from its stopped end runs no generation
    done = jaxdmp.train(task, resume=saved[-1], **kw)
    assert len(done.history) == g and done.stop == r.stop
    plain = jaxdmp.train(task, **dict(kw, stop_on="none"))
    assert len(plain.history) == 60 and plain.stop.reason == "generations"


def test_float64_resumes_bit_for_bit_and_equals_itself():
    with jax.enable_x64(True):
        task = _task(sphere, jnp.zeros(4, jnp.float64))
        kw = dict(generations=12, popsize=8, key=jax.random.key(4))
        saved = []
        a = jaxdmp.train(task, checkpoint=saved.append, **kw)
        b = jaxdmp.train(task, **kw)
        c = jaxdmp.train(task, resume=saved[4], **kw)
    assert a.state.C.dtype == np.float64 and a.history.generation.sigma.dtype == np.float64
    for other in (b, c):
        np.testing.assert_array_equal(other.state.mean, a.state.mean)
        np.testing.assert_array_equal(other.state.C, a.state.C)
        np.testing.assert_array_equal(other.history.generation.best_cost,
                                      a.history.generation.best_cost)
