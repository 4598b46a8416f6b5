import os

# Two CPU devices, as jaxdmp-train sets up on a 2-core machine, so that the sharded
# population path is what the tests run (set before JAX starts its backends).
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_force_host_platform_device_count=2").strip()

import jax  # noqa: E402
import pytest  # noqa: E402

import jaxdmp  # noqa: E402
from jaxdmp.cli.cache import cache_dir  # noqa: E402

# One compile cache for the whole test session (and across runs), for the test processes
# and the interpreters they start: the command's folder (jaxdmp.cli.cache), so the tests
# load what it compiled. Every compile is kept, the small ones too, as the command keeps
# them: building the quadruped's task runs about 1,200 tiny eager ops (its stand pose's
# forward pass), each one compile, in every process that builds it.
if cache_dir() is not None:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", cache_dir())
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))

# The CPU speed-ups, as the training command turns them on (before JAX's first
# computation); CI runs the tests that compare results a second time with
# JAXDMP_CPU_SPEEDUPS=off, which makes this call change nothing.
SPEEDUPS = jaxdmp.accelerate_cpu()


# The files that take the most worker time (the JUnit report of a full run gives it). The
# two workers take whole files in collection order (pyproject's --dist loadfile,
# --no-loadscope-reorder), so these start first and the run ends on short files rather
# than on one worker finishing a long one.
LONGEST_FIRST = ("test_distributed.py", "test_robustness.py", "test_native.py",
                 "test_feedback.py", "test_bench.py", "test_walker.py", "test_robots.py",
                 "test_quadruped.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Each test file traces from empty JAX caches (:func:`jax.clear_caches`), so that
    its programs do not depend on which files ran before it in the worker. A program
    traced after other programs in the same process can lower with its helper
    functions split differently (a robustness cost, after its file's earlier tests,
    lowered with two more ``_where`` functions than alone); then it misses the
    persistent compilation cache and compiles again."""
    jax.clear_caches()
    yield


@pytest.fixture
def x64():
    """Run a test in float64 (closed-form and finite-difference comparisons)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="session")
def script():
    """``script(name)``: the module of ``scripts/NAME.py`` (the runnable examples), loaded
    anew at each call."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"example_{name}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def drifting_task():
    """``drifting_task(in_batch=False)``: a task whose CMA-ES mean meets its criterion
    early and fails it later, as a walker's mean that walks and then drifts to a gait
    that falls. The cost pulls the mean of x (4,) from 0 to 1; the criterion asks for
    ``x[0] < 0.5`` at every checked condition. With ``in_batch``, the task declares its
    episodes, so that its checks run in the next generation's batch."""
    import jax.numpy as jnp

    from jaxdmp import es, tasks

    def run(x, c):
        j = jnp.sum((x - 1.0 - c) ** 2)
        return j, {"cost": j, "x0": x[0] + c}

    eps = es.Episodes(run, lambda key: 0.05 * jax.random.normal(key),
                            jnp.array([0.0, 0.02, -0.02]),
                            lambda j, m: {"cost": jnp.max(j), "x0": jnp.max(m["x0"])})

    def make(in_batch: bool = False):
        return tasks.Task(name="drift", x0=jnp.zeros(4), cost=eps.cost(), metrics=eps.metrics,
                          sigma=0.3, final="mean", criterion=lambda m: m["x0"] < 0.5,
                          episodes=eps if in_batch else None)

    return make


if os.environ.get("JAXDMP_TEST_COMPILE_LOG"):
    # Profiling the suite: one line per trace, lowering and XLA compile in this process
    # (time, test, event, function, seconds), in a file per process under the folder
    # that JAXDMP_TEST_COMPILE_LOG names. The interpreters that tests start are not
    # logged; their time shows in pytest's --durations.
    import time

    _log = open(os.path.join(os.environ["JAXDMP_TEST_COMPILE_LOG"], f"{os.getpid()}.tsv"), "a")

    def _log_compile(event: str, seconds: float, **kw) -> None:
        if event.startswith("/jax/core/compile/"):
            test = os.environ.get("PYTEST_CURRENT_TEST", "-").split(" ")[0]
            _log.write(f"{time.time():.1f}\t{test}\t{event.rsplit('/', 1)[-1]}\t"
                       f"{kw.get('fun_name', '')}\t{seconds:.3f}\n")
            _log.flush()

    jax.monitoring.register_event_duration_secs_listener(_log_compile)
