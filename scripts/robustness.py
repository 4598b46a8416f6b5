"""How robust a trained gait is: its survival, speed and distance over the robot's fixed,
seeded suite of pushes, slopes, rough ground, mass and friction changes.

    python scripts/robustness.py --env walker --params runs/walker/best_params.npz --out robustness.json
    python scripts/robustness.py --robot envs/assets/dog.xml --params runs/dog-seed0 --out dog.json
    python scripts/robustness.py --env walker --feedback posture,placement \
        --params runs/walker-balance/seed0 --video "+6 deg" slope.mp4
    python scripts/robustness.py --env walker --feedback posture,placement,lean \
        --params runs/walker-balance/seed{0,1,2,3,4} --gain k_lean=0 --out no-lean.json
    python scripts/robustness.py --env walker --feedback posture,placement,lean \
        --params runs/walker-balance/seed0 --uphill runs/walker-up6/seed0 \
        --downhill runs/walker-down6/seed0 --out scheduled.json

``--params`` takes one or more files: a run's ``best_params.npz`` (or its directory), or
a ``.npy`` of the weights. Every gait runs every condition of
:func:`jaxdmp_envs.robustness.suite` on MJX, open loop (the servo targets of the DMP
gait) or, with ``--feedback``, closed loop (:mod:`jaxdmp_envs.feedback`), in one vmapped
call per model: the robot's own (nominal, pushes, slopes, masses,
frictions) and its rough-ground model. It prints a table (per condition: the fraction
of the gaits that did not fall in the episode, the fraction that still walked, their
mean speed and distance), the survival and walking per group of conditions and overall,
and writes them as JSON; over every gait and condition, ``overall_survival`` and
``overall_walking``.

Survival counts an episode that does not fall, whatever the robot does: standing still,
or carried backwards down a slope, survives. Walking counts an episode that does not
fall and whose root still advances over the episode's second half (from 5 s of 10, after
every push) at ``--walking-speed`` m/s or more along the floor or slope; by default half
the speed that the robot's walking criterion asks for (the walker 0.2 m/s, the quadruped
0.09 m/s).

``--uphill RUN ...`` and ``--downhill RUN ...`` (one run per ``--params`` gait, in the
same order, each trained on one slope by ``scripts/train_condition.py``) run each gait
scheduled on the slope (:func:`jaxdmp_envs.feedback.slope_schedule`): its own parameters
on flat ground, blended with its uphill or downhill run's as the slope estimate
approaches that run's slope. With ``--meeting-specialists``, only the runs that met the
walking criterion on their own condition (``meets_criterion_there`` in their
``result.json``) are used; in the other gaits' directions the flat gait runs, and the
JSON's ``uphill`` and ``downhill`` hold ``null`` there. ``--dead-band DEG`` runs the
flat gait alone while the slope estimate is within DEG degrees of 0 (the blend starts
there; :func:`jaxdmp_envs.feedback.scheduled_params`). ``--dead-band nominal`` gives each
gait its own band, the largest slope estimate its flat gait reads in the walking
criterion's episodes on the nominal model (:func:`jaxdmp_envs.trained.nominal_dead_bands`):
a band set on the training model alone, none of the suite's conditions.

``--criterion`` also checks each gait against its robot's walking criterion on the
nominal model, as training checks it (the gait's terms from the nominal start and, where
the robot has them, the pushed starts), under ``criterion`` in the JSON: for a gait run
otherwise than as trained (scheduled, or with gains set by hand), whether it still is
the gait the criterion asks for.

``--gain NAME=VALUE`` (repeatable) runs every gait with that learned feedback gain set
to VALUE, in its units (``k_lean=0``, ``cv=0.5``; the names of
:func:`jaxdmp_envs.feedback.gains_of`, per-DoF gains as ``k_slope[0]``), the rest as
trained: an ablation, or a hand-set gain, on the same gaits.

``--start-speed V`` starts every episode with the robot moving forward at V m/s, as the
criterion's pushed starts do, instead of from rest: a diagnostic of how much of a
condition's falls come from starting there from standing.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import feedback as feedback_module
from jaxdmp_envs import robustness, trained
from jaxdmp_envs import task as gait_tasks
from jaxdmp_envs.robot import CONTACTS, Robot
from mujoco import mjx

ENVS = trained.ENVS
WALKING_FRACTION = 0.5  # of the criterion's speed: the least late speed of a walking episode


def select(names: list, batch, groups: set | None):
    """The conditions of ``groups`` (all for None): (names, batch) or None if none."""
    keep = [i for i, (g, _) in enumerate(names) if groups is None or g in groups]
    if not keep:
        return None
    return [names[i] for i in keep], jax.tree.map(lambda a: a[np.asarray(keep)], batch)


class GainError(ValueError):
    """A ``--gain`` that the gaits' feedback does not learn."""


def with_gains(weights, loop, values: dict[str, float] | None):
    """``weights`` (a gait's, or G gaits' stacked) with the learned gains named in
    ``values`` set to them (their units; stored over their scales), the rest as they
    are. :class:`GainError` for a gain that ``loop`` does not learn."""
    if not values:
        return weights
    gains = () if loop is None or loop.balance is None else loop.balance.gains
    names = [g.name for g in gains]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise GainError(f"--gain: {', '.join(unknown)} is not a gain of feedback "
                         f"{loop.feedback if loop is not None else 'none'!r}; its gains: "
                         f"{', '.join(names) or 'none'}")
    g = np.array(weights["gains"], np.float32)
    for name, value in values.items():
        k = names.index(name)
        g[..., k] = value / gains[k].scale
    return dict(weights, gains=g)


def parse_gains(items: list[str] | None) -> dict[str, float]:
    """``["cv=0.5", "k_lean=0"]`` -> ``{"cv": 0.5, "k_lean": 0.0}``; ValueError for an
    item that is not NAME=VALUE with a finite number, or a name given twice."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            v = float(value)
        except ValueError:
            v = float("nan")
        if not sep or not name.strip() or not np.isfinite(v):
            raise ValueError(f"--gain takes NAME=VALUE with a finite number; got {item!r}")
        if name.strip() in out:
            raise ValueError(f"--gain sets {name.strip()!r} twice")
        out[name.strip()] = v
    return out


def run_suite(env_name: str, weights: np.ndarray, t_max: float = 10.0,
              feedback: str = "none", groups: set | None = None,
              robot_file: str | Robot | None = None, gains: dict[str, float] | None = None,
              start_speed: float = 0.0, walking_speed: float | None = None) -> dict:
    """Every gait of ``weights`` (G, ...) over the suite (or its ``groups``), open loop
    or closed loop (``feedback``): per condition (C,) the group, the label and, per gait
    (G, C), survived, walking, speed, distance and late speed (the second half's, m/s).
    ``robot_file``: see :func:`jaxdmp_envs.trained.gait`; ``gains``: learned gains set by hand
    (:func:`with_gains`); ``start_speed``: the robot's forward speed at the start, m/s
    (0: from rest, as the suite runs); ``walking_speed``: m/s, the least late speed of a
    walking episode (None: half the robot's criterion speed), returned as
    ``walking_speed_mps``."""
    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
    if walking_speed is None:
        walking_speed = WALKING_FRACTION * p.speed
    weights = with_gains(weights, loop, gains)
    env = p.env
    flat_names, flat, rough_names, rough, terrain = robustness.suite(env, r.suite)
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    n = p.cfg.n_steps
    vx = jnp.asarray(start_speed, env.dtype)

    def batch(sys, conditions):
        def per_gait(w):
            if loop is None:
                q = p.targets(w)
                run = lambda c: robustness.episode(env, sys, q, c, trunk, vx)  # noqa: E731
            else:
                run = lambda c: feedback_module.episode(env, sys, loop, w, n, c, trunk, vx)[0]  # noqa: E731
            return robustness.evaluate(env, run, conditions, n * env.dt)

        return jax.tree.map(np.asarray, jax.jit(jax.vmap(per_gait))(
            jax.tree.map(jnp.asarray, weights)))

    names, parts = [], []
    for model, chosen in ((lambda: env.sys, select(flat_names, flat, groups)),
                          (lambda: mjx.put_model(terrain), select(rough_names, rough, groups))):
        if chosen is not None:
            names += chosen[0]
            parts.append(batch(model(), chosen[1]))
    out = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}
    out["walking"] = walks(out["survived"], out["late_speed_mps"], walking_speed)
    return dict(groups=[g for g, _ in names], labels=[label for _, label in names],
                walking_speed_mps=float(walking_speed), **out)


def walks(survived: np.ndarray, late_speed: np.ndarray, walking_speed: float) -> np.ndarray:
    """Walking episodes: those that ``survived`` and whose late speed (m/s, the
    episode's second half) is at least ``walking_speed``. Same shape as ``survived``."""
    return np.asarray(survived, bool) & (np.asarray(late_speed) >= walking_speed)


def criterion(env_name: str, weights, t_max: float = 10.0, feedback: str = "none",
              robot_file: str | Robot | None = None, gains: dict[str, float] | None = None) -> dict:
    """Each gait of ``weights`` (G, ...) against the robot's walking criterion on its
    nominal model (``plan.ok`` of the nominal start's metrics and, for a robot with
    pushed starts, of the four from ``-push`` to ``+push`` m/s): per gait, ``met`` and
    ``starts_ok`` (G, n_starts) with the start speeds."""
    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
    weights = with_gains(weights, loop, gains)
    env, n = p.env, p.cfg.n_steps
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    # the criterion's start speeds, m/s (float32 in the task: to the 6th digit as given)
    starts = [round(float(v), 6) for v in np.asarray(gait_tasks.starts(p.push))]
    run = feedback_module.recorded(env, loop, p.targets, n)

    def per_gait(w):
        oks = []
        for vx in starts:
            rec, q = run(w, env.sys, None, trunk, vx)
            oks.append(p.ok(p.score(rec, q)[1]))
        return jnp.stack(oks)

    ok = np.asarray(jax.jit(jax.vmap(per_gait))(jax.tree.map(jnp.asarray, weights)))
    return dict(met=ok.all(axis=1).tolist(), starts_ok=ok.tolist(), start_speeds_mps=starts)


def render_condition(env_name: str, weights, condition: str, out: str, t_max: float = 10.0,
                     feedback: str = "none", robot_file: str | Robot | None = None,
                     gains: dict[str, float] | None = None, start_speed: float = 0.0) -> dict:
    """A video (MP4 or GIF by ``out``'s suffix) of one gait's episode under the suite's
    condition whose label is ``condition`` (as the table prints it, "+6 deg", "2 cm,
    ground 0"). On a slope, the frames are turned by the slope's angle, so that gravity
    points down and the ground rises or falls as the robot sees it. Returns what it
    ran: the condition, whether the gait fell, and when. ``start_speed``: as
    :func:`run_suite`."""
    from jaxdmp_envs import common
    from PIL import Image

    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
    weights = with_gains(weights, loop, gains)
    env = p.env
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    try:
        c, terrain = robustness.named(env, r.suite, condition)
    except ValueError as e:
        raise SystemExit(f"robustness.py: {e}") from None
    is_rough = terrain is not None
    c = jax.tree.map(jnp.asarray, c)
    sys_ = mjx.put_model(terrain) if is_rough else env.sys
    n = p.cfg.n_steps
    vx = jnp.asarray(start_speed, env.dtype)

    def run(w):
        if loop is None:
            return robustness.episode(env, sys_, p.targets(w), c, trunk, vx)
        return feedback_module.episode(env, sys_, loop, w, n, c, trunk, vx)[0]

    rec = env.record(jax.jit(run)(jax.tree.map(jnp.asarray, weights)))
    qpos, fallen = np.asarray(rec.qpos), np.asarray(rec.fallen) > 0
    model = robustness.shown(terrain) if is_rough else env.mj_model
    frames = common.render_frames(model, qpos[::max(1, round(1.0 / (20 * env.dt)))])
    g = np.asarray(c.gravity, np.float64)
    tilt = float(np.degrees(np.arctan2(-g[0], -g[2])))  # the slope, uphill in +x
    if abs(tilt) > 1e-6:
        frames = [np.asarray(Image.fromarray(f).rotate(tilt, resample=Image.BICUBIC,
                                                       fillcolor=(0, 0, 0)))
                  for f in frames]
    import imageio.v2 as imageio

    if out.endswith(".gif"):
        imageio.mimsave(out, frames, duration=50.0, loop=0)
    else:
        imageio.mimsave(out, frames, fps=20, codec="libx264", macro_block_size=2)
    fell_at = float(np.argmax(fallen) * env.dt) if fallen.any() else None
    return dict(condition=condition, video=out, fell_at_s=fell_at,
                distance_m=float(qpos[-1, 0] - qpos[0, 0]))


def summarize(r: dict) -> dict:
    """Per condition, per group of conditions and overall: the survival and the walking
    (fractions of the gaits' episodes), and each condition's mean speed and distance."""
    survived, walking = r["survived"], r["walking"]
    rows = [dict(group=g, condition=c, survival=float(np.mean(survived[:, i])),
                 walking=float(np.mean(walking[:, i])),
                 speed_mps=float(np.mean(r["speed_mps"][:, i])),
                 distance_m=float(np.mean(r["distance_m"][:, i])))
            for i, (g, c) in enumerate(zip(r["groups"], r["labels"], strict=True))]
    groups = list(dict.fromkeys(r["groups"]))

    def by_group(key):
        return {g: float(np.mean([row[key] for row in rows if row["group"] == g]))
                for g in groups}

    return dict(conditions=rows, survival_by_group=by_group("survival"),
                overall_survival=float(np.mean(survived)),
                per_gait_survival=np.mean(survived, axis=1).tolist(),
                walking_speed_mps=r["walking_speed_mps"], walking_by_group=by_group("walking"),
                overall_walking=float(np.mean(walking)),
                per_gait_walking=np.mean(walking, axis=1).tolist())


def table(s: dict, n_gaits: int) -> str:
    lines = [f"| group | condition | survival ({n_gaits} gaits) | walking | speed (m/s) | "
             "distance (m) |",
             "|---|---|---|---|---|---|"]
    for row in s["conditions"]:
        lines.append(f"| {row['group']} | {row['condition']} | {row['survival']:.2f} | "
                     f"{row['walking']:.2f} | {row['speed_mps']:.2f} | "
                     f"{row['distance_m']:.2f} |")
    lines.append("")
    lines.append(f"| group | survival | walking (at least {s['walking_speed_mps']:.2f} m/s "
                 "in the second half) |")
    lines.append("|---|---|---|")
    for g, v in s["survival_by_group"].items():
        lines.append(f"| {g} | {v:.2f} | {s['walking_by_group'][g]:.2f} |")
    lines.append(f"| overall | {s['overall_survival']:.3f} | {s['overall_walking']:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=ENVS)
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file (as jaxdmp-train --robot)")
    ap.add_argument("--contacts", default=None, choices=CONTACTS,
                    help="with --robot: what collides (as jaxdmp-train --contacts; default: "
                         "what the --params runs were trained with)")
    ap.add_argument("--params", nargs="+", required=True,
                    help="best_params.npz files, run directories or .npy weights")
    ap.add_argument("--out", default="robustness.json")
    ap.add_argument("--t-max", type=float, default=10.0, help="episode length, s")
    ap.add_argument("--groups", default=None,
                    help="comma-separated groups to run (nominal, push, slope, mass, "
                         "friction, rough; default all)")
    ap.add_argument("--feedback", default="none", metavar="TERM[,TERM...]",
                    help="run the gaits closed loop (as trained with jaxdmp-train --feedback)")
    ap.add_argument("--video", nargs=2, default=None, metavar=("CONDITION", "OUT.mp4"),
                    help="instead of the table, render the first gait's episode under the "
                         "condition with this label (\"+6 deg\", \"2 cm, ground 0\")")
    ap.add_argument("--uphill", nargs="+", default=None, metavar="RUN",
                    help="schedule each gait on the slope with this uphill run "
                         "(scripts/train_condition.py), one per --params gait")
    ap.add_argument("--downhill", nargs="+", default=None, metavar="RUN",
                    help="the same, downhill")
    ap.add_argument("--meeting-specialists", action="store_true",
                    help="schedule a direction only with an --uphill or --downhill run that "
                         "met the walking criterion on its own condition; the flat gait "
                         "runs in the others")
    ap.add_argument("--dead-band", default="0", metavar="DEG|nominal",
                    help="with --uphill or --downhill: the flat gait runs alone while the "
                         "slope estimate is within this many degrees of 0 (default 0); "
                         "nominal: per gait, the largest estimate its flat gait reads in the "
                         "criterion's episodes on the nominal model")
    ap.add_argument("--criterion", action="store_true",
                    help="also check each gait against the walking criterion on the nominal "
                         "model (JSON key criterion)")
    ap.add_argument("--start-speed", type=float, default=0.0, metavar="MPS",
                    help="start every episode with the robot moving forward at this speed, "
                         "m/s, instead of from rest (a diagnostic: the suite starts at 0)")
    ap.add_argument("--walking-speed", type=float, default=None, metavar="MPS",
                    help="the least forward speed over an episode's second half, m/s, of a "
                         "walking episode (default: half the robot's criterion speed)")
    ap.add_argument("--gain", action="append", default=None, metavar="NAME=VALUE",
                    help="run the gaits with this learned feedback gain set to VALUE (its "
                         "units), the rest as trained; repeatable")
    args = ap.parse_args(argv)
    try:
        args.feedback = feedback_module.canonical(args.feedback)
        set_gains = parse_gains(args.gain)
    except ValueError as exc:
        ap.error(str(exc))
    if not np.isfinite(args.start_speed):
        ap.error(f"--start-speed must be a finite speed in m/s; got {args.start_speed}")
    if args.walking_speed is not None and not np.isfinite(args.walking_speed):
        ap.error(f"--walking-speed must be a finite speed in m/s; got {args.walking_speed}")
    env_name = "robot" if args.robot else args.env
    if args.contacts is not None and not args.robot:
        ap.error("--contacts is a robot file's choice: give --robot")
    try:
        loaded = [trained.load_params(p, env_name) for p in args.params]
        # the robot as the runs learned on it: their gait, feet, period and contacts
        robot = trained.robot_of_runs(args.robot, args.params, args.contacts) \
            if args.robot else None
    except ValueError as e:
        raise SystemExit(f"robustness.py: {e}") from None
    if feedback_module.gains_of(args.feedback) != () and not all(isinstance(x, dict)
                                                                  for x in loaded):
        ap.error(f"feedback {args.feedback} learns gains: give runs trained with it")
    try:
        args.dead_band = trained.parse_dead_band(args.dead_band)
    except ValueError as exc:
        ap.error(str(exc))
    if args.dead_band != 0.0 and args.uphill is None and args.downhill is None:
        ap.error("--dead-band is the slope schedule's: give --uphill or --downhill runs")
    if args.meeting_specialists and args.uphill is None and args.downhill is None:
        ap.error("--meeting-specialists selects among --uphill and --downhill runs: give some")
    try:
        if args.meeting_specialists:  # a specialist that missed its own condition: dropped
            args.uphill = trained.meeting(args.uphill)
            args.downhill = trained.meeting(args.downhill)
            print(f"scheduled with the specialists that met the criterion there: uphill "
                  f"{args.uphill}, downhill {args.downhill}")
        band = trained.dead_bands(args.dead_band, env_name, args.feedback, loaded,
                                  args.t_max, robot)
        if args.dead_band == "nominal":  # per gait, from the nominal model alone
            args.dead_band = [float(np.rad2deg(b)) for b in band]
            print("dead bands from the nominal model, degrees: "
                  + ", ".join(f"{b:.3f}" for b in args.dead_band))
        loaded = trained.schedules(loaded, args.uphill, args.downhill, env_name, band)
    except ValueError as e:
        ap.error(str(e))
    weights = jax.tree.map(lambda *a: np.stack(a), *loaded)
    if args.video is not None:
        try:
            shown = render_condition(env_name, jax.tree.map(lambda a: a[0], weights),
                                     args.video[0], args.video[1], args.t_max, args.feedback,
                                     robot, set_gains, args.start_speed)
        except GainError as exc:
            ap.error(str(exc))
        print(json.dumps(shown))
        return 0
    t0 = time.perf_counter()
    groups = None if args.groups is None else set(args.groups.split(","))
    known = {"nominal", "push", "slope", "mass", "friction", "rough"}
    if groups is not None and not groups <= known:
        ap.error(f"unknown groups {sorted(groups - known)}; known: {', '.join(sorted(known))}")
    try:
        r = run_suite(env_name, weights, args.t_max, args.feedback, groups, robot,
                      set_gains, args.start_speed, args.walking_speed)
    except GainError as exc:
        ap.error(str(exc))
    s = summarize(r)
    print(table(s, len(loaded)))
    checked = None
    if args.criterion:
        checked = criterion(env_name, weights, args.t_max, args.feedback, robot, set_gains)
        print(f"walking criterion on the nominal model: met by {sum(checked['met'])} of "
              f"{len(loaded)} gaits ({checked['met']})")
    result = dict(env=env_name, robot=args.robot, feedback=args.feedback, params=args.params,
                  uphill=args.uphill, downhill=args.downhill,
                  dead_band_deg=args.dead_band, criterion=checked,
                  t_max=args.t_max, gains_set=set_gains, start_speed_mps=args.start_speed,
                  wall_s=time.perf_counter() - t0, **s,
                  **({} if robot is None else dict(gait=robot.gait, contacts=robot.contacts)),
                  per_gait=dict(survived=r["survived"].tolist(),
                                walking=r["walking"].tolist(),
                                speed_mps=r["speed_mps"].tolist(),
                                distance_m=r["distance_m"].tolist(),
                                late_speed_mps=r["late_speed_mps"].tolist()))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
