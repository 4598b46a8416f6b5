"""The outside reference: Brax's PPO on the robots' Brax environments, to the same
criteria as CMA-ES with the DMP gaits.

    python scripts/ppo_reference.py --env walker --steps 2000000 --evals 16 --out ppo_walker.json
    python scripts/ppo_reference.py --env quadruped --steps 2000000 --evals 16 --out ppo_quadruped.json

Brax 0.14.2, the newest release, calls ``jax.device_put_replicated``, which jax 0.10
removed (brax issue #671; the fix is on brax's main branch, unreleased). This script
alone installs a replacement before it imports Brax's trainer: the same copies of a
pytree, one per device, stacked on a leading axis and placed with one shard per
device (what the removed function returned). Nothing in the library changes.

PPO trains on ``jaxdmp_envs.walker.Walker`` or ``jaxdmp_envs.quadruped.Quadruped``
(MJX physics, 100 Hz control, actions in [-1, 1] onto the joint ranges, reward
``v_x + 1 (alive) - 1e-3 |a|^2``, done at a fall, random standing starts), with
Brax's MuJoCo-locomotion PPO settings scaled to a 2-core CPU (``--envs`` parallel
environments). At every evaluation the deterministic policy runs 10 s episodes, and
the robot's own metrics (those of the DMP task) score them:

- walker, from the standing start at rest and from the four pushed starts of the
  DMP criterion (-0.15 .. 0.15 m/s). ``speed``: no fall and at least 0.4 m/s, from
  rest (``nominal``) and also from every pushed start (``pushed``). ``walks``: the
  DMP task's whole criterion (:func:`jaxdmp_envs.walker.walks` from every start:
  the feet take turns, step alike, no joint rests at a limit, the torso upright);
- quadruped, from the standing start at rest. ``speed``: no fall and at least
  0.18 m/s (``nominal``); ``trots``: the DMP task's criterion
  (:func:`jaxdmp_envs.quadruped.trots`, which also asks for a 0.4-0.6 Hz step
  frequency).

It prints each evaluation and writes JSON: every evaluation (with the gait measures
that the task's criterion tests), the environment steps and wall time at the first
evaluation that met each criterion, and the best speed without a fall.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import functools
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P


def _device_put_replicated(x, devices):
    """What ``jax.device_put_replicated`` returned: a leading axis of len(devices),
    one copy per device."""
    mesh = Mesh(np.asarray(devices), ("d",))
    sharding = NamedSharding(mesh, P("d"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)),
                                                 sharding), x)


if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = _device_put_replicated

from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402
from jaxdmp_envs import common, quadruped, walker  # noqa: E402
from jaxdmp_envs import task as gait_tasks  # noqa: E402

T_MAX = 10.0  # s
ROBOTS = {"walker": walker.ROBOT, "quadruped": quadruped.ROBOT}
GAIT_MEASURES = {  # what each evaluation also records, per start (the criteria's terms)
    "walker": ("alternation", "step_length_left_m", "step_length_right_m",
               "limit_fraction_max", "targets_outside_fraction", "pitch_rms_rad"),
    "quadruped": ("step_frequency_hz", "touchdown_rate_hz", "com_height_rmse_m"),
}


def evaluator(robot, p):
    """``evaluate(policy) -> (fell (s,), speed (s,), task criterion (s,), measures)`` over
    the robot's criterion starts (:func:`jaxdmp_envs.task.starts`: s = 5 for the walker,
    1 for the quadruped), scored by the DMP task's plan ``p`` (its metrics and episode
    criterion); ``measures``: :data:`GAIT_MEASURES`, each (s,)."""
    env, cfg = p.env, p.cfg
    starts = gait_tasks.starts(robot.push)

    def one(policy, vx):
        state = env.reset_to(jnp.asarray(env.stand, env.dtype), vx)

        def body(s, _):
            a, _ = policy(s.obs, jax.random.key(0))
            s2 = env.step(s, a)
            return s2, (common.snapshot(s2.pipeline_state), env.targets_from_action(a))

        _, (ep, q) = jax.lax.scan(body, state, None, length=cfg.n_steps)
        first = common.snapshot(state.pipeline_state)
        ep = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, ep)
        q = jnp.concatenate([state.pipeline_state.ctrl[None], q])
        _, m = p.score(env.record(ep), q)
        return m["fell"], m["speed_mps"], p.ok(m), {k: m[k] for k in GAIT_MEASURES[robot.name]}

    return lambda policy: jax.vmap(functools.partial(one, policy))(starts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=("walker", "quadruped"))
    ap.add_argument("--steps", type=int, default=20_000_000, help="environment steps")
    ap.add_argument("--envs", type=int, default=128, help="parallel environments")
    ap.add_argument("--evals", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON file (default ppo_ENV.json)")
    args = ap.parse_args(argv)
    robot = ROBOTS[args.env]
    p = gait_tasks.plan_of(robot, t_max=T_MAX)
    env = p.env
    evaluate = evaluator(robot, p)
    task_key = p.ok_name
    t0 = time.perf_counter()
    rows = []
    compiled = {}

    def policy_params_fn(step, make_policy, params):
        if "evaluate" not in compiled:  # one program for every evaluation
            compiled["evaluate"] = jax.jit(lambda p: evaluate(make_policy(p, deterministic=True)))
        fell, speed, task_ok, measures = jax.tree.map(np.asarray, compiled["evaluate"](params))
        ok = (~fell) & (speed >= p.speed)
        row = dict(steps=int(step), wall_s=time.perf_counter() - t0, fell=fell.tolist(),
                   speed=speed.tolist(), nominal=bool(ok[0]), pushed=bool(ok.all()),
                   **{task_key: task_ok.tolist(), f"{task_key}_all": bool(task_ok.all())},
                   **{k: v.tolist() for k, v in measures.items()})
        rows.append(row)
        pushed = (f"; pushed starts {int(ok[1:].sum())}/4 met the speed"
                  if len(ok) > 1 else "")
        print(f"{step:>10d} steps {row['wall_s']:7.1f} s: speed {speed[0]:+.2f} m/s "
              f"{'fell' if fell[0] else 'stood'}{pushed}; {task_key} from "
              f"{int(task_ok.sum())}/{len(task_ok)} starts", flush=True)

    make_networks = functools.partial(ppo_networks.make_ppo_networks,
                                      policy_hidden_layer_sizes=(64, 64, 64, 64),
                                      value_hidden_layer_sizes=(128, 128, 128, 128))
    ppo.train(environment=env, num_timesteps=args.steps, episode_length=round(T_MAX / env.dt),
              action_repeat=1, num_envs=args.envs, num_eval_envs=args.envs,
              learning_rate=3e-4, entropy_cost=1e-2, discounting=0.97,
              unroll_length=20, batch_size=args.envs, num_minibatches=8,
              num_updates_per_batch=4, normalize_observations=True, reward_scaling=1.0,
              num_evals=args.evals, seed=args.seed, network_factory=make_networks,
              policy_params_fn=policy_params_fn, run_evals=False)
    criteria = ("nominal", "pushed", f"{task_key}_all") if robot.push > 0 else \
        ("nominal", f"{task_key}_all")
    first = {k: next((r for r in rows if r[k]), None) for k in criteria}
    safe = [r["speed"][0] for r in rows if not r["fell"][0]]
    result = dict(env=args.env, steps=args.steps, envs=args.envs, seed=args.seed,
                  speed_criterion_mps=p.speed, wall_s=time.perf_counter() - t0,
                  evaluations=rows, **{f"first_{k}": r for k, r in first.items()},
                  best_speed_without_fall=max(safe) if safe else None)
    out = args.out or f"ppo_{args.env}.json"
    with open(out, "w") as f:
        json.dump(result, f, indent=1)
    for k, r in first.items():
        print(f"{k}: " + ("never met" if r is None else
                          f"met at {r['steps']} steps, {r['wall_s']:.0f} s"))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
