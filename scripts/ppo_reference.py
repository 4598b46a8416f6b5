"""The outside reference: Brax's PPO on the walker's Brax environment, to the walker's
speed criterion, beside CMA-ES with the DMP gait.

    python scripts/ppo_reference.py --steps 20000000 --out ppo_walker.json

Brax 0.14.2, the newest release, calls ``jax.device_put_replicated``, which jax 0.10
removed (brax issue #671; the fix is on brax's main branch, unreleased). This script
alone installs a replacement before it imports Brax's trainer: the same copies of a
pytree, one per device, stacked on a leading axis and placed with one shard per
device (what the removed function returned). Nothing in the library changes.

PPO trains on ``jaxdmp_envs.walker.Walker`` (MJX physics, 100 Hz control, actions in
[-1, 1] onto the joint ranges, reward ``v_x + 1 (alive) - 1e-3 |a|^2``, done at a
fall, random standing starts), with Brax's MuJoCo-locomotion PPO settings scaled to a
2-core CPU (``--envs`` parallel environments). At every evaluation the deterministic
policy runs 10 s episodes from the standing start at rest and from the four pushed
starts of the DMP criterion (-0.15 .. 0.15 m/s); it meets the criterion when it does
not fall and moves at 0.4 m/s or more from the start at rest (``nominal``), and also
from every pushed start (``pushed``). It prints each evaluation and writes JSON: the
environment steps and wall time at the first evaluation that met each, and the best
speed without a fall.
"""

from __future__ import annotations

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
from jaxdmp_envs import walker  # noqa: E402

SPEED = 0.4  # m/s, the walker's criterion
T_MAX = 10.0  # s
STARTS = (0.0, -0.15, -0.05, 0.05, 0.15)  # m/s: at rest, then the pushed starts


def evaluator(env: walker.Walker, n_steps: int):
    """``evaluate(policy) -> (fell (5,), speed (5,))`` over :data:`STARTS`."""

    def one(policy, vx):
        state = env.reset_to(jnp.asarray(walker.STAND, env.dtype), vx)
        x0 = state.pipeline_state.qpos[0]

        def body(s, _):
            a, _ = policy(s.obs, jax.random.key(0))
            s2 = env.step(s, a)
            return s2, s2.done

        state, done = jax.lax.scan(body, state, None, length=n_steps)
        return jnp.any(done > 0), (state.pipeline_state.qpos[0] - x0) / T_MAX

    return lambda policy: jax.vmap(functools.partial(one, policy))(jnp.asarray(STARTS))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000_000, help="environment steps")
    ap.add_argument("--envs", type=int, default=128, help="parallel environments")
    ap.add_argument("--evals", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="ppo_walker.json")
    args = ap.parse_args(argv)
    env = walker.Walker()
    n_steps = round(T_MAX / env.dt)
    evaluate = evaluator(env, n_steps)
    t0 = time.perf_counter()
    rows = []
    compiled = {}

    def policy_params_fn(step, make_policy, params):
        if "evaluate" not in compiled:  # one program for every evaluation
            compiled["evaluate"] = jax.jit(lambda p: evaluate(make_policy(p, deterministic=True)))
        fell, speed = compiled["evaluate"](params)
        fell, speed = np.asarray(fell), np.asarray(speed)
        ok = (~fell) & (speed >= SPEED)
        row = dict(steps=int(step), wall_s=time.perf_counter() - t0, fell=fell.tolist(),
                   speed=speed.tolist(), nominal=bool(ok[0]), pushed=bool(ok.all()))
        rows.append(row)
        print(f"{step:>10d} steps {row['wall_s']:7.1f} s: speed {speed[0]:+.2f} m/s "
              f"{'fell' if fell[0] else 'stood'}; pushed starts {int(ok[1:].sum())}/4 met",
              flush=True)

    make_networks = functools.partial(ppo_networks.make_ppo_networks,
                                      policy_hidden_layer_sizes=(64, 64, 64, 64),
                                      value_hidden_layer_sizes=(128, 128, 128, 128))
    ppo.train(environment=env, num_timesteps=args.steps, episode_length=n_steps,
              action_repeat=1, num_envs=args.envs, num_eval_envs=args.envs,
              learning_rate=3e-4, entropy_cost=1e-2, discounting=0.97,
              unroll_length=20, batch_size=args.envs, num_minibatches=8,
              num_updates_per_batch=4, normalize_observations=True, reward_scaling=1.0,
              num_evals=args.evals, seed=args.seed, network_factory=make_networks,
              policy_params_fn=policy_params_fn, run_evals=False)
    first = {k: next((r for r in rows if r[k]), None) for k in ("nominal", "pushed")}
    safe = [r["speed"][0] for r in rows if not r["fell"][0]]
    result = dict(env="walker", steps=args.steps, envs=args.envs, seed=args.seed,
                  wall_s=time.perf_counter() - t0, evaluations=rows,
                  first_nominal=first["nominal"], first_pushed=first["pushed"],
                  best_speed_without_fall=max(safe) if safe else None)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    for k, r in first.items():
        print(f"{k}: " + ("never met" if r is None else
                          f"met at {r['steps']} steps, {r['wall_s']:.0f} s"))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
