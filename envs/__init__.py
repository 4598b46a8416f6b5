"""jaxdmp_envs: MuJoCo MJX environments for jaxdmp (installed from the ``envs/`` folder).

Importing the package registers the Brax environments, so that
``brax.envs.get_environment("jaxdmp_walker")`` creates the five-link biped and
``"jaxdmp_quadruped"`` the cat-sized quadruped.
"""

import os

# Offscreen rendering (videos) through EGL unless the user chose a backend; Mesa's EGL
# works without a GPU or a display.
os.environ.setdefault("MUJOCO_GL", "egl")

from brax import envs as _brax_envs  # noqa: E402
from jaxdmp_envs.quadruped import Quadruped  # noqa: E402
from jaxdmp_envs.walker import Walker  # noqa: E402

_brax_envs.register_environment("jaxdmp_walker", Walker)
_brax_envs.register_environment("jaxdmp_quadruped", Quadruped)

__all__ = ["Quadruped", "Walker"]
