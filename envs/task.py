"""One builder for every robot's gait task: :func:`gait_task`.

A robot (:class:`jaxdmp_envs.robot.Robot`) says how its gait is made through its
``planner``, which returns a :class:`GaitPlan`: the environment, the start weights,
how weights become servo targets, the cost and metrics of an episode, the episode's
criterion and the closed-loop form of the gait. The walker and the quadruped have
their own planners (:func:`jaxdmp_envs.walker.plan`, :func:`jaxdmp_envs.quadruped.plan`);
a robot from its file has the generic one (:func:`jaxdmp_envs.legged.plan`). The builder
turns the plan into a :class:`jaxdmp.training.Task` on either physics backend, open or
closed loop, on the nominal model or under random conditions, and writes the outputs.
"""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import common, legged, native, robustness
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs.robot import GaitPlan, Robot

from jaxdmp import es
from jaxdmp.training import Task

EVAL_BATCH = 32  # populations are evaluated in vmapped chunks of this many episodes
CSV = "gait.csv"  # the episode's joint targets at the control rate




def starts(push: float) -> jax.Array:
    """(s,) m/s: the criterion's start speeds, at rest and then, for ``push`` > 0, four
    pushed ones from -push to +push."""
    if push > 0.0:
        return jnp.concatenate([jnp.zeros(1), jnp.linspace(-push, push, 4)])
    return jnp.zeros(1)


def plan_of(robot: Robot, **options) -> GaitPlan:
    """``robot``'s :class:`jaxdmp_envs.robot.GaitPlan` from its planner (default the
    generic one, :func:`jaxdmp_envs.legged.plan`)."""
    return (robot.planner or legged.plan)(robot, **options)


def gait_task(robot: Robot, *, gait: str | None = None, init: str | None = None,
              physics: str = "mjx", t_max: float = 10.0, tuned: bool | None = None,
              feedback: str = "none", randomize: bool = False, name: str | None = None
              ) -> Task:
    """The training task of ``robot``'s gait.

    Parameters
    ----------
    robot : the description (:class:`jaxdmp_envs.robot.Robot`)
    gait, init, tuned : passed to the robot's planner (None: its defaults)
    physics : "mjx" (the episodes in JAX) or "native" (C MuJoCo,
        :mod:`jaxdmp_envs.native`), with the same cost and metrics
    t_max : s, the episode's length
    feedback : "none" (the open-loop gait), "phase_reset" or "phase_coupling" (closed
        loop, on MJX: :mod:`jaxdmp_envs.feedback`)
    randomize : each generation's episodes run under one random condition of the
        robot's robustness suite (:func:`jaxdmp_envs.robustness.sample`, MJX only); the
        metrics and the criterion stay those of the nominal model, and the run reports
        the mean (the best cost is that of the easiest condition drawn)
    name : the task's name (default the planner's)
    """
    closed_loop.check_options(physics, feedback, randomize)
    options = {k: v for k, v in (("gait", gait), ("init", init), ("tuned", tuned))
               if v is not None}
    p = plan_of(robot, t_max=t_max, **options)
    env, cfg = p.env, p.cfg
    pushed = p.push > 0.0
    start_speeds = starts(p.push)

    def push(key):  # every generation draws one start velocity for the whole population
        return p.push * jax.random.uniform(key, (), minval=-1.0, maxval=1.0)

    def summary(j, m):  # one episode's cost and metrics -> the task's metrics
        out = {k: m[k] for k in p.reported}
        out["cost"] = j
        out[p.ok_name] = p.ok(m)
        return out

    def summary_of_starts(j, m):  # (starts,) costs and metrics -> the task's metrics
        out = summary(j[0], jax.tree.map(lambda a: a[0], m))
        if pushed:
            out[f"{p.ok_name}_pushed_fraction"] = jnp.mean(p.ok(m)[1:])
        return out

    def criterion(task_metrics):
        ok = task_metrics[p.ok_name] > 0
        if pushed:  # and from every pushed start, so that it is no lucky trajectory
            ok = ok & (task_metrics[f"{p.ok_name}_pushed_fraction"] >= 1.0)
        return ok

    cache_key = p.cache_key + (physics,)
    loop = None
    if feedback != "none":
        loop = p.loop(feedback)
        cache_key += (feedback, loop.foot_phase, loop.gain)
    if randomize:
        cache_key += ("randomize",)
    on = closed_loop.recorded(env, loop, p.targets, cfg.n_steps)

    def run_episode(w, root_vx=0.0):  # (EpisodeRecord, targets (n + 1, nu))
        if loop is None:
            q = p.targets(w)
            state = env.reset_to(q[0], root_vx)
            return env.record(common.run_episode(env, state, env.action_from_targets(q[1:]))), q
        return on(w, env.sys, root_vx=root_vx)

    episodes = None
    if physics == "mjx":
        if pushed:
            def evaluate(w, root_vx=0.0):
                return p.score(*run_episode(w, root_vx))

            episodes = es.Episodes(evaluate, push, start_speeds, summary_of_starts, EVAL_BATCH)
        else:
            def evaluate(w, c=None):  # one start only: c is unused
                return p.score(*run_episode(w))

            episodes = es.Episodes(evaluate, lambda key: jnp.zeros(()), start_speeds,
                                   summary_of_starts, EVAL_BATCH)
        cost, task_metrics = episodes.cost(), episodes.metrics
        if randomize:
            conditions = robustness.randomized(env, robot.suite, t_max)

            if pushed:
                def drawn(w, key):  # the cost on the model and condition drawn from the key
                    return p.score(*conditions(
                        jax.random.fold_in(key, 1),
                        lambda sys, c, trunk: on(w, sys, c, trunk, push(key))))[0]
            else:
                def drawn(w, key):
                    return p.score(*conditions(key, lambda sys, c, trunk: on(w, sys, c, trunk)))[0]

            cost = es.stochastic(drawn, batch_size=EVAL_BATCH)
            episodes = None  # the criterion's episodes are not the cost's
        episode_out = es.Evaluator(run_episode)
    else:
        sim = native.Native(env)

        def plan(w, root_vx=0.0):
            return native.plan(env, p.targets(w), root_vx)

        if pushed:
            cost = es.staged(native.staged(
                sim, lambda w, key: plan(w, push(key)),
                lambda w, key, pl, ep: p.score(env.record(ep), pl.targets)[0]), keyed=True)
            task_metrics = es.staged(native.staged(
                sim, lambda w: jax.vmap(lambda v: plan(w, v))(start_speeds),
                lambda w, pl, ep: summary_of_starts(*jax.vmap(p.score)(env.record(ep),
                                                                        pl.targets))))
        else:
            cost = es.staged(native.staged(
                sim, plan, lambda w, pl, ep: p.score(env.record(ep), pl.targets)[0]))
            task_metrics = es.staged(native.staged(
                sim, plan, lambda w, pl, ep: summary(*p.score(env.record(ep), pl.targets))))
        episode_out = es.staged(native.staged_full(
            sim, plan, lambda w, pl, ep: (env.record(ep), pl.targets)))

    def save_outputs(w, out_dir, compiler, video="mp4"):
        run = compiler.function(episode_out, "episode")
        paths = save_gait_outputs(p, robot.joints, w, out_dir, run, video=video)
        if loop is not None or randomize:  # and the gait on the evaluation's rough ground
            tm, rough = robustness.rough_run(env, robot.suite, on)
            paths += save_gait_outputs(p, robot.joints, w, out_dir, rough, prefix="rough_",
                                       mj_model=tm, video=video)
        return paths

    return Task(name=name or p.name, x0=jnp.asarray(p.x0), cost=cost, metrics=task_metrics,
                sigma=p.sigma, final="mean" if randomize else p.final,
                describe=p.describe.format(physics=physics)
                         + ("" if loop is None else f", closed loop ({feedback})")
                         + (", randomized conditions" if randomize else ""),
                save_outputs=save_outputs, criterion=criterion, episodes=episodes,
                cache_key=cache_key)


def save_gait_outputs(p: GaitPlan, joints: tuple[str, ...], weights, out_dir, run,
                      prefix: str = "", mj_model=None, video: str = "mp4") -> list[str]:
    """The joint trajectories (npz + the plan's plot), a video of the episode (``video``:
    :data:`jaxdmp_envs.common.VIDEOS`) and ``gait.csv``, its targets at the control rate
    (:func:`write_csv`), each name after ``prefix``; ``run(w) -> (EpisodeRecord,
    targets)``; the video renders ``mj_model`` (default the env's); ``joints``: the
    actuated joints' names."""
    kept = {}

    def run_and_keep(w):  # the episode, its targets kept for gait.csv
        rec, q = run(w)
        kept["targets"] = q
        return rec, q

    paths = common.save_episode_outputs(p.env, run_and_keep, weights, p.cfg.dt, out_dir,
                                        joints, p.plot, prefix, mj_model, video)
    return paths + [write_csv(Path(out_dir) / f"{prefix}{CSV}", joints, p.cfg.dt,
                              jax.device_get(kept["targets"]))]


def write_csv(path: str | Path, joints, dt: float, targets: np.ndarray) -> str:
    """``gait.csv``: a header ``t, joint...`` and one row per control instant, the time
    (s) and each joint's target (rad), float32 written exactly (9 significant
    digits)."""
    targets = np.asarray(targets, np.float32)
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["t", *joints])
        for k, row in enumerate(targets):
            out.writerow([f"{k * dt:.6g}", *(f"{v:.9g}" for v in row)])
    return str(path)


def read_csv(path: str | Path) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """(joints, t (n + 1,), targets (n + 1, nu) float32) from a ``gait.csv``."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=np.float64)
    return tuple(rows[0][1:]), data[:, 0], data[:, 1:].astype(np.float32)


def robot_task(robot: str = "", gait: str | None = None, feet: str | None = None,
               period: float | None = None, physics: str = "mjx", t_max: float = 10.0,
               tuned: bool = False, feedback: str = "none", randomize: bool = False) -> Task:
    """The task of the robot in the MJCF file ``robot`` (``jaxdmp-train --robot PATH``):
    :meth:`jaxdmp_envs.robot.Robot.from_mjcf` with ``feet`` (comma-separated geom names),
    ``gait`` and ``period``, then :func:`gait_task`."""
    if not robot:
        raise ValueError("name the robot's MJCF file: --robot PATH.xml")
    r = Robot.from_mjcf(robot, feet=feet, gait=gait, period=period)
    return gait_task(r, physics=physics, t_max=t_max, tuned=tuned, feedback=feedback,
                     randomize=randomize)


DOG_XML = common.ASSETS / "dog.xml"


def dog_task(physics: str = "mjx", t_max: float = 10.0, feedback: str = "none",
             randomize: bool = False) -> Task:
    """``--env dog``: the project's 12-joint dog (``envs/assets/dog.xml``), loaded as a
    user's file would be, trotting, with the fast solver options."""
    return gait_task(Robot.from_mjcf(DOG_XML), physics=physics, t_max=t_max, tuned=True,
                     feedback=feedback, randomize=randomize, name="dog")
