"""The program cache (jax.export): a loaded program equals tracing, keys separate
entries, and the training command's second start loads instead of tracing."""

import json
import os
import subprocess
import sys
from concurrent.futures import Future

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp import es
from jaxdmp.cli import programs
from jaxdmp.es import host


def cost(x):
    return jnp.sum((x - 1.0) ** 2) + jnp.sin(3.0 * x[0])


@pytest.fixture()
def cache(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXDMP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("JAXDMP_PROGRAM_CACHE", raising=False)
    return tmp_path / "cache" / "programs"


def make_generation(mesh):
    opt = es.cma_es(jnp.zeros(5), sigma=0.3, popsize=8)
    state = es.init(opt, jnp.zeros(5), jax.random.key(0))

    def generation(state, key_data, g):
        k = jax.random.fold_in(jax.random.wrap_key_data(key_data), g)
        return es.generation(opt, cost, state, k, mesh)

    return generation, state, jax.random.key_data(jax.random.key(1))


@pytest.mark.parametrize("sharded", [False, True], ids=["one-device", "mesh"])
def test_exported_then_loaded_program_equals_jit(cache, sharded):
    mesh = es.population_mesh() if sharded else None
    generation, state, key_data = make_generation(mesh)
    args = (state, key_data, 0)
    first = programs.load_or_export(generation, args, name="gen", key="test", mesh=mesh)
    again = programs.load_or_export(generation, args, name="gen", key="test", mesh=mesh)
    assert (first.source, again.source) == ("exported", "loaded")
    assert len(list(cache.glob("gen-*.stablehlo"))) == 1
    ref_state, ref_m = jax.jit(generation)(state, key_data, 0)
    for fn in (first, again):
        s, m = state, None
        for g in range(3):
            s, m = fn(s, key_data, g)
        r = state
        for g in range(3):
            r, ref_m = jax.jit(generation)(r, key_data, g)
        np.testing.assert_array_equal(np.asarray(es.local(s.mean)), np.asarray(r.mean))
        np.testing.assert_array_equal(np.asarray(es.local(m.best_so_far)),
                                      np.asarray(ref_m.best_so_far))
    with pytest.raises(ValueError, match="argument structure"):
        again(state, key_data)
    # loading needs neither the function nor arguments (jaxdmp-train starts it first)
    assert programs.load("gen", "another key", mesh) is None
    alone = programs.load("gen", "test", mesh)
    np.testing.assert_array_equal(np.asarray(es.local(alone(*args)[0].mean)),
                                  np.asarray(jax.jit(generation)(*args)[0].mean))
    lazy = programs.load("gen", "test", mesh, eager=False)  # compiles at its first call
    assert lazy._compiled is None
    np.testing.assert_array_equal(np.asarray(es.local(lazy(*args)[0].mean)),
                                  np.asarray(jax.jit(generation)(*args)[0].mean))


def test_keys_and_switches(cache, monkeypatch):
    generation, state, key_data = make_generation(None)
    args = (state, key_data, 0)
    a = programs.load_or_export(generation, args, name="gen", key={"sigma": 0.3})
    b = programs.load_or_export(generation, args, name="gen", key={"sigma": 0.4})
    assert a.source == b.source == "exported"  # another key: another entry
    assert len(list(cache.glob("gen-*.stablehlo"))) == 2
    (next(cache.glob("gen-*.stablehlo"))).write_bytes(b"not a program")  # a corrupt entry
    assert {programs.load_or_export(generation, args, name="gen", key=k).source
            for k in ({"sigma": 0.3}, {"sigma": 0.4})} == {"exported", "loaded"}
    monkeypatch.setenv("JAXDMP_PROGRAM_CACHE", "off")
    assert programs.program_dir() is None
    off = programs.load_or_export(generation, args, name="gen", key={"sigma": 0.3})
    assert off.source == "traced"
    np.testing.assert_array_equal(off(*args)[0].mean, a(*args)[0].mean)


def test_a_runs_end_programs_are_prefetched_and_equal_the_first_runs(cache):
    # a plain function and one with a host stage (as the native backend's metrics):
    # the first run traces and saves them at their first call; a later run's prefetch
    # finds them (both halves of the staged one), and they give the same values
    stage = host.Staged(plan=lambda x: 2.0 * x, simulate=lambda p: np.sin(p),
                        result_shape=lambda s: s, finish=lambda x, p, r: jnp.sum(r * x))
    plain, staged = es.Evaluator(cost), es.staged(stage)
    x = jnp.linspace(0.0, 1.0, 5)
    keys = {"generation": "g", "check": {"task": "prefetch-test"}}
    first = programs.ProgramCache("t", keys)
    assert first.prefetch(("metrics", "episode")) == []
    values = [first.function(plain, "metrics")(x), first.function(staged, "episode")(x)]
    later = programs.ProgramCache("t", keys)
    assert later.prefetch(("metrics", "episode")) == ["metrics", "episode-plan",
                                                      "episode-finish"]
    assert later.loaded["metrics"].source == "loaded"
    again = [later.function(plain, "metrics")(x), later.function(staged, "episode")(x)]
    np.testing.assert_array_equal(np.asarray(again), np.asarray(values))
    np.testing.assert_allclose(np.asarray(values[1]), np.sum(np.sin(2.0 * np.asarray(x)) * x),
                               rtol=1e-6)


def test_the_digest_covers_the_sources_and_versions():
    d = programs.source_digest()
    assert len(d) == 64 and d == programs.source_digest()
    assert programs.entry_digest("x", 1) != programs.entry_digest("x", 2)
    assert dict(programs._versions())["jax"] == jax.__version__


def test_second_training_start_loads_its_programs(tmp_path):
    env = dict(os.environ, JAXDMP_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("JAXDMP_PROGRAM_CACHE", None)
    results = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        cmd = [sys.executable, "-m", "jaxdmp.cli", "--env", "toy", "--popsize", "8",
               "--generations", "3", "--no-progress", "--out", str(out)]
        subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=300)
        results.append(json.loads((out / "result.json").read_text()))
    assert results[0]["startup"]["programs"]["generation"] == "exported"
    assert results[1]["startup"]["programs"]["generation"] == "loaded"
    # the end's metrics program: traced at the end of the first run, loaded (and
    # compiling in the background) from the end of the second run's first generation
    assert results[0]["startup"]["prefetched"] == []
    assert results[1]["startup"]["prefetched"] == ["metrics"]
    assert results[1]["best_cost"] == results[0]["best_cost"]
    assert results[1]["final_mean_metrics"] == results[0]["final_mean_metrics"]
    assert (tmp_path / "run0" / "history.csv").read_text().splitlines()[1].split(",")[:8] == \
        (tmp_path / "run1" / "history.csv").read_text().splitlines()[1].split(",")[:8]


def test_a_task_from_python_c_code_is_traced_not_cached():
    """Code given to ``python -c`` has no file to hash, so a program closing over it is
    never cached (an edit could not miss the cache): its digest is None, not an error."""
    code = ("from jaxdmp.cli import programs; import jaxdmp.tasks as t; "
            "t.register('c_task', lambda **kw: t.make('toy', **kw)); "
            "print(programs.package_digest('__main__'), programs.source_digest(), "
            "programs._path('x', 1))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["None", "None", "None"]


def test_a_single_module_tasks_file_is_in_the_digest(tmp_path, monkeypatch):
    """A task defined in a module of one file (not a package) keys its programs on that
    file's bytes: an edit misses the cache."""
    (tmp_path / "one_file_task.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    first = programs.package_digest("one_file_task")
    (tmp_path / "one_file_task.py").write_text("X = 2\n")
    programs.package_digest.cache_clear()
    assert programs.package_digest("one_file_task") != first


class HeldPool:
    """An executor whose jobs run only when the test releases them, in its order."""

    def __init__(self):
        self.jobs = []

    def submit(self, fn):
        self.jobs.append((fn, Future()))
        return self.jobs[-1][1]

    def release(self, i):
        fn, fut = self.jobs[i]
        fut.set_result(fn())


def test_a_cold_check_alone_compiles_after_the_generation_with_the_check(cache, monkeypatch):
    pool = HeldPool()
    monkeypatch.setattr(programs, "_POOL", pool)
    x = jnp.zeros(3)
    progs = programs.ProgramCache("held", {"generation": "g", "check": "c"})
    gen = progs.program(lambda x: x + 1.0, (x,), "generation")
    checked = progs.program(lambda x: x * 2.0, (x,), "generation-checked")
    check = progs.program(lambda x: x - 1.0, (x,), "check")
    assert [p.source for p in (gen, checked, check)] == ["exported"] * 3
    assert len(pool.jobs) == 2  # the generation's compiles; the check's waits
    pool.release(0)
    assert len(pool.jobs) == 2
    pool.release(1)  # the generation with the check compiled: now the check alone
    assert len(pool.jobs) == 3
    pool.release(2)
    np.testing.assert_array_equal(check(x), x - 1.0)
    np.testing.assert_array_equal(checked(x), x * 2.0)
