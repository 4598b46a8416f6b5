"""The training loop as a library function (jaxdmp.train) and its checkpoints."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp import es, tasks, training
from jaxdmp.training import checkpoint, loop


def sphere_task(criterion=True):
    """A 4-d sphere whose criterion (cost < 0.1 at the reported mean) CMA-ES meets."""
    def cost(x):
        return jnp.sum((x - 1.0) ** 2)

    return tasks.Task(name="sphere", x0=jnp.zeros(4), cost=cost,
                      metrics=lambda x: {"cost": cost(x)}, sigma=0.5, final="mean",
                      criterion=(lambda m: m["cost"] < 0.1) if criterion else None)


KW = dict(popsize=8, key=jax.random.key(3))


def episodes_task(fused=True):
    """A 4-d sphere whose target moves with a condition: the generation's episodes
    share one drawn offset, the criterion's three fixed ones (cost < 0.1 in all)."""
    def run(x, c):
        j = jnp.sum((x - 1.0 - c) ** 2)
        return j, {"cost": j, "offset": c}

    eps = es.Episodes(run, lambda key: 0.05 * jax.random.normal(key),
                            jnp.array([0.0, 0.05, -0.05]),
                            lambda j, m: {"cost": jnp.max(j), "offsets": jnp.sum(m["offset"])})
    return tasks.Task(name="sphere_episodes", x0=jnp.zeros(4), cost=eps.cost(),
                      metrics=eps.metrics, sigma=0.5, final="mean",
                      criterion=lambda m: m["cost"] < 0.1, episodes=eps if fused else None)


@pytest.fixture(scope="module")
def mesh():
    return es.population_mesh()


@pytest.fixture(scope="module")
def checked_run(mesh):
    """A run whose checks run in the next generation's batch, every record kept."""
    kept = []
    r = jaxdmp.train(episodes_task(), generations=30, mesh=mesh, checkpoint=kept.append, **KW)
    return r, kept


@pytest.fixture(scope="module")
def full():
    return jaxdmp.train(sphere_task(), generations=30, **KW)


def test_train_returns_history_criterion_and_parameters_and_writes_nothing(full, tmp_path,
                                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = jaxdmp.train(sphere_task(), generations=30, **KW)
    assert os.listdir(tmp_path) == []
    assert len(r.history) == 30 and r.history.generation.best_cost.shape == (30,)
    assert np.all(np.diff(r.history.generation.best_so_far) <= 0)
    assert np.all(np.diff(r.history.wall_s) >= 0)
    g = r.criterion_generation
    assert g is not None and r.criterion_rollouts(8) == 8 * g
    # met from generation g on, never before, and the parameters kept then pass it
    assert not r.history.criterion_met[:g - 1].any() and r.history.criterion_met[g - 1:].all()
    assert float(jnp.sum((r.criterion_params - 1.0) ** 2)) < 0.1
    assert float(jnp.sum((r.params - 1.0) ** 2)) < 0.1  # final="mean": the mean
    np.testing.assert_array_equal(r.params, r.mean)
    assert r.best_cost == float(r.history.generation.best_so_far[-1])
    np.testing.assert_array_equal(r.history.generation.best_cost, full.history.generation.best_cost)


def test_no_criterion_is_never_met():
    r = jaxdmp.train(sphere_task(criterion=False), generations=3, **KW)
    assert r.criterion_generation is None and not r.history.criterion_met.any()
    assert r.programs == dict(generation="jit", check=None, checked=None)


def test_generation_checked_is_a_generation_and_a_check_in_one_batch(mesh):
    task = episodes_task()
    opt = training.optimizer(task, popsize=7)  # 7 + 3 episodes: padded over 2 devices
    state = es.init(opt, task.x0, jax.random.key(0))
    state, _ = es.generation(opt, task.cost, state, jax.random.key(1))
    key = jax.random.key(2)
    fused, m, metrics = jax.jit(lambda s: es.generation_checked(
        opt, task.episodes, s, key, lambda s: s.mean, mesh))(state)
    plain, m2 = es.generation(opt, task.cost, state, key, mesh)
    # The two are different programs, so float32 sums may round differently: relative
    # 1e-6, or 1e-7 absolute for entries much smaller than the O(1) terms they sum.
    for a, b in zip(jax.tree.leaves((fused, m)), jax.tree.leaves((plain, m2)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    want = task.metrics(state.mean)  # the state passed in: the previous generation's mean
    assert float(metrics["offsets"]) == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(metrics["cost"], want["cost"], rtol=1e-6)


def test_the_programs_trace_an_episode_once_per_sharding_context(mesh):
    traces = []

    def run(x, c):  # a side effect at trace time: one entry per trace
        traces.append(x.shape)
        j = jnp.sum((x - 1.0 - c) ** 2)
        return j, {"cost": j, "offset": c}

    eps = es.Episodes(run, lambda key: 0.05 * jax.random.normal(key), jnp.zeros(3),
                      lambda j, m: {"cost": jnp.max(j)}, batch_size=2)
    task = tasks.Task(name="traced_once", x0=jnp.zeros(4), cost=eps.cost(),
                      metrics=eps.metrics, sigma=0.5, final="mean",
                      criterion=lambda m: m["cost"] < 0.1, episodes=eps)
    opt = training.optimizer(task, popsize=6)
    state = es.init(opt, task.x0, jax.random.key(0))
    programs = loop.programs_for(task, opt, jax.random.key(1), state, mesh=mesh)
    # the generation batches one candidate's episode over the population, and the
    # generation with the check in its batch over candidates and conditions, in the
    # same sharding context: one trace; the check alone, unsharded: another
    for args in ((state, 0), (state, 1)):
        jax.block_until_ready(programs.step(*args))
        jax.block_until_ready(programs.checked(*args))
    jax.block_until_ready(programs.check(state.mean))
    assert traces == [(4,), (4,)]


def test_checks_in_the_next_generations_batch_record_what_checks_after_each_do(checked_run,
                                                                             mesh):
    r, kept = checked_run
    alone = jaxdmp.train(episodes_task(fused=False), generations=30, mesh=mesh, **KW)
    assert r.programs["checked"] == "jit" and alone.programs["checked"] is None
    g = r.criterion_generation
    assert g is not None and g == alone.criterion_generation
    np.testing.assert_array_equal(r.history.criterion_met, alone.history.criterion_met)
    for a, b in zip(r.history.generation, alone.history.generation, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5)
    np.testing.assert_allclose(r.criterion_params, alone.criterion_params, rtol=1e-5)
    # every generation was recorded once, in order, with its check's result
    assert [p.generation for p in kept] == list(range(1, 31))
    assert [bool(p.history.criterion_met[-1]) for p in kept] == list(r.history.criterion_met)


def test_a_checked_run_resumed_from_any_record_is_bit_for_bit(checked_run, mesh):
    r, kept = checked_run
    g = r.criterion_generation
    for at in (1, g - 1, g, g + 1):  # checks pending in the next batch, or no longer run
        rest = jaxdmp.train(episodes_task(), generations=30, mesh=mesh, resume=kept[at - 1],
                            **KW)
        for a, b in zip(jax.tree.leaves(rest.state), jax.tree.leaves(r.state), strict=True):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(rest.history.generation, r.history.generation, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(rest.history.criterion_met, r.history.criterion_met)
        assert rest.criterion_generation == g


def test_a_checked_run_stops_at_the_generation_that_met_the_criterion(checked_run, mesh):
    r, kept = checked_run
    g = r.criterion_generation
    stopped = jaxdmp.train(episodes_task(), generations=30, mesh=mesh, stop_on="criterion", **KW)
    assert stopped.stop.generation == g and len(stopped.history) == g
    # the generation run beside the last check is dropped: the state is generation g's
    for a, b in zip(jax.tree.leaves(stopped.state), jax.tree.leaves(kept[g - 1].state),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_resume_from_a_saved_checkpoint_is_bit_for_bit(full, tmp_path):
    """Five generations, a checkpoint file, then the rest: equal to one run of 30."""
    path = str(tmp_path / "ck.npz")
    kept = []
    task = sphere_task()
    jaxdmp.train(task, generations=5, checkpoint=kept.append, **KW)
    assert [p.generation for p in kept] == [1, 2, 3, 4, 5]
    checkpoint.save(path, kept[-1], {"run": "sphere"})
    template = es.init(training.optimizer(task, popsize=8), task.x0, KW["key"])
    progress, config = checkpoint.load(path, template)
    assert config == {"run": "sphere"} and progress.generation == 5
    rest = jaxdmp.train(task, generations=30, resume=progress, **KW)
    for a, b in zip(jax.tree.leaves(rest.state), jax.tree.leaves(full.state), strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(rest.history.generation, full.history.generation, strict=True):
        np.testing.assert_array_equal(a, b)
    assert rest.criterion_generation == full.criterion_generation


def test_minimize_runs_the_same_loop(full):
    task = sphere_task()
    res = jaxdmp.minimize(task.cost, task.x0, sigma=task.sigma, generations=30, **KW)
    np.testing.assert_array_equal(res.history.best_cost, full.history.generation.best_cost)
    np.testing.assert_array_equal(res.best_params, full.best_params)


def test_the_core_runs_without_mujoco_brax_or_plotting(tmp_path):
    """fit, rollout, step, training.minimize and train with mujoco, mujoco-mjx, brax,
    matplotlib and tqdm unimportable (the core install: jax, numpy, optax, evosax)."""
    script = tmp_path / "core.py"
    script.write_text(textwrap.dedent("""
        import sys
        BLOCKED = ("mujoco", "brax", "matplotlib", "tqdm", "imageio", "jaxdmp_envs")
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"{name} is blocked")
        sys.meta_path.insert(0, Block())
        import jax, jax.numpy as jnp
        import jaxdmp
        from jaxdmp import es, tasks
        dmp = jaxdmp.DiscreteDMP(n_basis=10)
        t = jnp.linspace(0.0, 1.0, 50)
        p = jaxdmp.fit(dmp, t, jnp.sin(t)[:, None])
        traj = jaxdmp.rollout(dmp, p, n_steps=100, dt=0.01)
        s = jaxdmp.step(dmp, p, jaxdmp.initial_state(dmp, p), 0.01)
        res = jaxdmp.minimize(lambda x: jnp.sum(x**2), jnp.ones(3), sigma=0.5,
                                generations=5, key=jax.random.key(0))
        r = jaxdmp.train(tasks.make("toy"), generations=2, popsize=6, key=jax.random.key(0))
        assert jnp.isfinite(traj.y).all() and jnp.isfinite(res.best_cost)
        assert not any(m.split(".")[0] in BLOCKED for m in sys.modules), sorted(sys.modules)
        print("core ok", float(res.best_cost) < 3.0, len(r.history))
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-3:] == ["ok", "True", "2"]


def test_a_resumed_run_runs_each_generation_with_the_same_program(checked_run, mesh,
                                                                  monkeypatch):
    """Which program runs generation g (alone, or with the check of g - 1) follows from
    the records before g, so the resumed run's calls are the uninterrupted run's."""
    r, kept = checked_run
    made = loop.programs_for

    def counted(calls):
        def programs_for(*args, **kw):
            p = made(*args, **kw)

            def step(state, g):
                calls.append(("step", g))
                return p.step(state, g)

            def checked(state, g):
                calls.append(("checked", g))
                return p.checked(state, g)

            def check(flat):
                calls.append(("check", None))
                return p.check(flat)

            step.source, checked.source = p.step.source, p.checked.source
            return training.Programs(step, check, checked)
        return programs_for

    full_calls, rest_calls = [], []
    monkeypatch.setattr(loop, "programs_for", counted(full_calls))
    full = jaxdmp.train(episodes_task(), generations=30, mesh=mesh, **KW)
    # generation 0 alone, every later one with the check of the one before (the mean
    # moves every generation, so every generation's is checked, the criterion met or
    # not), then the last generation's check alone, and the confirmation alone of the
    # latest pass in a batch where that check failed
    assert full_calls[:31] == ([("step", 0)] + [("checked", i) for i in range(1, 30)]
                               + [("check", None)])
    confirmations = 0 if full.history.passed[-1] == 1 else 1 + len(full.champion.refuted)
    assert full_calls[31:] == [("check", None)] * confirmations
    monkeypatch.setattr(loop, "programs_for", counted(rest_calls))
    g = r.criterion_generation
    jaxdmp.train(episodes_task(), generations=30, mesh=mesh, resume=kept[g // 2], **KW)
    assert rest_calls == full_calls[g // 2 + 1:]


@pytest.mark.parametrize("in_batch", [False, True])
def test_a_mean_that_drifts_off_the_criterion_hands_back_its_champion(drifting_task, mesh,
                                                                      in_batch):
    task = drifting_task(in_batch)
    r = jaxdmp.train(task, generations=12, mesh=mesh, **KW)
    passed = r.history.passed
    assert np.all(passed >= 0)  # final="mean": every generation's mean is checked
    last = int(np.flatnonzero(passed == 1)[-1]) + 1
    assert passed[0] == 1 and passed[-1] == 0 and r.criterion_generation == 1
    # the final mean fails the criterion; the champion, the latest mean that passed, meets it
    assert not bool(task.criterion(task.metrics(r.mean)))
    assert r.champion.generation == last and r.champion.refuted == ()
    assert r.champion.metrics["x0"] < 0.5
    np.testing.assert_allclose(r.champion.metrics["x0"],
                               float(task.metrics(r.champion.params)["x0"]), rtol=1e-6)
    np.testing.assert_array_equal(r.params, r.champion.params)
    assert r.reported() == ("champion", r.champion.params, last)
    assert r.reported("mean").name == "mean" and r.reported("mean").generation == 12
    np.testing.assert_array_equal(r.reported("mean").params, r.mean)
    np.testing.assert_array_equal(r.reported("best").params, r.best_params)
    assert r.passes.size == int(np.sum(passed == 1))
    np.testing.assert_array_equal(r.passes.generation, np.flatnonzero(passed == 1) + 1)
    assert r.passes.alone.all() != in_batch  # checks in a batch are confirmed alone after


def test_a_pass_in_a_batch_counts_only_once_a_check_alone_confirms_it():
    """The champion is the latest pass that a check alone confirms: a pass in a
    generation's batch that the check alone refutes (float rounding on a borderline
    gait) is passed over, and named."""
    passes = training.Passes.empty(2)
    for g, alone in ((3, True), (5, False), (8, False)):
        passes = passes.append(g, np.full(2, float(g), np.float32), alone, {"x": g})
    calls = []

    def check(flat):  # the check alone: generation 8's parameters fail it
        calls.append(float(flat[0]))
        return flat[0] < 7, {"x": flat[0] + 0.5}

    champ = training.champion(passes, check, lambda flat: flat)
    assert calls == [8.0, 5.0]  # the latest first, down to the first confirmed
    assert champ.generation == 5 and champ.refuted == (8,)
    assert champ.metrics == {"x": 5.5}  # the check alone's metrics
    np.testing.assert_array_equal(champ.params, [5.0, 5.0])
    # a pass that a check alone made is its own confirmation
    assert training.champion(passes._replace(alone=np.ones(3, bool)), check,
                             lambda f: f).generation == 8
    assert training.champion(training.Passes.empty(2), check, lambda f: f) is None


def test_a_resumed_run_keeps_the_champion_bit_for_bit(drifting_task, mesh, tmp_path):
    task = drifting_task(in_batch=True)
    kept = []
    full = jaxdmp.train(task, generations=12, mesh=mesh, checkpoint=kept.append, **KW)
    g = full.champion.generation
    template = es.init(training.optimizer(task, popsize=8), task.x0, KW["key"])
    for at in (1, g - 1, g, g + 1):  # before the champion, at it and after
        path = str(tmp_path / f"ck{at}.npz")
        checkpoint.save(path, kept[at - 1], {})
        progress, _ = checkpoint.load(path, template)
        rest = jaxdmp.train(task, generations=12, mesh=mesh, resume=progress, **KW)
        assert rest.champion.generation == g and rest.champion.metrics == full.champion.metrics
        np.testing.assert_array_equal(rest.champion.params, full.champion.params)
        for a, b in zip(rest.passes, full.passes, strict=True):
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
                np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(rest.history.passed, full.history.passed)
