"""jaxdmp_envs: MuJoCo environments for jaxdmp (installed from the ``envs/`` folder).

The robots' episodes run on MuJoCo MJX (:mod:`jaxdmp_envs.common`, Brax ``Env``s) or
on C MuJoCo's rollout (:mod:`jaxdmp_envs.native`), with the same models, records and
metrics. Importing the package registers the Brax environments, so that
``brax.envs.get_environment("jaxdmp_walker")`` creates the five-link biped and
``"jaxdmp_quadruped"`` the cat-sized quadruped. It changes nothing else in the process:
no environment variable, no XLA flag, no lowering rule. The physics step opens
:func:`jaxdmp.cpu.scope`, where the CPU speed-ups apply once a program has asked for
them with :func:`jaxdmp.accelerate_cpu`.

Every robot is a :class:`Robot`: the walker and the quadruped
(:data:`jaxdmp_envs.walker.ROBOT`, :data:`jaxdmp_envs.quadruped.ROBOT`) and a legged
robot from its own MJCF file (:meth:`Robot.from_mjcf`). :func:`gait_task` builds any
robot's training task (:mod:`jaxdmp_envs.task`).
"""

import contextlib
import io

from jaxdmp_envs import opengl

# mujoco, imported so that a MUJOCO_GL whose library does not load cannot crash it
opengl.import_mujoco()

# MJX reports on stdout, at every import, that the optional mujoco-warp (its GPU
# backend) is not installed; these environments run MJX's JAX implementation.
with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx.warp  # noqa: E402,F401

from brax import envs as _brax_envs  # noqa: E402
from jaxdmp_envs.legged import LeggedEnv  # noqa: E402
from jaxdmp_envs.quadruped import Quadruped  # noqa: E402
from jaxdmp_envs.robot import GaitPlan, Robot, RobotFileError  # noqa: E402
from jaxdmp_envs.task import gait_task  # noqa: E402
from jaxdmp_envs.walker import Walker  # noqa: E402

_brax_envs.register_environment("jaxdmp_walker", Walker)
_brax_envs.register_environment("jaxdmp_quadruped", Quadruped)

__all__ = ["GaitPlan", "LeggedEnv", "Quadruped", "Robot", "RobotFileError", "Walker",
           "gait_task"]
