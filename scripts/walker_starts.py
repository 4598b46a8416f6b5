"""Which hand-tuned starts of the walker's symmetric gait already walk: a grid of hip
centres, knee phases and swing sizes, each run from rest and from the four pushed starts.

    python scripts/walker_starts.py --out walker_starts.json

Each start is :func:`jaxdmp_envs.walker.hand_tuned_weights` of the symmetric gait with
hips centred at ``goal`` rad (the report's g is 0.45), a hip swing of ``hip`` rad, and
knees bending by up to ``2 knee`` rad as ``max(sin(phi + lead), 0)``. Its episodes are
the training criterion's: 10 s from rest and from the pushed starts (-0.15 .. 0.15
m/s), on the native backend (C MuJoCo). It prints one row per start (speed from rest,
fall, time stood, cost, whether it walks from rest and the share of pushed starts it
walks from) and writes them as JSON.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import dataclasses
import itertools
import json
import math
import sys

import jax.numpy as jnp
from jaxdmp_envs import walker

from jaxdmp import tasks

GOALS = (0.45, 0.2)  # rad, the hips' centre
LEADS = (0.0, math.pi / 2, -math.pi / 2)  # rad, the knee flexion's phase lead
HIPS = (0.1, 0.2, 0.25, 0.3)  # rad, hip swing
KNEES = (0.1, 0.15, 0.2, 0.3)  # rad, half the largest knee flexion


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--physics", default="native", choices=("native", "mjx"))
    ap.add_argument("--out", default="walker_starts.json")
    args = ap.parse_args(argv)
    rows = []
    for goal in GOALS:
        gait = dataclasses.replace(walker.SYMMETRIC, goal=(goal, goal) + walker.SYMMETRIC.goal[2:])
        saved = walker.GAITS[gait.name], walker.DEFAULT_GAIT
        walker.GAITS[gait.name] = walker.DEFAULT_GAIT = gait  # the task of this gait
        try:
            task = tasks.make("walker", physics=args.physics)
        finally:
            walker.GAITS[gait.name], walker.DEFAULT_GAIT = saved
        for lead, hip, knee in itertools.product(LEADS, HIPS, KNEES):
            g = dataclasses.replace(gait, knee_lead=lead)
            w = jnp.asarray(walker.hand_tuned_weights(g, hip=hip, knee=knee))
            m = {k: float(v) for k, v in task.metrics(w).items()}
            row = dict(goal=goal, lead=lead, hip=hip, knee=knee, speed_mps=m["speed_mps"],
                       fell=bool(m["fell"]), stable_time_s=m["stable_time_s"], cost=m["cost"],
                       walks=bool(m["walks"]), walks_pushed_fraction=m["walks_pushed_fraction"])
            rows.append(row)
            print(f"goal {goal:.2f} lead {lead:+.2f} hip {hip:.2f} knee {knee:.2f}: speed "
                  f"{row['speed_mps']:+.2f} m/s, {'fell' if row['fell'] else 'stood'} at "
                  f"{row['stable_time_s']:.1f} s, cost {row['cost']:+.2f}, walks "
                  f"{int(row['walks'])}, pushed {row['walks_pushed_fraction']:.2f}", flush=True)
    for goal in GOALS:
        mine = [r for r in rows if r["goal"] == goal]
        print(f"goal {goal}: {sum(not r['fell'] for r in mine)} of {len(mine)} starts stand "
              f"10 s, {sum(r['walks'] for r in mine)} walk from rest; longest stand "
              f"{max(r['stable_time_s'] for r in mine):.1f} s")
    with open(args.out, "w") as f:
        json.dump(dict(physics=args.physics, rows=rows), f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
