import os

# Two CPU devices, as jaxdmp-train sets up on a 2-core machine, so that the sharded
# population path is what the tests run (set before JAX starts its backends).
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_force_host_platform_device_count=2").strip()

# One compile cache for the whole test session (and across runs).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/jaxdmp/jax"))

import jax  # noqa: E402
import pytest  # noqa: E402

try:  # the OpenGL backend for videos, chosen before any test module imports mujoco
    import jaxdmp_envs  # noqa: E402,F401
except ImportError:  # the core library alone
    pass

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@pytest.fixture
def x64():
    """Run a test in float64 (closed-form and finite-difference comparisons)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def script():
    """``script(name)``: the module of ``scripts/NAME.py`` (the runnable examples)."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"example_{name}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
