"""``jaxdmp-train``: CMA-ES training of a registered task, with checkpoints.

    jaxdmp-train --env toy --popsize 8 --generations 20 --out runs/toy

Writes to ``--out``: ``result.json``, ``history.csv`` (one row per generation),
``best_params.npz``, ``learning_curve.png``, any task-specific outputs, and
``checkpoint.npz`` every ``--checkpoint-every`` generations, at the end and on
Ctrl-C. ``--resume`` continues from the checkpoint and ends exactly where the
uninterrupted run with the same seed ends (generation g always uses the key
``fold_in(seed_key, g)``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time

import numpy as np

from jaxdmp.devices import request_cpu_devices

CHECKPOINT = "checkpoint.npz"
# history rows: best_cost, mean_cost, sigma, best_so_far, n_failed, criterion_met, wall_s
HISTORY_COLUMNS = 7


def parse_args(argv=None) -> argparse.Namespace:
    from jaxdmp import tasks

    ap = argparse.ArgumentParser(prog="jaxdmp-train", description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="toy", help=f"task name ({', '.join(tasks.names())})")
    ap.add_argument("--popsize", type=int, default=None,
                    help="population size lambda (default: pycma's 4 + floor(3 ln n))")
    ap.add_argument("--generations", type=int, default=50, help="total generations")
    ap.add_argument("--sigma", type=float, default=None,
                    help="initial step size / exploration rate (default: the task's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init", default=None,
                    help="initial parameters, task-specific (toy: imitation|random; "
                         "walker: hand|imitation)")
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"),
                    help="the robots' physics: mjx (JAX, vectorized; GPUs) or native (C "
                         "MuJoCo's rollout on a thread pool; the fastest on a CPU)")
    ap.add_argument("--out", default=None, help="output folder (default runs/ENV-seedSEED)")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    ap.add_argument("--checkpoint-every", type=int, default=5, metavar="N")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-shard", action="store_true",
                    help="evaluate each population on one device (default: split it over "
                         "every device; on the CPU, one device per core)")
    ap.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                    help="jax.distributed coordinator (process 0's address), for one run "
                         "over several processes")
    ap.add_argument("--num-processes", type=int, default=1, metavar="N")
    ap.add_argument("--process-id", type=int, default=0, metavar="I")
    args = ap.parse_args(argv)
    if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
        ap.error(f"need --num-processes >= 1 and 0 <= --process-id < it; got "
                 f"{args.num_processes}, {args.process_id}")
    if args.num_processes > 1 and not args.coordinator:
        ap.error("--num-processes > 1 needs --coordinator HOST:PORT")
    if args.env not in tasks.names():
        ap.error(f"unknown env {args.env!r}; known: {', '.join(tasks.names())}")
    if args.popsize is not None and args.popsize < 2:
        ap.error(f"--popsize must be >= 2; got {args.popsize}")
    if args.sigma is not None and not args.sigma > 0:
        ap.error(f"--sigma must be > 0; got {args.sigma}")
    if args.generations < 1:
        ap.error(f"--generations must be >= 1; got {args.generations}")
    if args.checkpoint_every < 1:
        ap.error("--checkpoint-every must be >= 1")
    args.out = args.out or os.path.join("runs", f"{args.env}-seed{args.seed}")
    if args.resume and not os.path.exists(os.path.join(args.out, CHECKPOINT)):
        ap.error(f"--resume: no checkpoint at {os.path.join(args.out, CHECKPOINT)}")
    return args


def _save_checkpoint(path, state, generation, history_rows, config, wall_s):
    import jax

    leaves = jax.tree.leaves(state)
    arrays = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays["history"] = np.asarray(history_rows, dtype=np.float64).reshape(-1, HISTORY_COLUMNS)
    tmp = path + ".tmp.npz"
    np.savez(tmp, generation=generation, wall_s=wall_s, config=json.dumps(config), **arrays)
    os.replace(tmp, path)  # atomic: an interrupted write never leaves a broken checkpoint


def _load_checkpoint(path, state_template):
    import jax
    import jax.numpy as jnp

    with np.load(path) as ck:
        treedef = jax.tree.structure(state_template)
        leaves = [jnp.asarray(ck[f"leaf_{i}"]) for i in range(treedef.num_leaves)]
        return (jax.tree.unflatten(treedef, leaves), int(ck["generation"]),
                [list(r) for r in ck["history"]], json.loads(str(ck["config"])),
                float(ck["wall_s"]))


def cpu_devices_flag(argv) -> None:
    """Ask XLA for one CPU device per core (``XLA_FLAGS``), unless ``--no-shard`` is
    given or the user set a device count. Must run before JAX starts its backends."""
    argv = sys.argv[1:] if argv is None else argv
    if "--no-shard" not in argv:
        request_cpu_devices()


def main(argv=None) -> int:
    t_start = time.perf_counter()
    cpu_devices_flag(argv)
    args = parse_args(argv)  # every flag is checked before anything is compiled
    from jaxdmp.cache import enable_compilation_cache

    enable_compilation_cache()
    import jax

    if args.num_processes > 1:  # before anything starts the backends (evosax's import does)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)

    from jaxdmp import optimize, programs, tasks
    lead = jax.process_index() == 0  # the process that writes files
    mesh = _mesh(args)
    # Start loading the cached programs now: they load while the task is being built.
    keys = _program_keys(args, mesh)
    loaded = {name: programs.load(f"{name}-{args.env}", key, mesh if name == "generation"
                                  else None) for name, key in keys.items()}

    kwargs = {} if args.init is None else {"init": args.init}
    if args.physics != "mjx":
        kwargs["physics"] = args.physics
    try:
        task = tasks.make(args.env, **kwargs)
    except TypeError as exc:
        if "physics" not in str(exc):
            raise
        print(f"jaxdmp-train: --env {args.env} has no physics backends (it simulates no "
              "robot); leave --physics out", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"jaxdmp-train: {exc}", file=sys.stderr)
        return 2
    sigma = task.sigma if args.sigma is None else args.sigma
    n_params = sum(int(np.size(x)) for x in jax.tree.leaves(task.x0))
    popsize = args.popsize or optimize.default_popsize(n_params)
    config = dict(env=args.env, popsize=popsize, sigma=sigma, seed=args.seed, n_params=n_params,
                  init=args.init, physics=args.physics)
    os.makedirs(args.out, exist_ok=True)
    ck_path = os.path.join(args.out, CHECKPOINT)

    opt = _optimizer(task, sigma, popsize, config)
    key = jax.random.key(args.seed)
    state = optimize.init(opt, task.x0, key)
    start, rows, wall_before = 0, [], 0.0
    if args.resume:
        state, start, rows, saved, wall_before = _load_checkpoint(ck_path, state)
        if saved != config:
            print(f"jaxdmp-train: checkpoint was made with {saved}, not {config}", file=sys.stderr)
            return 2
    if jax.process_count() > 1:  # the state lives on every device of every process
        state = optimize.replicate(state, mesh)
    step, check = _programs(task, opt, key, mesh, config, state, keys, loaded)

    from tqdm import tqdm

    bar = tqdm(total=args.generations, initial=start, disable=args.no_progress or not lead,
               unit="gen",
               dynamic_ncols=True)
    t0, g = time.perf_counter(), start
    interrupted, startup = False, None
    try:
        while g < args.generations:
            tg = time.perf_counter()
            state, m = step(state, g)
            m = optimize.local(m)
            success = rows[-1][5] if rows else 0.0
            improved = not rows or float(m.best_so_far) < rows[-1][3]
            if check is not None and not success and (improved or task.final == "mean"):
                flat = optimize.local(_final_flat(task, state))
                success = float(bool(check(flat)))
                if success and lead:  # keep the first parameters that pass
                    np.save(os.path.join(args.out, "criterion_params.npy"), np.asarray(flat))
            rows.append([float(m.best_cost), float(m.mean_cost), float(m.sigma),
                         float(m.best_so_far), float(m.n_failed), success,
                         wall_before + time.perf_counter() - t0])
            if g == start:  # start-up: from main() to the end of the first generation
                startup = dict(first_generation_s=time.perf_counter() - t_start,
                               first_generation_end_unix=time.time(),
                               programs=dict(generation=step.source,
                                             check=None if check is None else check.source))
            g += 1
            bar.update(1)
            bar.set_postfix(best=f"{float(m.best_so_far):.4g}", sigma=f"{float(m.sigma):.3g}",
                            rollouts_s=f"{popsize / (time.perf_counter() - tg):.0f}")
            if g % args.checkpoint_every == 0 and lead:
                _save_checkpoint(ck_path, optimize.local(state), g, rows, config,
                                 wall_before + time.perf_counter() - t0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    wall = wall_before + time.perf_counter() - t0
    state = optimize.local(state)
    if not lead:
        return 130 if interrupted else 0
    _save_checkpoint(ck_path, state, g, rows, config, wall)
    if interrupted:
        print(f"interrupted at generation {g}; checkpoint written to {ck_path} "
              f"(continue with --resume)", file=sys.stderr)
        return 130
    write_outputs(args.out, task, opt, state, rows, config, g, wall,
                  devices=1 if mesh is None else mesh.size, startup=startup,
                  processes=jax.process_count())
    return 0


def _final_flat(task, state):
    """The flat parameter vector a run reports: the best candidate or the CMA-ES mean."""
    return state.mean if task.final == "mean" else state.best_solution


def _mesh(args):
    """The devices a population is split over: every device (one per core on a CPU),
    but none for native physics in one process (its thread pool uses the cores). Over
    several processes, each process's devices simulate their shares on its pool."""
    import jax

    from jaxdmp import optimize

    if args.physics == "native" and jax.process_count() == 1:
        return None
    return None if args.no_shard or jax.device_count() == 1 else optimize.population_mesh()


def _optimizer(task, sigma, popsize, config):
    """CMA-ES for the task, its constants read back from the program cache when it has
    them (evosax computes them in a few hundred eager ops: 0.4 s of a warm start)."""
    from evosax.algorithms import CMA_ES

    from jaxdmp import optimize, programs

    params = programs.cached_value(
        lambda: optimize.cma_es(task.x0, sigma=sigma, popsize=popsize).params,
        name=f"cma-es-{config['env']}",
        key=dict(env=config["env"], init=config["init"], popsize=popsize, sigma=sigma))
    return optimize.Optimizer(CMA_ES(population_size=popsize, solution=task.x0), params)


def _program_keys(args, mesh) -> dict:
    """What the generation's and the check's programs close over, from the flags alone
    (None: the task's default), so that they can load before the task exists."""
    devices = 1 if mesh is None else mesh.size
    check = dict(env=args.env, init=args.init, physics=args.physics)
    return dict(generation=dict(check, popsize=args.popsize, sigma=args.sigma, devices=devices),
                check=check)


def _programs(task, opt, key, mesh, config, state, keys, loaded):
    """The jitted generation ``step(state, g)`` and criterion check ``check(flat)``
    (None without a criterion), from the program cache when it has them
    (:mod:`jaxdmp.programs`: a warm start skips tracing). ``loaded``: the programs
    :func:`jaxdmp.programs.load` found for ``keys`` (:func:`_program_keys`), or None."""
    import jax

    from jaxdmp import optimize, programs, staged

    def generation(state, key_data, g):
        k = jax.random.fold_in(jax.random.wrap_key_data(key_data), g)
        return optimize.generation(opt, task.cost, state, k, mesh)

    key_data = jax.random.key_data(key)
    if jax.process_count() > 1:  # an argument beside global arrays must be global too
        key_data = optimize.replicate(key_data, mesh)
    if optimize.host_stage(task.cost) is not None and jax.process_count() == 1:
        step = _staged_step(task, opt, state, key_data, config, keys, loaded)
    else:
        gen = loaded.get("generation") or programs.export(
            generation, (state, key_data, 0), name=f"generation-{config['env']}",
            key=keys["generation"], mesh=mesh)

        def step(state, g):
            return gen(state, key_data, g)

        step.source = gen.source  # "loaded", "exported" or "traced"
    if task.criterion is None:
        return step, None

    def criterion(flat):
        return task.criterion(task.metrics(opt.es._unravel_solution(flat)))

    flat0 = _final_flat(task, state)
    if isinstance(task.metrics, staged.Staged) and jax.process_count() == 1:
        # the criterion without a host callback: plan, host physics, finish
        crit = staged.Staged(lambda flat: task.metrics.plan(opt.es._unravel_solution(flat)),
                             task.metrics.simulate, task.metrics.result_shape,
                             lambda flat, p, r: task.criterion(task.metrics.finish(
                                 opt.es._unravel_solution(flat), p, r)))
        check = programs.cached_staged(crit, name=f"check-{config['env']}", key=keys["check"])
        check.source = "staged"
        return step, check
    check = loaded.get("check") or programs.export(
        criterion, (flat0,), name=f"check-{config['env']}", key=keys["check"])
    return step, check


def _staged_step(task, opt, state, key_data, config, keys, loaded):
    """``step(state, g)`` for a cost whose physics runs on the host
    (:class:`jaxdmp.staged.Staged`): the exported program for the population's plans,
    the host simulation, the exported program for the costs and the update."""
    import jax

    from jaxdmp import optimize, programs, staged

    def gkey(key_data, g):
        return jax.random.fold_in(jax.random.wrap_key_data(key_data), g)

    def ask(state, key_data, g):
        return optimize.generation_ask(opt, task.cost, state, gkey(key_data, g))

    def tell(state, key_data, g, population, plans, results):
        return optimize.generation_tell(opt, task.cost, state, gkey(key_data, g), population,
                                        plans, results)

    stage = optimize.host_stage(task.cost)

    def zeros(tree):
        return jax.tree.map(lambda s: jax.numpy.zeros(s.shape, s.dtype), tree)

    population, _, plans = jax.eval_shape(ask, state, key_data, 0)
    n = jax.tree.leaves(population)[0].shape[0]
    # the results of one episode, with the population's axis in front
    results = jax.tree.map(lambda s: jax.ShapeDtypeStruct((n,) + s.shape, s.dtype),
                           stage.result_shape(staged.shapes(
                               jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape[1:], s.dtype),
                                            plans))))
    ask_p = loaded.get("generation") or programs.export(
        ask, (state, key_data, 0), name=f"generation-{config['env']}", key=keys["generation"])
    tell_p = programs.load_or_export(
        tell, (state, key_data, 0, zeros(population), zeros(plans), zeros(results)),
        name=f"generation-tell-{config['env']}", key=keys["generation"])

    def step(state, g):
        population, state, plans = ask_p(state, key_data, g)
        results = stage.simulate(jax.device_get(plans))
        return tell_p(state, key_data, g, population, plans, results)

    step.source = ask_p.source
    return step


def write_outputs(out, task, opt, state, rows, config, generations, wall, devices=1,
                  startup=None, processes=1):
    import jax

    from jaxdmp import programs, staged

    best = opt.es._unravel_solution(_final_flat(task, state))
    key = dict(env=config["env"], init=config["init"], physics=config.get("physics"))
    if isinstance(task.metrics, staged.Staged):
        task_metrics = programs.cached_staged(task.metrics, name=f"metrics-{config['env']}",
                                              key=key)
    else:
        task_metrics = programs.cached_jit(task.metrics, name=f"metrics-{config['env']}", key=key)
    metrics = {k: float(v) for k, v in jax.device_get(task_metrics(best)).items()}
    result = dict(config, generations=generations, rollouts=generations * config["popsize"],
                  best_cost=float(state.best_fitness), wall_s=wall, metrics=metrics,
                  describe=task.describe, reported_params=task.final, devices=devices,
                  processes=processes, startup=startup)
    if task.criterion is not None:
        hits = [i for i, r in enumerate(rows) if r[5]]
        result["criterion_rollouts"] = (hits[0] + 1) * config["popsize"] if hits else None
        result["criterion_wall_s"] = rows[hits[0]][6] if hits else None
    with open(os.path.join(out, "result.json"), "w") as f:
        json.dump(result, f, indent=2)
    with open(os.path.join(out, "history.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["generation", "rollouts", "best_cost", "mean_cost", "sigma", "best_so_far",
                    "n_failed", "criterion_met", "wall_s"])
        for i, r in enumerate(rows):
            w.writerow([i + 1, (i + 1) * config["popsize"], *r])
    leaves = jax.tree_util.tree_flatten_with_path(best)[0]
    np.savez(os.path.join(out, "best_params.npz"),
             **{jax.tree_util.keystr(p).strip("[]'.") or "params": np.asarray(x)
                for p, x in leaves})
    plot_learning_curve(rows, config["popsize"], os.path.join(out, "learning_curve.png"),
                        title=f"{config['env']}: CMA-ES, lambda = {config['popsize']}")
    if task.save_outputs is not None:
        task.save_outputs(best, out)
    print(f"best cost {result['best_cost']:.6g} after {result['rollouts']} rollouts, "
          f"{wall:.1f} s; wrote {out}/result.json")


def plot_learning_curve(rows, popsize, path, title=""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.asarray(rows)
    x = popsize * np.arange(1, len(h) + 1)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(x, h[:, 3], label="best so far")
    ax.plot(x, h[:, 0], ".", ms=3, alpha=0.6, label="generation best")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("cost")
    if np.all(h[:, [0, 3]] > 0):
        ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
