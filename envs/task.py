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
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import common, friction, legged, native, robustness
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs.robot import GaitPlan, Robot

from jaxdmp import es
from jaxdmp.training import Task

EVAL_BATCH = 32  # populations are evaluated in vmapped chunks of this many episodes
FRICTION_COST = 1.0  # what single support needing more than friction_cap costs, per share
CSV = "gait.csv"  # the episode's joint targets at the control rate
GAINS_JSON = "feedback_gains.json"  # a closed loop's learned gains, in their units


def is_params_file(init: str) -> bool:
    """``--init`` names parameters to start from: an ``.npz``/``.npy`` or a run folder."""
    return init.endswith((".npz", ".npy")) or Path(init).is_dir()


def load_init(path: str, template, feedback: str):
    """The start parameters in ``path`` (a run's ``best_params.npz`` or its folder, or an
    ``.npy`` of weights), shaped as ``template`` (the task's ``x0``): weights alone start a
    loop with balance terms at its initial gains. ValueError for a file that is not
    there or whose weights or gains have the wrong shape."""
    p = Path(path)
    if p.is_dir():
        p = p / "best_params.npz"
    if not p.is_file():
        raise ValueError(f"--init {path}: no such parameter file")
    if p.suffix == ".npy":
        saved = {"params": np.load(p)}
    else:
        with np.load(p) as z:
            saved = dict(z)
    weights = saved.get("weights", saved.get("params"))
    t_weights = template["weights"] if isinstance(template, dict) else template
    if weights is None or np.shape(weights) != tuple(t_weights.shape):
        raise ValueError(f"--init {path}: the weights must have shape {tuple(t_weights.shape)}; "
                         f"got {None if weights is None else np.shape(weights)}")
    weights = jnp.asarray(weights, t_weights.dtype)
    if not isinstance(template, dict):
        if "gains" in saved:
            raise ValueError(f"--init {path} holds feedback gains; feedback {feedback!r} "
                             f"learns none")
        return weights
    gains = saved.get("gains")
    if gains is None:
        return {"weights": weights, "gains": template["gains"]}
    names = [g.name for g in closed_loop.gains_of(feedback)]  # per-DoF gains once each
    if np.shape(gains) != tuple(template["gains"].shape):
        raise ValueError(f"--init {path}: feedback {feedback!r} learns "
                         f"{template['gains'].shape[0]} gains "
                         f"({', '.join(names)}); the file holds {np.shape(gains)}")
    return {"weights": weights, "gains": jnp.asarray(gains, template["gains"].dtype)}


def write_gains(path: Path, loop: closed_loop.Loop, x) -> str:
    """``feedback_gains.json``: each learned gain's value in its unit, and its scale."""
    _, gains = loop.split(jax.device_get(x))
    record = {g.name: {"term": g.term, "value": float(v), "unit": g.unit, "scale": g.scale}
              for g, v in zip(loop.balance.gains, np.asarray(gains), strict=True)}
    path.write_text(json.dumps(record, indent=2) + "\n")
    return str(path)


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
              feedback: str = "none", randomize: bool = False, conditions: int = 1,
              fall_penalty: float = 0.0, speed_cap: float | None = None,
              friction_cap: float | None = None,
              condition_weights: dict[str, float] | None = None,
              name: str | None = None) -> Task:
    """The training task of ``robot``'s gait.

    Parameters
    ----------
    robot : the description (:class:`jaxdmp_envs.robot.Robot`)
    gait, init, tuned : passed to the robot's planner (None: its defaults); ``init``
        may also name a parameter file to start from (:func:`load_init`)
    physics : "mjx" (the episodes in JAX) or "native" (C MuJoCo,
        :mod:`jaxdmp_envs.native`), with the same cost and metrics
    t_max : s, the episode's length
    feedback : "none" (the open-loop gait), or a comma-separated combination of
        phase_reset, phase_coupling, posture, placement and lean (closed loop, on MJX:
        :mod:`jaxdmp_envs.feedback`); the balance terms' gains are learned with the
        weights: the parameters are then ``{"weights", "gains"}``
    randomize : each generation's episodes run under one random condition of the
        robot's robustness suite (:func:`jaxdmp_envs.robustness.sample`, MJX only); the
        metrics and the criterion stay those of the nominal model, and the run reports
        the mean (the best cost is that of the easiest condition drawn)
    conditions : with ``randomize``, the conditions drawn per generation; every candidate
        runs all of them and its cost is their mean
    fall_penalty : with ``randomize``, what an episode that falls adds to its cost
    speed_cap : with ``randomize``, m/s: each m/s of an episode's mean forward speed
        above it adds twice what the robot's cost credits per m/s
        (:attr:`~jaxdmp_envs.robot.GaitPlan.speed_credit`), so that speed beyond it
        costs as much as it earned: the gait gives speed for robustness
    friction_cap : with ``randomize``, a friction coefficient: the share of an episode's
        single-support instants whose ground force needs more friction than this
        (:func:`jaxdmp_envs.friction.required`, ``|F_t| / F_n``) adds
        :data:`FRICTION_COST` times itself to the cost, so that the gait keeps its feet
        from the edge of the friction cone
    condition_weights : with ``randomize``, how often each group of conditions is drawn,
        relative, ``{group: weight}`` (the groups left out weigh 1; default: all alike;
        :func:`jaxdmp_envs.robustness.group_weights`), for example ``{"slope": 3}``
    name : the task's name (default the planner's)
    """
    closed_loop.check_options(physics, feedback, randomize)
    if conditions < 1 or conditions != int(conditions):
        raise ValueError(f"conditions must be a whole number >= 1; got {conditions}")
    if not fall_penalty >= 0.0:
        raise ValueError(f"fall_penalty must be >= 0; got {fall_penalty}")
    if speed_cap is not None and not speed_cap > 0.0:
        raise ValueError(f"speed_cap must be > 0 m/s; got {speed_cap}")
    if friction_cap is not None and not 0.0 < friction_cap < float("inf"):
        raise ValueError(f"friction_cap must be a friction coefficient > 0; got {friction_cap}")
    weights = None if condition_weights is None else robustness.group_weights(condition_weights)
    if weights is not None and len(set(weights)) == 1:
        weights = None  # every group alike: the uniform draw
    robust = (conditions != 1 or fall_penalty != 0.0 or speed_cap is not None
              or friction_cap is not None or weights is not None)
    if robust and not randomize:
        raise ValueError("--conditions, --fall-penalty, --speed-cap, --friction-cap and "
                         "--condition-weights shape the cost under random conditions: add "
                         "--randomize")
    feedback = closed_loop.canonical(feedback)
    init_file = init if init is not None and is_params_file(init) else None
    options = {k: v for k, v in (("gait", gait), ("init", None if init_file else init),
                                 ("tuned", tuned)) if v is not None}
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
    x0 = jnp.asarray(p.x0)
    if feedback != "none":
        loop = closed_loop.with_balance(p.loop(feedback), env, robot, p.x0)
        cache_key += (feedback, loop.foot_phase, loop.gain)
        if loop.balance is not None:  # the gains are learned with the weights
            cache_key += (loop.balance,)
            x0 = {"weights": x0, "gains": jnp.asarray(closed_loop.initial_gains(loop, p.speed))}
    if init_file is not None:
        x0 = load_init(init_file, x0, feedback)
    if randomize:
        cache_key += ("randomize",)
        if conditions != 1 or fall_penalty != 0.0:
            cache_key += (int(conditions), float(fall_penalty))
        if speed_cap is not None:
            cache_key += ("speed_cap", float(speed_cap))
        if friction_cap is not None:
            cache_key += ("friction_cap", float(friction_cap))
        if weights is not None:
            cache_key += ("condition_weights", weights)
    on = closed_loop.recorded(env, loop, p.targets, cfg.n_steps)

    def run_episode(w, root_vx=0.0):  # (EpisodeRecord, targets (n + 1, nu))
        if loop is None:
            q = p.targets(w)
            state = env.reset_to(q[0], root_vx)
            return env.record(common.run_episode(env, state, env.action_from_targets(q[1:]))), q
        return on(w, env.sys, root_vx=root_vx)

    episodes = None
    if physics == "mjx":
        _ = env.sys  # MJX's model now, so that one MJX cannot simulate fails in one line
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
            draw = robustness.randomized(env, robot.suite, t_max, weights)
            pushed_by = push if pushed else None
            if not robust:  # the condition drawn from the key
                drawn = condition_cost(p, 0.0, on, draw, pushed_by)
            else:
                on_cost = on if friction_cap is None else closed_loop.recorded(
                    env, loop, p.targets, cfg.n_steps, record=friction.recorder(env))
                drawn = robust_cost(p, conditions, fall_penalty, on_cost, draw, pushed_by,
                                    speed_cap, friction_cap)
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
        if loop is not None and loop.balance is not None:
            paths.append(write_gains(Path(out_dir) / GAINS_JSON, loop, w))
        if loop is not None or randomize:  # and the gait on the evaluation's rough ground
            tm, rough = robustness.rough_run(env, robot.suite, on)
            paths += save_gait_outputs(p, robot.joints, w, out_dir, rough, prefix="rough_",
                                       mj_model=tm, video=video)
        return paths

    terms = robust_terms(conditions, fall_penalty, speed_cap, weights, friction_cap)
    return Task(name=name or p.name, x0=x0, cost=cost, metrics=task_metrics,
                sigma=p.sigma, final="mean" if randomize else p.final,
                describe=p.describe.format(physics=physics)
                         + ("" if loop is None else f", closed loop ({feedback})")
                         + (", randomized conditions" if randomize else "")
                         + (f" ({terms})" if robust else ""),
                save_outputs=save_outputs, criterion=criterion, episodes=episodes,
                cache_key=cache_key)


def robust_terms(conditions: int, fall_penalty: float, speed_cap: float | None,
                 weights: tuple[float, ...] | None = None,
                 friction_cap: float | None = None) -> str:
    """The randomized cost's options in words, for the run's description."""
    terms = []
    if conditions != 1 or fall_penalty != 0.0:
        terms.append(f"{conditions} per generation, a fall costs {fall_penalty:g} more")
    if speed_cap is not None:
        terms.append(f"speed above {speed_cap:g} m/s costs")
    if friction_cap is not None:
        terms.append(f"single support needing friction above {friction_cap:g} costs")
    if weights is not None:
        terms.append("groups drawn in proportion " + " : ".join(
            f"{g} {w:g}" for g, w in zip(robustness.GROUPS, weights, strict=True)))
    return ", ".join(terms)


def frictional(rec: common.EpisodeRecord, recorded, weight: float, mu: float) -> jax.Array:
    """The share of an episode's single-support instants before a fall whose ground force
    needs more friction than ``mu`` (:func:`jaxdmp_envs.friction.required`), from its
    record ``rec`` and what :func:`jaxdmp_envs.friction.recorder` ``recorded`` (force,
    contact), with the robot's ``weight`` N."""
    force, contact = recorded
    ratio, single = friction.required(force, contact, rec.fallen, weight)
    return friction.share_above(ratio, single, mu)


def capped(p: GaitPlan, j, m: dict, speed_cap: float):
    """The cost ``j`` of an episode with metrics ``m`` when speed above ``speed_cap`` m/s
    costs what it was credited: ``j + 2 speed_credit max(0, speed - speed_cap)``."""
    return j + 2.0 * p.speed_credit * jnp.maximum(m["speed_mps"] - speed_cap, 0.0)


def condition_cost(p: GaitPlan, fall_penalty: float, on, draw, push=None,
                   speed_cap: float | None = None, friction_cap: float | None = None):
    """``cost(w, key) -> scalar``: the plan's cost of one random condition
    (``draw(key, run)``, :func:`jaxdmp_envs.robustness.randomized`; with ``push``, from a
    pushed start of ``push(key)`` m/s), plus ``fall_penalty`` if the episode falls, plus
    ``2 speed_credit max(0, speed - speed_cap)`` with ``speed_cap`` (m/s), plus
    :data:`FRICTION_COST` times the share of its single-support instants that need more
    friction than ``friction_cap`` (:func:`frictional`; ``on`` must then record the
    ground force, :func:`jaxdmp_envs.friction.recorder`)."""
    weight = friction.weight_n(p.env.mj_model)

    def cost(w, key):
        if push is None:
            run = lambda sys, c, trunk: on(w, sys, c, trunk)  # noqa: E731
            out = draw(key, run)
        else:
            run = lambda sys, c, trunk: on(w, sys, c, trunk, push(key))  # noqa: E731
            out = draw(jax.random.fold_in(key, 1), run)
        j, m = p.score(*out[:2])
        if speed_cap is not None:
            j = capped(p, j, m, speed_cap)
        if friction_cap is not None:
            j = j + FRICTION_COST * frictional(out[0], out[2], weight, friction_cap)
        if isinstance(fall_penalty, (int, float)) and fall_penalty == 0:
            return j  # the report's cost as it is
        return j + fall_penalty * m["fell"]

    return cost


def robust_cost(p: GaitPlan, n: int, fall_penalty: float, on, draw, push=None,
                speed_cap: float | None = None, friction_cap: float | None = None):
    """``cost(w, key)``: the mean of :func:`condition_cost` over ``n`` keys split from
    ``key``. The conditions run one after the other (``lax.map``), so that each one's
    rough or flat model stays a ``lax.cond`` that runs only the drawn one."""
    one = condition_cost(p, fall_penalty, on, draw, push, speed_cap, friction_cap)

    def cost(w, key):
        return jnp.mean(jax.lax.map(lambda k: one(w, k), jax.random.split(key, n)))

    return cost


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
               period: float | None = None, contacts: str = "file", physics: str = "mjx",
               t_max: float = 10.0, tuned: bool = False, feedback: str = "none",
               randomize: bool = False,
               init: str | None = None, conditions: int = 1, fall_penalty: float = 0.0,
               speed_cap: float | None = None, friction_cap: float | None = None,
               condition_weights: dict[str, float] | None = None) -> Task:
    """The task of the robot in the MJCF file ``robot`` (``jaxdmp-train --robot PATH``):
    :meth:`jaxdmp_envs.robot.Robot.from_mjcf` with ``feet`` (comma-separated geom names),
    ``gait``, ``period`` and ``contacts``, then :func:`gait_task`."""
    if not robot:
        raise ValueError("name the robot's MJCF file: --robot PATH.xml")
    r = Robot.from_mjcf(robot, feet=feet, gait=gait, period=period, contacts=contacts)
    return gait_task(r, physics=physics, t_max=t_max, tuned=tuned, feedback=feedback,
                     randomize=randomize, init=init, conditions=conditions,
                     fall_penalty=fall_penalty, speed_cap=speed_cap,
                     friction_cap=friction_cap, condition_weights=condition_weights)


DOG_XML = common.ASSETS / "dog.xml"


def dog_task(physics: str = "mjx", t_max: float = 10.0, feedback: str = "none",
             randomize: bool = False, init: str | None = None, conditions: int = 1,
             fall_penalty: float = 0.0, speed_cap: float | None = None,
             friction_cap: float | None = None,
             condition_weights: dict[str, float] | None = None) -> Task:
    """``--env dog``: the project's 12-joint dog (``envs/assets/dog.xml``), loaded as a
    user's file would be, trotting, with the fast solver options."""
    return gait_task(Robot.from_mjcf(DOG_XML), physics=physics, t_max=t_max, tuned=True,
                     feedback=feedback, randomize=randomize, init=init, conditions=conditions,
                     fall_penalty=fall_penalty, speed_cap=speed_cap,
                     friction_cap=friction_cap, condition_weights=condition_weights,
                     name="dog")
