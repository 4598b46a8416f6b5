"""How robust a trained gait is: its survival, speed and distance over the robot's fixed,
seeded suite of pushes, slopes, rough ground, mass and friction changes.

    python scripts/robustness.py --env walker --params runs/walker/best_params.npz --out robustness.json
    python scripts/robustness.py --robot envs/assets/dog.xml --params runs/dog-seed0 --out dog.json
    python scripts/robustness.py --env walker --feedback posture,placement \
        --params runs/walker-balance/seed0 --video "+6 deg" slope.mp4

``--params`` takes one or more files: a run's ``best_params.npz`` (or its directory), or
a ``.npy`` of the weights. Every gait runs every condition of
:func:`jaxdmp_envs.robustness.suite` on MJX, open loop (the servo targets of the DMP
gait) or, with ``--feedback``, closed loop (:mod:`jaxdmp_envs.feedback`), in one vmapped
call per model: the robot's own (nominal, pushes, slopes, masses,
frictions) and its rough-ground model. It prints a table (per condition: the fraction
of the gaits that did not fall in the episode, their mean speed and distance), the
survival per group of conditions and overall, and writes them as JSON; the overall
survival, over every gait and condition, is under ``overall_survival``.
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
from mujoco import mjx

ENVS = trained.ENVS


def select(names: list, batch, groups: set | None):
    """The conditions of ``groups`` (all for None): (names, batch) or None if none."""
    keep = [i for i, (g, _) in enumerate(names) if groups is None or g in groups]
    if not keep:
        return None
    return [names[i] for i in keep], jax.tree.map(lambda a: a[np.asarray(keep)], batch)


def run_suite(env_name: str, weights: np.ndarray, t_max: float = 10.0,
              feedback: str = "none", groups: set | None = None,
              robot_file: str | None = None) -> dict:
    """Every gait of ``weights`` (G, ...) over the suite (or its ``groups``), open loop
    or closed loop (``feedback``): per condition (C,) the group, the label and, per gait
    (G, C), survived, speed and distance. ``robot_file``: see :func:`robot`."""
    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
    env = p.env
    flat_names, flat, rough_names, rough, terrain = robustness.suite(env, r.suite)
    trunk = robustness.body_id(env.mj_model, r.suite.trunk)
    n = p.cfg.n_steps

    def batch(sys, conditions):
        def per_gait(w):
            if loop is None:
                q = p.targets(w)
                run = lambda c: robustness.episode(env, sys, q, c, trunk)  # noqa: E731
            else:
                run = lambda c: feedback_module.episode(env, sys, loop, w, n, c, trunk)[0]  # noqa: E731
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
    return dict(groups=[g for g, _ in names], labels=[label for _, label in names], **out)


def render_condition(env_name: str, weights, condition: str, out: str, t_max: float = 10.0,
                     feedback: str = "none", robot_file: str | None = None) -> dict:
    """A video (MP4 or GIF by ``out``'s suffix) of one gait's episode under the suite's
    condition whose label is ``condition`` (as the table prints it, "+6 deg", "2 cm,
    ground 0"). On a slope, the frames are turned by the slope's angle, so that gravity
    points down and the ground rises or falls as the robot sees it. Returns what it
    ran: the condition, whether the gait fell, and when."""
    from jaxdmp_envs import common
    from PIL import Image

    r, p, loop = trained.gait(env_name, feedback, robot_file, t_max)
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

    def run(w):
        if loop is None:
            return robustness.episode(env, sys_, p.targets(w), c, trunk)
        return feedback_module.episode(env, sys_, loop, w, n, c, trunk)[0]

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
    survived = r["survived"]
    rows = [dict(group=g, condition=c, survival=float(np.mean(survived[:, i])),
                 speed_mps=float(np.mean(r["speed_mps"][:, i])),
                 distance_m=float(np.mean(r["distance_m"][:, i])))
            for i, (g, c) in enumerate(zip(r["groups"], r["labels"], strict=True))]
    groups = list(dict.fromkeys(r["groups"]))
    by_group = {g: float(np.mean([row["survival"] for row in rows if row["group"] == g]))
                for g in groups}
    return dict(conditions=rows, survival_by_group=by_group,
                overall_survival=float(np.mean(survived)),
                per_gait_survival=np.mean(survived, axis=1).tolist())


def table(s: dict, n_gaits: int) -> str:
    lines = [f"| group | condition | survival ({n_gaits} gaits) | speed (m/s) | distance (m) |",
             "|---|---|---|---|---|"]
    for row in s["conditions"]:
        lines.append(f"| {row['group']} | {row['condition']} | {row['survival']:.2f} | "
                     f"{row['speed_mps']:.2f} | {row['distance_m']:.2f} |")
    lines.append("")
    lines.append("| group | survival |")
    lines.append("|---|---|")
    for g, v in s["survival_by_group"].items():
        lines.append(f"| {g} | {v:.2f} |")
    lines.append(f"| overall | {s['overall_survival']:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=ENVS)
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file (as jaxdmp-train --robot)")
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
    args = ap.parse_args(argv)
    try:
        args.feedback = feedback_module.canonical(args.feedback)
    except ValueError as exc:
        ap.error(str(exc))
    env_name = "robot" if args.robot else args.env
    try:
        loaded = [trained.load_params(p, env_name) for p in args.params]
    except ValueError as e:
        raise SystemExit(f"robustness.py: {e}") from None
    if feedback_module.gains_of(args.feedback) != () and not all(isinstance(x, dict)
                                                                  for x in loaded):
        ap.error(f"feedback {args.feedback} learns gains: give runs trained with it")
    weights = jax.tree.map(lambda *a: np.stack(a), *loaded)
    if args.video is not None:
        shown = render_condition(env_name, jax.tree.map(lambda a: a[0], weights), args.video[0],
                                 args.video[1], args.t_max, args.feedback, args.robot)
        print(json.dumps(shown))
        return 0
    t0 = time.perf_counter()
    groups = None if args.groups is None else set(args.groups.split(","))
    known = {"nominal", "push", "slope", "mass", "friction", "rough"}
    if groups is not None and not groups <= known:
        ap.error(f"unknown groups {sorted(groups - known)}; known: {', '.join(sorted(known))}")
    r = run_suite(env_name, weights, args.t_max, args.feedback, groups, args.robot)
    s = summarize(r)
    print(table(s, len(loaded)))
    result = dict(env=env_name, robot=args.robot, feedback=args.feedback, params=args.params,
                  t_max=args.t_max,
                  wall_s=time.perf_counter() - t0, **s,
                  per_gait=dict(survived=r["survived"].tolist(),
                                speed_mps=r["speed_mps"].tolist(),
                                distance_m=r["distance_m"].tolist()))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
