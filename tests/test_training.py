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
from jaxdmp import checkpoint, optimize, tasks, training


def sphere_task(criterion=True):
    """A 4-d sphere whose criterion (cost < 0.1 at the reported mean) CMA-ES meets."""
    def cost(x):
        return jnp.sum((x - 1.0) ** 2)

    return tasks.Task(name="sphere", x0=jnp.zeros(4), cost=cost,
                      metrics=lambda x: {"cost": cost(x)}, sigma=0.5, final="mean",
                      criterion=(lambda m: m["cost"] < 0.1) if criterion else None)


KW = dict(popsize=8, key=jax.random.key(3))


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
    assert r.programs == dict(generation="jit", check=None)


def test_resume_from_a_saved_checkpoint_is_bit_for_bit(full, tmp_path):
    """Five generations, a checkpoint file, then the rest: equal to one run of 30."""
    path = str(tmp_path / "ck.npz")
    kept = []
    task = sphere_task()
    jaxdmp.train(task, generations=5, checkpoint=kept.append, **KW)
    assert [p.generation for p in kept] == [1, 2, 3, 4, 5]
    checkpoint.save(path, kept[-1], {"run": "sphere"})
    template = optimize.init(training.optimizer(task, popsize=8), task.x0, KW["key"])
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
    res = optimize.minimize(task.cost, task.x0, sigma=task.sigma, generations=30, **KW)
    np.testing.assert_array_equal(res.history.best_cost, full.history.generation.best_cost)
    np.testing.assert_array_equal(res.best_params, full.best_params)


def test_the_core_runs_without_mujoco_brax_or_plotting(tmp_path):
    """fit, rollout, step, optimize.minimize and train with mujoco, mujoco-mjx, brax,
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
        from jaxdmp import optimize, tasks
        dmp = jaxdmp.DiscreteDMP(n_basis=10)
        t = jnp.linspace(0.0, 1.0, 50)
        p = jaxdmp.fit(dmp, t, jnp.sin(t)[:, None])
        traj = jaxdmp.rollout(dmp, p, n_steps=100, dt=0.01)
        s = jaxdmp.step(dmp, p, jaxdmp.initial_state(dmp, p), 0.01)
        res = optimize.minimize(lambda x: jnp.sum(x**2), jnp.ones(3), sigma=0.5,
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
