"""Independent references the tests compare against (oracles), kept out of the library."""

import mujoco
import numpy as np


def replay_c_mujoco(mj_model: mujoco.MjModel, qpos0, targets, n_frames: int) -> np.ndarray:
    """Replay an episode's servo targets (n + 1, nu) in C MuJoCo (float64) from ``qpos0``
    at rest, each target held for ``n_frames`` physics steps as the environment does;
    returns the final qpos: the reference that MJX episodes are tested against."""
    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.asarray(qpos0, np.float64)
    targets = np.asarray(targets, np.float64)
    d.ctrl[:] = targets[0]
    mujoco.mj_forward(mj_model, d)
    for q in targets[1:]:
        d.ctrl[:] = q
        for _ in range(n_frames):
            mujoco.mj_step(mj_model, d)
    return d.qpos.copy()
