"""Train a gait on one fixed condition of the robustness suite: what the gait could do
there if it had to do nothing else (a specialist, beside the generalists that
``jaxdmp-train --randomize`` trains).

    python scripts/train_condition.py --env walker --feedback posture,placement \
        --condition "+6 deg" --init runs/walker-balance-cap/seed4 --generations 60 \
        --out runs/walker-up6
    python scripts/robustness.py --env walker --feedback posture,placement \
        --params runs/walker-up6 --out walker-up6.json

CMA-ES (:func:`jaxdmp.minimize`, lambda ``--popsize``, sigma ``--sigma``) minimizes the
robot's cost of the episode under the condition (:func:`jaxdmp_envs.robustness.named`,
labelled as ``scripts/robustness.py`` prints it, or a slope off the suite such as
"+4.5 deg", so that the suite's own slopes stay held out; with several, the mean of their
episodes' costs), plus ``--fall-penalty`` for each that falls and, with ``--speed-cap``,
what speed above the cap was credited (as ``jaxdmp-train --speed-cap`` charges it), from
the task's start or a run's parameters (``--init``). Each generation's mean is checked
against the walking criterion on every ``--condition``, and the run hands back its
champion, the last mean that met it on all of them, as ``jaxdmp-train --randomize`` does
(:meth:`jaxdmp.training.TrainResult.reported`; the final mean when none did, or with
``--report mean``). The search is the same either way. It writes
OUT/best_params.npz and OUT/result.json: which parameters it reports (``reported``,
``reported_generation``), their metrics under the (last) condition, whether they meet
the criterion on every condition (``meets_criterion_there``; ``met_by_condition``, one
per condition), which ``scripts/robustness.py --params OUT`` reads.

``--scheduled-from RUN`` trains the gait that a slope schedule runs on the slope instead
(:func:`jaxdmp_envs.feedback.slope_schedule`): each episode runs RUN's gait scheduled
with the candidate, whose slope is the steepest of the ``--condition`` slopes (uphill or
downhill, all of one sign), so that the candidate learns to take over from RUN's gait
as the slope estimate grows, not only to walk on the slope from the start. Several
``--condition`` labels average their costs ("+3 deg" "+6 deg": the halfway blend too).
``--init`` defaults to RUN. ``--dead-band DEG`` (or ``nominal``: the band
:func:`jaxdmp_envs.trained.nominal_dead_bands` gives RUN's gait) trains inside the
schedule with that dead band, as ``scripts/robustness.py --dead-band`` runs it.
``scripts/robustness.py --uphill OUT`` (or ``--downhill``) reads the result.

    python scripts/train_condition.py --env walker --feedback posture,placement,lean \
        --scheduled-from runs/walker-balance-lean-x6/seed0 --condition "+3 deg" "+6 deg" \
        --generations 60 --out runs/walker-up-sched
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import feedback as feedback_module
from jaxdmp_envs import robustness, trained
from jaxdmp_envs import task as gait_tasks
from mujoco import mjx

import jaxdmp
from jaxdmp import tasks
from jaxdmp.cli import outputs as jaxdmp_outputs
from jaxdmp.es import cma_es


def scheduled(args, env, r) -> tuple[str, object]:
    """For ``--scheduled-from``: the steepest of the ``--condition`` slopes (the label the
    run records as its ``condition``, whose slope the schedule reads) and ``x ->`` the
    slope schedule of the run's gait with ``x`` on it. ValueError for conditions that are
    not slopes of one sign, or a run without gains."""
    flat = trained.load_params(args.scheduled_from, args.env)
    if not isinstance(flat, dict):
        raise ValueError(f"--scheduled-from {args.scheduled_from}: a run without feedback "
                         f"gains (a slope schedule needs a feedback with balance terms)")
    slopes = [robustness.slope_of(label) for label in args.condition]
    if None in slopes or 0.0 in slopes or len({s > 0 for s in slopes}) != 1:
        raise ValueError(f"--scheduled-from trains on slopes of one sign; got conditions "
                         f"{args.condition}")
    k = int(np.argmax(np.abs(slopes)))
    theta = float(np.deg2rad(slopes[k]))
    band = trained.dead_bands(args.dead_band, args.env, args.feedback, [flat], args.t_max)[0]
    if not band < abs(theta):
        raise ValueError(f"a dead band of {np.rad2deg(band):.3f} degrees is not below the "
                         f"slope's {abs(slopes[k])}")
    args.dead_band_deg = float(np.rad2deg(band))
    flat = jax.tree.map(jnp.asarray, flat)

    def schedule(x):
        if theta > 0:
            return feedback_module.slope_schedule(flat, up=x, up_slope=theta, dead_band=band)
        return feedback_module.slope_schedule(flat, down=x, down_slope=theta, dead_band=band)

    return args.condition[k], schedule


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=("walker", "quadruped", "dog"))
    ap.add_argument("--feedback", default="none", help="as jaxdmp-train --feedback")
    ap.add_argument("--condition", required=True, nargs="+",
                    help='suite labels, e.g. "+6 deg" (several: their mean cost)')
    ap.add_argument("--scheduled-from", default=None, metavar="RUN",
                    help="train the gait that RUN's gait is scheduled with on the slopes")
    ap.add_argument("--dead-band", default="0", metavar="DEG|nominal",
                    help="with --scheduled-from: the schedule's dead band, degrees, or "
                         "nominal (the band the flat gait reads on the nominal model)")
    ap.add_argument("--init", default=None, help="a run's best_params.npz or its folder")
    ap.add_argument("--generations", type=int, default=60)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--fall-penalty", type=float, default=3.0)
    ap.add_argument("--speed-cap", type=float, default=None, metavar="MPS",
                    help="speed above this costs what it was credited, as jaxdmp-train "
                         "--speed-cap (default: no cap)")
    ap.add_argument("--report", default="champion", choices=("champion", "mean"),
                    help="the parameters it hands back: champion (the default: the last "
                         "mean that met the criterion on every condition, else the final "
                         "mean) or mean (the final mean)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--t-max", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    if args.speed_cap is not None and not args.speed_cap > 0:
        ap.error(f"--speed-cap must be > 0 m/s; got {args.speed_cap}")
    try:
        args.dead_band = trained.parse_dead_band(args.dead_band)
    except ValueError as exc:
        ap.error(str(exc))
    if args.dead_band != 0.0 and args.scheduled_from is None:
        ap.error("--dead-band is the slope schedule's: give --scheduled-from")
    args.dead_band_deg = None
    if args.scheduled_from is not None and args.init is None:
        args.init = args.scheduled_from
    options = {k: v for k, v in (("feedback", args.feedback), ("init", args.init))
               if v not in (None, "none")}
    x0 = tasks.make(args.env, t_max=args.t_max, **options).x0
    r, p, loop = trained.gait(args.env, args.feedback, None, args.t_max)
    env = p.env
    named = []
    for label in args.condition:
        try:
            c, terrain = robustness.named(env, r.suite, label, any_slope=True)
        except ValueError as e:
            raise SystemExit(f"train_condition.py: {e}") from None
        named.append((jax.tree.map(jnp.asarray, c),
                      env.sys if terrain is None else mjx.put_model(terrain)))
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    on = feedback_module.recorded(env, loop, p.targets, p.cfg.n_steps)
    condition = args.condition[0]
    schedule = None
    if args.scheduled_from is not None:
        try:
            condition, schedule = scheduled(args, env, r)
        except ValueError as e:
            raise SystemExit(f"train_condition.py: {e}") from None

    def scored(w):  # (mean cost with the fall penalty, each condition's metrics)
        js, ms = [], []
        x = w if schedule is None else schedule(w)
        for c, sys_ in named:
            j, m = p.score(*on(x, sys_, c, trunk))
            if args.speed_cap is not None:
                j = gait_tasks.capped(p, j, m, args.speed_cap)
            js.append(j + args.fall_penalty * m["fell"])
            ms.append(m)
        return sum(js) / len(js), ms

    def described(w):  # the last condition's metrics, and on how many it meets the criterion
        ms = scored(w)[1]
        met = sum(jnp.asarray(p.ok(m), jnp.int32) for m in ms)
        return {**ms[-1], "conditions_met": met}

    task = jaxdmp.Task(name="condition", x0=x0, cost=lambda w: scored(w)[0],
                       metrics=described, sigma=args.sigma, final="mean",
                       criterion=lambda m: m["conditions_met"] == len(named))
    t0 = time.perf_counter()
    res = jaxdmp.train(task, generations=args.generations, key=jax.random.key(args.seed),
                       opt=cma_es(x0, sigma=args.sigma, popsize=args.popsize))
    reported = res.reported(args.report)
    j, ms = jax.device_get(jax.jit(scored)(reported.params))
    m = ms[-1]
    os.makedirs(args.out, exist_ok=True)
    params = reported.params if isinstance(reported.params, dict) else {"params": reported.params}
    np.savez(os.path.join(args.out, "best_params.npz"),
             **{k: np.asarray(v) for k, v in params.items()})
    metrics = {k: float(v) for k, v in m.items() if np.ndim(v) == 0}
    met = [bool(p.ok(mi)) for mi in ms]
    result = dict(env=args.env, feedback=args.feedback, condition=condition,
                  conditions=args.condition, scheduled_from=args.scheduled_from,
                  dead_band_deg=args.dead_band_deg,
                  init=args.init, popsize=args.popsize, sigma=args.sigma,
                  generations=args.generations, fall_penalty=args.fall_penalty,
                  speed_cap=args.speed_cap,
                  seed=args.seed, rollouts=args.popsize * args.generations,
                  reported=reported.name, reported_generation=reported.generation,
                  cost=float(j), meets_criterion_there=all(met), met_by_condition=met,
                  metrics=metrics, wall_s=time.perf_counter() - t0)
    with open(os.path.join(args.out, "result.json"), "w") as f:
        json.dump(result, f, indent=1)
    print(f"{', '.join(args.condition)}: {jaxdmp_outputs.REPORTED_LABELS[reported.name]} "
          f"(generation {reported.generation}), cost {float(j):.3f}, "
          f"speed {metrics['speed_mps']:.2f} m/s, "
          f"{'fell' if metrics['fell'] else 'no fall'}, "
          f"{'meets' if result['meets_criterion_there'] else 'misses'} the criterion there; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
