"""The DMP core: phase and transformation systems, basis functions, fitting to
demonstrations, integration, coupling terms, Cartesian poses and final velocities.

Pure functions over small parameter pytrees, batched by leading dimensions or ``vmap``;
nothing here imports an optimizer or a simulator.

- :mod:`~jaxdmp.dmp.systems`: the formulations (:class:`DiscreteDMP`,
  :class:`RhythmicDMP`), their parameters and states, the forcing term;
- :mod:`~jaxdmp.dmp.basis`: Gaussian and von Mises basis functions;
- :mod:`~jaxdmp.dmp.fit`: imitation learning (LWR, ridge, gradient refinement);
- :mod:`~jaxdmp.dmp.integrate`: Euler and RK4 rollouts and single steps;
- :mod:`~jaxdmp.dmp.coupling`: coupling terms (obstacle avoidance, phase feedback);
- :mod:`~jaxdmp.dmp.cartesian`, :mod:`~jaxdmp.dmp.final_velocity`: pose DMPs and DMPs
  that end in motion;
- :mod:`~jaxdmp.dmp.validate`: the input validation that runs before anything compiles.
"""

from jaxdmp.dmp import cartesian, coupling, final_velocity
from jaxdmp.dmp.cartesian import (
    CartesianDMP,
    CartesianParams,
    PoseState,
    PoseTrajectory,
    cartesian_params,
)
from jaxdmp.dmp.fit import finite_difference, fit, resample
from jaxdmp.dmp.integrate import Trajectory, rollout, step
from jaxdmp.dmp.systems import (
    DMP,
    DiscreteDMP,
    DiscreteParams,
    DMPState,
    RhythmicDMP,
    RhythmicParams,
    discrete_params,
    forcing,
    initial_state,
    rhythmic_params,
)

__all__ = ["DMP", "CartesianDMP", "CartesianParams", "DMPState", "DiscreteDMP",
           "DiscreteParams", "PoseState", "PoseTrajectory", "RhythmicDMP", "RhythmicParams",
           "cartesian", "coupling", "final_velocity",
           "Trajectory", "cartesian_params", "discrete_params", "finite_difference", "fit",
           "forcing", "initial_state", "resample", "rhythmic_params", "rollout", "step"]
