"""What a closed-loop gait's contact sensing reads: touchdowns per foot, and how its feet's
contact distances read on the floor plane and on the rough-ground heightfield.

    python scripts/touchdowns.py --env quadruped --feedback phase_coupling \
        --conditions nominal "1 cm, ground 0" --out touchdowns.json

Runs the gait (the task's start, or ``--params``: a run's ``best_params.npz`` or its
folder) closed loop (:func:`jaxdmp_envs.feedback.episode`) under each named suite
condition and prints, per foot, until a fall (or the episode's end):

* the touchdowns the feedback saw, and how many came within half a gait cycle of the
  same foot's previous one (a foot touches down once per cycle);
* the instants at which its distance to the ground as the feedback senses it
  (:func:`jaxdmp_envs.feedback.foot_distances`: its contacts, and over a heightfield its
  height above the surface) reads a hover, ``0 < d < UP`` (the hysteresis keeps the foot
  down);
* the instants at which its contacts alone (:func:`jaxdmp_envs.feedback.contact_distances`)
  read no contact at all (a foot farther than any contact MuJoCo reports), which on their
  own would lift it off.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import feedback as feedback_module
from jaxdmp_envs import robustness, trained
from mujoco import mjx

NO_CONTACT = 0.5  # m: a distance at least this large is no contact reported for the foot


def sensed(env_name: str, feedback: str, conditions: list[str], params: str | None = None,
           t_max: float = 10.0) -> list[dict]:
    """Per condition label: the seconds until a fall (or ``t_max``) and, per foot, its
    touchdowns, those within half a cycle of the foot's previous one, and the instants
    that read a hover (``0 < d < UP``), and those at which the contacts alone read none
    (see the module's docstring)."""
    r, p, loop = trained.gait(env_name, feedback, None, t_max)
    env = p.env
    x = p.x0 if params is None else trained.load_params(params, env_name)
    x = jax.tree.map(jnp.asarray, x)
    weights = x["weights"] if isinstance(x, dict) else x
    half_cycle = math.pi * float(loop.params(weights).tau)  # s: the phase turns 2 pi per 2 pi tau
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    rows = []
    for label in conditions:
        try:
            c, terrain = robustness.named(env, r.suite, label)
        except ValueError as e:
            raise SystemExit(f"touchdowns.py: {e}") from None
        sys_ = env.sys if terrain is None else mjx.put_model(terrain)
        c = jax.tree.map(jnp.asarray, c)

        def run(w, sys_=sys_, c=c):
            ep, _, _, td = feedback_module.episode(env, sys_, loop, w, p.cfg.n_steps, c, trunk)

            m = robustness.apply(sys_, c)  # the condition's ground

            def distances(qpos):
                d = mjx.forward(m, mjx.make_data(m).replace(qpos=qpos))
                return (feedback_module.foot_distances(env, d, m),
                        feedback_module.contact_distances(env, d))

            return (env.record(ep).fallen, td) + jax.vmap(distances)(ep.qpos)

        fallen, td, dist, contacts = map(np.asarray, jax.jit(run)(x))
        fallen = fallen > 0
        n = int(np.argmax(fallen)) if fallen.any() else len(fallen)
        td, dist, contacts = td[:n], dist[:n], contacts[:n]
        gaps = [np.diff(np.flatnonzero(td[:, j])) * env.dt for j in range(td.shape[1])]
        rows.append(dict(
            condition=label, rough=terrain is not None, seconds=n * env.dt,
            fell=bool(fallen.any()), touchdowns=td.sum(0).tolist(),
            within_half_cycle=[int(np.sum(g < half_cycle)) for g in gaps],
            hover_reads=np.sum((dist > 0) & (dist < feedback_module.UP), 0).tolist(),
            no_contact_reads=np.sum(contacts >= NO_CONTACT, 0).tolist()))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="quadruped", choices=("walker", "quadruped", "dog"))
    ap.add_argument("--feedback", default="phase_coupling", help="as jaxdmp-train --feedback")
    ap.add_argument("--conditions", nargs="+", default=["nominal", "1 cm, ground 0"],
                    help='suite labels, e.g. "nominal" "1 cm, ground 0"')
    ap.add_argument("--params", default=None, help="a run's best_params.npz or its folder")
    ap.add_argument("--t-max", type=float, default=10.0)
    ap.add_argument("--out", default="touchdowns.json")
    args = ap.parse_args(argv)
    if feedback_module.canonical(args.feedback) == "none":
        ap.error("--feedback: a closed loop reads the contacts; give its terms")
    rows = sensed(args.env, args.feedback, args.conditions, args.params, args.t_max)
    print("| condition | seconds (until a fall) | touchdowns per foot | within half a cycle "
          "| hover reads | no contact reported |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['condition']} | {row['seconds']:.2f}{' (fell)' if row['fell'] else ''} "
              f"| {row['touchdowns']} | {row['within_half_cycle']} | {row['hover_reads']} "
              f"| {row['no_contact_reads']} |")
    with open(args.out, "w") as f:
        json.dump(dict(env=args.env, feedback=args.feedback, params=args.params,
                       t_max=args.t_max, rows=rows), f, indent=2)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
