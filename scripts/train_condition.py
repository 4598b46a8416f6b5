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
labelled as ``scripts/robustness.py`` prints it), plus ``--fall-penalty`` if it falls,
from the task's start or a run's parameters (``--init``). It writes OUT/best_params.npz
(the final mean, as a randomized run hands back) and OUT/result.json: the metrics of
that mean under the condition and whether it meets the walking criterion there, which
``scripts/robustness.py --params OUT`` reads.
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
from mujoco import mjx

import jaxdmp
from jaxdmp import tasks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=("walker", "quadruped", "dog"))
    ap.add_argument("--feedback", default="none", help="as jaxdmp-train --feedback")
    ap.add_argument("--condition", required=True, help='a suite label, e.g. "+6 deg"')
    ap.add_argument("--init", default=None, help="a run's best_params.npz or its folder")
    ap.add_argument("--generations", type=int, default=60)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--fall-penalty", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--t-max", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    options = {k: v for k, v in (("feedback", args.feedback), ("init", args.init))
               if v not in (None, "none")}
    x0 = tasks.make(args.env, t_max=args.t_max, **options).x0
    r, p, loop = trained.gait(args.env, args.feedback, None, args.t_max)
    env = p.env
    try:
        c, terrain = robustness.named(env, r.suite, args.condition)
    except ValueError as e:
        raise SystemExit(f"train_condition.py: {e}") from None
    sys_ = env.sys if terrain is None else mjx.put_model(terrain)
    c = jax.tree.map(jnp.asarray, c)
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    on = feedback_module.recorded(env, loop, p.targets, p.cfg.n_steps)

    def scored(w):  # (cost with the fall penalty, metrics) of the episode under c
        j, m = p.score(*on(w, sys_, c, trunk))
        return j + args.fall_penalty * m["fell"], m

    t0 = time.perf_counter()
    res = jaxdmp.minimize(lambda w: scored(w)[0], x0, sigma=args.sigma,
                          generations=args.generations, key=jax.random.key(args.seed),
                          popsize=args.popsize)
    j, m = jax.device_get(jax.jit(scored)(res.mean))
    os.makedirs(args.out, exist_ok=True)
    params = res.mean if isinstance(res.mean, dict) else {"params": res.mean}
    np.savez(os.path.join(args.out, "best_params.npz"),
             **{k: np.asarray(v) for k, v in params.items()})
    metrics = {k: float(v) for k, v in m.items() if np.ndim(v) == 0}
    result = dict(env=args.env, feedback=args.feedback, condition=args.condition,
                  init=args.init, popsize=args.popsize, sigma=args.sigma,
                  generations=args.generations, fall_penalty=args.fall_penalty,
                  seed=args.seed, rollouts=args.popsize * args.generations,
                  cost=float(j), meets_criterion_there=bool(p.ok(m)), metrics=metrics,
                  wall_s=time.perf_counter() - t0)
    with open(os.path.join(args.out, "result.json"), "w") as f:
        json.dump(result, f, indent=1)
    print(f"{args.condition}: cost {float(j):.3f}, speed {metrics['speed_mps']:.2f} m/s, "
          f"{'fell' if metrics['fell'] else 'no fall'}, "
          f"{'meets' if result['meets_criterion_there'] else 'misses'} the criterion there; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
