"""A trained gait as the evaluation scripts read it back: the robot it was trained on,
its plan, its closed loop, and its saved parameters.

    r, plan, loop = trained.gait("walker", "posture,placement")
    x = trained.load_params("runs/walker-balance/seed0", "walker")

The environment names are the training command's robots (:data:`ENVS`); a robot from an
MJCF file is named by its path instead.
"""

from __future__ import annotations

import json
import os

import numpy as np
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs import quadruped, robustness, walker
from jaxdmp_envs import task as gait_tasks
from jaxdmp_envs.robot import GaitPlan, Robot

ENVS = ("walker", "walker_report", "quadruped", "quadruped_full", "dog")


def gait(env_name: str, feedback: str = "none", robot_file: str | Robot | None = None,
         t_max: float = 10.0) -> tuple[Robot, GaitPlan, closed_loop.Loop | None]:
    """``(robot, plan, loop or None)``: the robot's description (its suite), its gait's
    plan (:func:`jaxdmp_envs.task.plan_of`, episodes of ``t_max`` s) and, for a
    ``feedback`` other than "none", the closed-loop gait. ``robot_file``: a robot from its
    MJCF (the file's solver options, as ``jaxdmp-train --robot`` trains it), as a path
    (read with the defaults of :meth:`Robot.from_mjcf`) or as the :class:`Robot` read
    (:func:`robot_of_runs`); ``env_name`` "dog": the project's dog (tuned)."""
    if isinstance(robot_file, Robot):
        r, options = robot_file, {}
    elif robot_file is not None:
        r, options = Robot.from_mjcf(robot_file), {}
    elif env_name == "dog":
        r, options = Robot.from_mjcf(gait_tasks.DOG_XML), {"tuned": True}
    elif env_name.startswith("walker"):
        r = walker.ROBOT
        options = {"gait": "report" if env_name == "walker_report" else "symmetric"}
    else:
        r = quadruped.ROBOT
        options = {"gait": "full" if env_name == "quadruped_full" else "trot"}
    p = gait_tasks.plan_of(r, t_max=t_max, **options)
    if feedback == "none":
        return r, p, None
    return r, p, closed_loop.with_balance(p.loop(closed_loop.canonical(feedback)), p.env, r,
                                          p.x0)


def robot_of_runs(robot_file: str, paths: list[str], contacts: str | None = None) -> Robot:
    """The robot in ``robot_file`` as the runs among ``paths`` (run directories; other
    paths, ``.npz`` or ``.npy`` files, say nothing of it) learned on: the feet, gait,
    period and contacts of their ``result.json`` (:meth:`Robot.from_record`), or the
    file's defaults where no path is a run. ``contacts``: another choice than the runs'.
    ValueError where the runs were trained with different options, or on other bytes
    than the file's."""
    records = []
    for path in paths:
        if os.path.isdir(path):
            with open(os.path.join(path, "result.json")) as f:
                records.append((path, json.load(f)))
    if not records:
        return Robot.from_mjcf(robot_file, contacts=contacts or "file")
    options = ("robot_sha256", "feet", "gait", "period", "contacts")
    first_path, first = records[0]
    for path, r in records[1:]:
        differ = [k for k in options if r.get(k) != first.get(k)]
        if differ:
            raise ValueError(f"{path} and {first_path} were trained with different "
                             f"{', '.join(differ)}: evaluate them apart")
    return Robot.from_record(first, path=robot_file, contacts=contacts)


def load_params(path: str, env_name: str):
    """The parameters in ``path``: a run directory (its ``best_params.npz``, whose
    ``result.json`` must be of ``env_name``, or "robot" for a robot from a file), an
    ``.npz`` or an ``.npy``: the weights (float32), or ``{"weights", "gains"}`` for a closed
    loop with balance terms. ValueError for a run of another robot."""
    if os.path.isdir(path):
        with open(os.path.join(path, "result.json")) as f:
            r = json.load(f)
        trained = r["env"] if not r.get("robot") else "robot"
        if trained != env_name:
            raise ValueError(f"{path} is a run of {trained!r}, not {env_name!r}")
        path = os.path.join(path, "best_params.npz")
    if path.endswith(".npz"):
        with np.load(path) as z:
            if "gains" in z:
                return {k: np.asarray(z[k], np.float32) for k in ("gains", "weights")}
            return np.asarray(z["params"], np.float32)
    return np.asarray(np.load(path), np.float32)


def load_slope_gait(path: str, env_name: str) -> tuple[dict, float]:
    """A gait trained on one slope (``scripts/train_condition.py --condition "+6 deg"``):
    its parameters (:func:`load_params`) and the slope, rad (positive uphill), read from
    its run's ``result.json``. ValueError for a run on a condition that is not a slope, or
    without balance gains (a slope schedule blends gaits that estimate the slope)."""
    with open(os.path.join(path, "result.json")) as f:
        r = json.load(f)
    label = r.get("condition")
    degrees = robustness.slope_of(label)
    if degrees is None or degrees == 0.0:
        raise ValueError(f"{path} is not a run on a slope (its condition: {label!r}); train "
                         f"one with scripts/train_condition.py --condition \"+6 deg\"")
    x = load_params(path, env_name)
    if not isinstance(x, dict):
        raise ValueError(f"{path} has no feedback gains: a slope schedule blends gaits with "
                         f"balance terms")
    return x, float(np.deg2rad(degrees))


def meets_there(path: str) -> bool:
    """Whether the gait of ``path``, a run of ``scripts/train_condition.py``, met the
    walking criterion on the condition it was trained for (its ``result.json``'s
    ``meets_criterion_there``). ValueError for a run of another kind."""
    with open(os.path.join(path, "result.json")) as f:
        r = json.load(f)
    if "meets_criterion_there" not in r:
        raise ValueError(f"{path} is not a run of scripts/train_condition.py")
    return bool(r["meets_criterion_there"])


def meeting(runs: list[str] | None) -> list[str | None] | None:
    """``runs`` (:func:`schedules`' uphill or downhill runs) with None in place of each run
    that did not meet the walking criterion on its own condition (:func:`meets_there`):
    a schedule that uses only the specialists that stood where they were trained."""
    return None if runs is None else [r if meets_there(r) else None for r in runs]


def schedules(loaded: list, uphill: list[str | None] | None,
              downhill: list[str | None] | None, env_name: str,
              dead_band: float | list[float] = 0.0) -> list:
    """The gaits ``loaded`` (:func:`load_params`'s, each with balance gains) scheduled on
    the slope with their ``uphill`` and ``downhill`` runs (one per gait, in order; None,
    for the list or for one gait's entry: that direction not scheduled, the flat gait runs
    there; :func:`load_slope_gait`), or as they are when neither is given; ``dead_band``
    rad: :func:`jaxdmp_envs.feedback.slope_schedule`'s, one for all or one per gait
    (:func:`nominal_dead_bands`). ValueError for a count that differs from the gaits', a
    run that is not on a slope of the direction it is given for, gaits without gains, or a
    dead band out of range."""
    if uphill is None and downhill is None:
        return loaded
    bands = list(dead_band) if isinstance(dead_band, list | tuple) else [dead_band] * len(loaded)
    out = []
    if len(bands) != len(loaded):
        raise ValueError(f"one dead band for all gaits or one per gait ({len(loaded)}); got "
                         f"{len(bands)}")
    for name, runs in (("--uphill", uphill), ("--downhill", downhill)):
        if runs is not None and len(runs) != len(loaded):
            raise ValueError(f"{name} takes one run per --params gait ({len(loaded)}); "
                             f"got {len(runs)}")
    for k, flat in enumerate(loaded):
        ups = load_slope_gait(uphill[k], env_name) if uphill and uphill[k] else (None, 0.1)
        downs = (load_slope_gait(downhill[k], env_name) if downhill and downhill[k]
                 else (None, -0.1))
        if not ups[1] > 0 or not downs[1] < 0:
            bad = uphill[k] if not ups[1] > 0 else downhill[k]
            raise ValueError(f"{bad}: an --uphill run must be on a slope up (+ deg) and a "
                             f"--downhill run on one down (- deg)")
        out.append(closed_loop.slope_schedule(flat, ups[0], downs[0], ups[1], downs[1],
                                              float(bands[k])))
    return out


def parse_dead_band(text: str) -> float | str:
    """A dead band as the scripts take it: degrees (a finite number >= 0), or "nominal"
    (:func:`nominal_dead_bands`). ValueError otherwise."""
    if text == "nominal":
        return text
    try:
        degrees = float(text)
    except ValueError:
        raise ValueError(f"a dead band is degrees or 'nominal'; got {text!r}") from None
    if not (np.isfinite(degrees) and degrees >= 0):
        raise ValueError(f"a dead band is a finite number of degrees >= 0; got {text!r}")
    return degrees


def dead_bands(dead_band: float | str, env_name: str, feedback: str, loaded: list,
               t_max: float = 10.0, robot_file: str | Robot | None = None) -> list[float]:
    """The slope schedule's dead band (rad) for each gait of ``loaded``, from a
    :func:`parse_dead_band` value: ``dead_band`` degrees for every gait, or "nominal":
    :func:`nominal_dead_bands`. ValueError for "nominal" and gaits without balance
    gains."""
    if dead_band != "nominal":
        return [float(np.deg2rad(dead_band))] * len(loaded)
    if not all(isinstance(x, dict) for x in loaded):
        raise ValueError("a slope schedule blends gaits with balance terms ({weights, gains})")
    return nominal_dead_bands(env_name, feedback, loaded, t_max, robot_file)


def nominal_dead_bands(env_name: str, feedback: str, loaded: list, t_max: float = 10.0,
                       robot_file: str | Robot | None = None) -> list[float]:
    """Per gait of ``loaded`` (:func:`load_params`'s, with balance gains), the largest
    ``|slope estimate|`` (rad) that it reads closed loop (``feedback``) on its robot's
    nominal model, over the walking criterion's episodes of ``t_max`` s (the nominal
    start and, for a robot with pushed starts, the pushed ones): the smallest dead band
    with which a slope schedule runs the flat gait unchanged in every episode the
    criterion checks, the estimate's noise floor on the ground the gait was trained
    for. It reads the nominal model only, none of the robustness suite's conditions.
    Each gait's band is computed alone, so a gait gets the same band in a training run of
    its own and beside others in an evaluation."""
    import jax
    import jax.numpy as jnp

    r, p, loop = gait(env_name, feedback, robot_file, t_max)
    env, n = p.env, p.cfg.n_steps
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    starts = [round(float(v), 6) for v in np.asarray(gait_tasks.starts(p.push))]

    def per_gait(w):
        return jnp.max(jnp.stack([jnp.max(jnp.abs(closed_loop.episode(
            env, env.sys, loop, w, n, None, trunk, vx, estimates=True)[-1]))
            for vx in starts]))

    run = jax.jit(jax.vmap(per_gait))  # each gait alone, a batch of one: its band does not
    # depend on the gaits beside it (a batch's rounding would move its chaotic episodes)
    return [float(np.asarray(run(jax.tree.map(lambda v: jnp.asarray(v)[None], x)))[0])
            for x in loaded]
