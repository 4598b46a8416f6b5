"""The optimizers behind --optimizer: each first update against a hand computation,
PI^BB's h -> 0 limit, bit-for-bit resumes, and the command's flag."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp import cli, training
from jaxdmp.es import reward_weighted, strategies
from jaxdmp.tasks import Task
from jaxdmp.training import checkpoint

N, LAM, SIGMA = 3, 6, 0.3
X0 = jnp.asarray([0.5, -0.2, 0.1], jnp.float32)
TARGET = np.array([0.3, 0.4, -0.5])


def cost(x):
    return jnp.sum((x - TARGET) ** 2)


def first_update(name, x0=X0, **options):
    """(population (LAM, n), costs (LAM,), state before, state after) of one generation."""
    opt = strategies.build(name, x0, sigma=SIGMA, popsize=LAM, **options)
    state = opt.es.init(jax.random.key(1), x0, opt.params)
    pop, state = opt.es.ask(jax.random.key(2), state, opt.params)
    f = jax.vmap(cost)(pop)
    after, _ = opt.es.tell(jax.random.key(3), pop, f, state, opt.params)
    return (np.asarray(pop, np.float64), np.asarray(f, np.float64), state, after, opt)


def ranks(f):
    return np.argsort(np.argsort(f))


def test_every_optimizer_has_a_label_and_builds():
    for name in strategies.NAMES:
        opt = strategies.build(name, X0, sigma=SIGMA, popsize=LAM)
        assert opt.es.population_size == LAM
        assert name in strategies.LABELS


@pytest.mark.parametrize("weighting", ["pibb", "cem", "rank"])
@pytest.mark.parametrize("structure", ["diagonal", "full"])
def test_reward_weighted_first_update_is_the_weighted_average(weighting, structure):
    pop, f, before, after, _ = first_update(weighting, structure=structure)
    if weighting == "pibb":  # h = 10 on costs normalised to [0, 1]
        w = np.exp(-10.0 * (f - f.min()) / (f.max() - f.min()))
    elif weighting == "cem":  # mu = LAM / 2 best, equal weights
        w = (ranks(f) < LAM // 2).astype(float)
    else:
        r = ranks(f)
        w = np.where(r < 3, np.log(3.5) - np.log(r + 1.0), 0.0)
    w /= w.sum()
    np.testing.assert_allclose(after.mean, w @ pop, rtol=1e-5)
    eps = pop - np.asarray(before.mean)
    c = (w[:, None] * eps).T @ eps  # dmpbbo's adaptation from the old mean, learning rate 1
    if structure == "diagonal":
        c = np.diag(np.diag(c))
    np.testing.assert_allclose(after.covariance, c, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(after.std, np.sqrt(np.mean(np.diag(c))), rtol=1e-5)


def test_reward_weighted_covariance_decay_blocks_and_bounds():
    _, _, before, after, _ = first_update("pibb", covariance="decay", covar_decay=0.9)
    np.testing.assert_allclose(after.covariance, 0.81 * np.asarray(before.covariance), rtol=1e-6)
    x0 = jnp.zeros((2, 3), jnp.float32)  # two DoFs, three weights each: two 3x3 blocks
    opt = strategies.build("rank", x0, sigma=SIGMA, popsize=8, structure="block")
    state = opt.es.init(jax.random.key(0), x0, opt.params)
    pop, state = opt.es.ask(jax.random.key(1), state, opt.params)
    after, _ = opt.es.tell(jax.random.key(2), pop, jnp.arange(8.0), state, opt.params)
    c = np.asarray(after.covariance)
    assert np.all(c[:3, 3:] == 0) and np.all(c[3:, :3] == 0)
    assert np.any(c[:3, :3][~np.eye(3, dtype=bool)] != 0)
    # bounds: every coordinate's std clipped into [std_min, std_max], C stays PSD
    pop, f, before, after, _ = first_update("cem", structure="full", std_min=0.2, std_max=0.25)
    std = np.sqrt(np.diag(np.asarray(after.covariance)))
    assert np.all(std >= 0.2 - 1e-6) and np.all(std <= 0.25 + 1e-6)
    assert np.linalg.eigvalsh(np.asarray(after.covariance, np.float64)).min() > -1e-9


def test_pibb_with_h_to_zero_gives_the_plain_mean():
    pop, _, _, after, _ = first_update("pibb", eliteness=1e-8)
    np.testing.assert_allclose(after.mean, pop.mean(0), rtol=1e-6)


def test_reward_weights_ignore_failed_candidates():
    w = reward_weighted.reward_weights(jnp.asarray([1.0, jnp.nan, 0.0, jnp.inf]), "pibb", 10.0)
    np.testing.assert_allclose(w, [np.exp(-10) / (1 + np.exp(-10)), 0, 1 / (1 + np.exp(-10)), 0],
                               rtol=1e-6)
    w = reward_weighted.reward_weights(jnp.asarray([2.0, jnp.nan, 1.0, 3.0]), "cem", 2.0)
    np.testing.assert_allclose(w, [0.5, 0, 0.5, 0])


def test_cma_es_first_mean_is_the_recombination_of_the_best_half():
    pop, f, before, after, opt = first_update("cma_es")
    mu = LAM // 2
    w = np.log((LAM + 1) / 2) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    np.testing.assert_allclose(after.mean, w @ pop[np.argsort(f)[:mu]], rtol=1e-5)


def test_sep_cma_es_first_update():
    pop, f, before, after, opt = first_update("sep_cma_es")
    p = opt.params
    mu = LAM // 2
    w = np.log((LAM + 1) / 2) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mean = w @ pop[np.argsort(f)[:mu]]
    np.testing.assert_allclose(after.mean, mean, rtol=1e-5)
    mu_eff = 1 / np.sum(w**2)
    c_s, d_s = float(p.c_std), float(p.d_std)
    p_s = math.sqrt(c_s * (2 - c_s) * mu_eff) * (mean - np.asarray(X0)) / SIGMA  # C = I
    chi = math.sqrt(N) * (1 - 1 / (4 * N) + 1 / (21 * N**2))
    sigma = SIGMA * math.exp(c_s / d_s * (np.linalg.norm(p_s) / chi - 1))
    np.testing.assert_allclose(after.std, sigma, rtol=1e-5)


def test_snes_first_update():
    pop, f, before, after, opt = first_update("snes")
    u = np.maximum(0.0, np.log(LAM / 2 + 1) - np.log(np.arange(1, LAM + 1)))
    u = u / u.sum() - 1 / LAM  # Wierstra et al.'s utilities, by rank
    util = u[ranks(f)]
    z = (pop - np.asarray(X0)) / SIGMA
    np.testing.assert_allclose(after.mean, np.asarray(X0) + SIGMA * util @ z, rtol=1e-5)
    eta = (3 + math.log(N)) / (5 * math.sqrt(N))
    np.testing.assert_allclose(after.std, SIGMA * np.exp(eta / 2 * util @ (z**2 - 1)), rtol=1e-5)


def centred_ranks(f):
    return ranks(f) / (len(f) - 1) - 0.5


def test_pgpe_first_update_is_one_clipup_step():
    pop, f, before, after, opt = first_update("pgpe")
    h = LAM // 2
    fr = centred_ranks(f)
    eps = pop[:h] - np.asarray(X0)
    assert np.allclose(pop[h:] - np.asarray(X0), -eps, atol=1e-6)  # symmetric sampling
    grad = (fr[:h] - fr[h:]) @ eps / LAM
    lr = SIGMA / 2  # ClipUp: the first velocity is the unit gradient, times lr
    np.testing.assert_allclose(after.mean, np.asarray(X0) - lr * grad / np.linalg.norm(grad),
                               rtol=1e-5)
    grad_std = (fr[:h] + fr[h:] - 2 * fr.mean()) @ ((eps**2 - SIGMA**2) / SIGMA) / LAM
    std = np.clip(SIGMA - 0.1 * grad_std, 0.8 * SIGMA, 1.2 * SIGMA)
    np.testing.assert_allclose(after.std, std, rtol=1e-5)


def test_openai_es_first_update_is_one_adam_step():
    pop, f, before, after, opt = first_update("openai_es")
    fr = centred_ranks(f)
    grad = fr @ ((pop - np.asarray(X0)) / SIGMA) / (LAM * SIGMA)
    step = (SIGMA / 2) * grad / (np.abs(grad) + 1e-8)  # Adam's first step, bias-corrected
    np.testing.assert_allclose(after.mean, np.asarray(X0) - step, rtol=1e-5, atol=2e-6)
    np.testing.assert_allclose(after.std, SIGMA)


def test_an_odd_population_for_antithetic_sampling_and_unknown_names():
    with pytest.raises(ValueError, match="even"):
        strategies.build("pgpe", X0, sigma=SIGMA, popsize=5)
    with pytest.raises(ValueError, match="one of"):
        strategies.build("adam", X0, sigma=SIGMA, popsize=6)
    with pytest.raises(ValueError, match="weighting"):
        reward_weighted.RewardWeighted(6, X0, weighting="pi2")
    with pytest.raises(ValueError, match="sum to"):
        strategies.build("rank", X0, sigma=SIGMA, popsize=6, structure="block", blocks=(2, 2))


SPHERE = Task(name="sphere", x0=jnp.ones((2, 3), jnp.float32), cost=lambda x: jnp.sum(x**2),
              metrics=dict, sigma=0.5)


@pytest.mark.parametrize("name", strategies.NAMES)
def test_every_optimizer_improves_and_resumes_bit_for_bit(name, tmp_path):
    key = jax.random.key(4)
    full = training.train(SPHERE, generations=6, key=key, popsize=8, optimizer_name=name)
    assert full.history.generation.best_so_far[-1] < 0.5 * 6.0  # the start costs 6
    saved = []
    training.train(SPHERE, generations=3, key=key, popsize=8, optimizer_name=name,
                   checkpoint=saved.append)
    path = str(tmp_path / "ck.npz")
    checkpoint.save(path, saved[-1], {"optimizer": name})
    template = training.optimizer(SPHERE, popsize=8, name=name)
    from jaxdmp import es

    progress, _ = checkpoint.load(path, es.init(template, SPHERE.x0, key))
    resumed = training.train(SPHERE, generations=6, key=key, popsize=8, optimizer_name=name,
                             resume=progress)
    for a, b in zip(jax.tree.leaves(full.state), jax.tree.leaves(resumed.state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(full.history.generation.best_cost,
                                  resumed.history.generation.best_cost)


def test_the_command_trains_with_another_optimizer_and_records_it(tmp_path):
    out = str(tmp_path / "run")
    flags = ["--env", "toy", "--optimizer", "pibb", "--popsize", "6", "--generations", "4",
             "--out", out, "--no-progress", "--checkpoint-every", "2"]
    assert cli.main(flags) == 0
    with open(f"{out}/result.json") as f:
        r = json.load(f)
    assert r["optimizer"] == "pibb" and r["rollouts"] == 24
    # a checkpoint of one optimizer does not resume another
    assert cli.main(flags[:3] + ["cem"] + flags[4:] + ["--resume"]) == 2


def test_the_command_refuses_an_odd_population_for_pgpe(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--env", "toy", "--optimizer", "pgpe", "--popsize", "5"])
    assert exc.value.code == 2
    assert "even" in capsys.readouterr().err
