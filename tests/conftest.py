import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering without a display

# One compile cache for the whole test session (and across runs).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/jaxdmp/jax"))

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@pytest.fixture
def x64():
    """Run a test in float64 (closed-form and finite-difference comparisons)."""
    with jax.enable_x64(True):
        yield
