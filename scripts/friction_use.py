"""How much friction a trained gait uses: the ground reaction force's tangential share in
single support, on one condition of the robustness suite (default the nominal model).

    python scripts/friction_use.py --env walker --feedback posture,placement,lean \
        --params runs/walker-balance-lean-x6/seed{0,1,2,3,4} --out friction_use.json

The *required coefficient of friction* of an instant (biomechanics' RCOF) is
``|F_t| / F_n``: the ground's force on the robot, tangential over normal, in single
support, from the constraint force on the robot's root translations
(:mod:`jaxdmp_envs.friction`). A foot that needs more than the ground's friction
coefficient ``mu`` slides. The episode runs as ``scripts/robustness.py`` runs it (open
or closed loop, the same ``--uphill``/``--downhill`` schedules), and each gait's instants
count until it falls.

Per gait it prints and writes the 50th, 95th and 99th percentiles and the maximum of the
ratio, the share of single-support instants above each friction coefficient of the
suite (``above``), and whether the gait fell.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import feedback as feedback_module
from jaxdmp_envs import friction, robustness, trained
from jaxdmp_envs.robot import Robot
from mujoco import mjx

QUANTILES = (50, 95, 99)


def friction_use(env_name: str, weights, condition: str = "nominal", t_max: float = 10.0,
                 feedback: str = "none", robot_file: str | Robot | None = None,
                 start_speed: float = 0.0) -> dict:
    """Each gait of ``weights`` (G, ...) on the suite's ``condition``: per gait the
    required friction's percentiles (:data:`QUANTILES`) and maximum over its single-support
    instants before a fall, the share of them above each of the suite's friction
    coefficients, their count, and whether it fell."""
    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
    env, n = p.env, p.cfg.n_steps
    c, terrain = robustness.named(env, r.suite, condition)
    c = jax.tree.map(jnp.asarray, c)
    sys_ = env.sys if terrain is None else mjx.put_model(terrain)
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    weight = friction.weight_n(env.mj_model)
    vx = jnp.asarray(start_speed, env.dtype)
    record = friction.recorder(env)

    def per_gait(w):
        if loop is None:
            ep, got = robustness.episode(env, sys_, p.targets(w), c, trunk, vx, record=record)
        else:
            ep, _, _, _, got = feedback_module.episode(env, sys_, loop, w, n, c, trunk, vx,
                                                       record=record)
        fallen = env.record(ep).fallen
        return friction.required(*got, fallen, weight) + (fallen,)

    ratio, single, fallen = map(np.asarray, jax.jit(jax.vmap(per_gait))(
        jax.tree.map(jnp.asarray, weights)))
    out = []
    for g in range(ratio.shape[0]):
        counted = ratio[g][single[g]]
        row = dict(instants=int(counted.size), fell=bool(np.any(fallen[g] > 0)))
        if counted.size:
            row.update({f"p{q}": float(np.percentile(counted, q)) for q in QUANTILES})
            row.update(max=float(counted.max()), above={
                f"{mu:g}": float(np.mean(counted > mu)) for mu in r.suite.frictions if mu < 1})
        out.append(row)
    return dict(condition=condition, single_support_min_normal_n=friction.MIN_NORMAL * weight,
                gaits=out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=trained.ENVS)
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file (as jaxdmp-train --robot)")
    ap.add_argument("--params", nargs="+", required=True,
                    help="best_params.npz files, run directories or .npy weights")
    ap.add_argument("--feedback", default="none", metavar="TERM[,TERM...]",
                    help="run the gaits closed loop (as trained with jaxdmp-train --feedback)")
    ap.add_argument("--uphill", nargs="+", default=None, metavar="RUN",
                    help="as scripts/robustness.py --uphill")
    ap.add_argument("--downhill", nargs="+", default=None, metavar="RUN",
                    help="as scripts/robustness.py --downhill")
    ap.add_argument("--condition", default="nominal",
                    help='the suite condition to run on, by its label ("mu 0.5")')
    ap.add_argument("--start-speed", type=float, default=0.0, metavar="MPS",
                    help="as scripts/robustness.py --start-speed")
    ap.add_argument("--t-max", type=float, default=10.0, help="episode length, s")
    ap.add_argument("--out", default="friction_use.json")
    args = ap.parse_args(argv)
    if not np.isfinite(args.start_speed):
        ap.error(f"--start-speed must be a finite speed in m/s; got {args.start_speed}")
    try:
        args.feedback = feedback_module.canonical(args.feedback)
    except ValueError as exc:
        ap.error(str(exc))
    env_name = "robot" if args.robot else args.env
    try:
        loaded = [trained.load_params(p, env_name) for p in args.params]
        loaded = trained.schedules(loaded, args.uphill, args.downhill, env_name)
        # the robot as the runs learned on it (scripts/robustness.py reads it so too)
        robot = trained.robot_of_runs(args.robot, args.params) if args.robot else None
    except ValueError as e:
        ap.error(str(e))
    weights = jax.tree.map(lambda *a: np.stack(a), *loaded)
    try:
        res = friction_use(env_name, weights, args.condition, args.t_max, args.feedback,
                           robot, args.start_speed)
    except ValueError as e:
        ap.error(str(e))
    print(f"required friction |F_t| / F_n in single support, {args.condition}:")
    print("| gait | instants | p50 | p95 | p99 | max | share above " +
          ", ".join(res["gaits"][0].get("above", {})) + " | fell |")
    print("|---|---|---|---|---|---|---|---|")
    for name, row in zip(args.params, res["gaits"], strict=True):
        if not row["instants"]:
            print(f"| {name} | 0 | | | | | | {row['fell']} |")
            continue
        print(f"| {name} | {row['instants']} | {row['p50']:.2f} | {row['p95']:.2f} | "
              f"{row['p99']:.2f} | {row['max']:.2f} | "
              + ", ".join(f"{v:.3f}" for v in row["above"].values()) + f" | {row['fell']} |")
    result = dict(env=env_name, robot=args.robot, feedback=args.feedback, params=args.params,
                  uphill=args.uphill, downhill=args.downhill, t_max=args.t_max,
                  start_speed_mps=args.start_speed, **res)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
