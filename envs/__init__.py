"""jaxdmp_envs: MuJoCo environments for jaxdmp (installed from the ``envs/`` folder).

The robots' episodes run on MuJoCo MJX (:mod:`jaxdmp_envs.common`, Brax ``Env``s) or
on C MuJoCo's rollout (:mod:`jaxdmp_envs.native`), with the same models, records and
metrics. Importing the package registers the Brax environments, so that
``brax.envs.get_environment("jaxdmp_walker")`` creates the five-link biped and
``"jaxdmp_quadruped"`` the cat-sized quadruped. It also lowers large batched
Cholesky factorizations and triangular solves on the CPU in sub-batches that jaxlib
runs inline (:mod:`jaxdmp_envs.lapack`), which keeps vmapped MJX programs from hanging,
and lowers the physics step's small dots and sums as XLA's own loop code, so that the
solver's loops compile as single kernels (:mod:`jaxdmp_envs.fused`).
Importing it first asks XLA to compile small loops, such as MJX's line search, as
single kernels (:func:`jaxdmp.devices.request_small_loop_kernels`), before anything
here starts JAX's backends.
"""

import contextlib
import io

from jaxdmp_envs import fused, lapack, opengl

# Importing jaxdmp asks XLA for the small-loop kernels, before the MJX and Brax imports
# below start JAX's backends (lapack and opengl start nothing).
import jaxdmp  # noqa: F401, E402

# Large batched LAPACK calls in sub-batches on the CPU: jaxlib 0.10's split batches can
# deadlock the 2-core thread pool when MJX runs two at once (see jaxdmp_envs.lapack).
lapack.install()

# MJX's small dots and sums as XLA loop code inside the physics step, so that its
# solver loops compile as single kernels (see jaxdmp_envs.fused).
fused.install()

# Before mujoco loads: an OpenGL backend whose library is there, or none (videos only).
opengl.choose_backend()

# MJX reports on stdout, at every import, that the optional mujoco-warp (its GPU
# backend) is not installed; these environments run MJX's JAX implementation.
with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx.warp  # noqa: E402,F401

from brax import envs as _brax_envs  # noqa: E402
from jaxdmp_envs.quadruped import Quadruped  # noqa: E402
from jaxdmp_envs.walker import Walker  # noqa: E402

_brax_envs.register_environment("jaxdmp_walker", Walker)
_brax_envs.register_environment("jaxdmp_quadruped", Quadruped)

__all__ = ["Quadruped", "Walker"]
