"""Where ``jaxdmp-train``'s start-up goes: imports, task, tracing, loading, running.

    python scripts/profile_startup.py --env walker --popsize 16

Repeats what the training command does before its first generation ends, timing each
stage: imports, making the task, the CMA-ES state, tracing the jitted generation
(population split over one CPU device per core), the generation with the criterion
check in its batch, and the check alone, or loading them
from the program cache (:mod:`jaxdmp.cli.programs`), then compiling (a load from the
persistent compilation cache when it is warm) and running each. Run it twice: the
first run fills both caches.
"""

from __future__ import annotations

import sys
import time

T0 = time.perf_counter()
if __name__ == "__main__":
    from jaxdmp.cli import cpu_devices_flag
    from jaxdmp.cpu import accelerate_cpu
    accelerate_cpu()  # the CPU speed-ups, as jaxdmp-train does

    cpu_devices_flag([])

import argparse  # noqa: E402

import jax  # noqa: E402

from jaxdmp import cli, es, tasks, training  # noqa: E402
from jaxdmp.cli.cache import enable_compilation_cache  # noqa: E402
from jaxdmp.cli.programs import ProgramCache  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker")
    ap.add_argument("--popsize", type=int, default=16)
    args = ap.parse_args(argv)
    enable_compilation_cache()
    import jaxdmp_envs  # noqa: F401

    marks = [("imports", time.perf_counter())]
    mesh = es.population_mesh() if jax.device_count() > 1 else None
    flags = cli.parse_args(["--env", args.env, "--popsize", str(args.popsize)]
                           + ([] if mesh is not None else ["--no-shard"]))
    task = tasks.make(args.env)
    marks.append(("make the task", time.perf_counter()))
    cache = ProgramCache(args.env, cli.program_keys(flags, mesh, task), mesh).load()
    marks.append(("start loading the programs", time.perf_counter()))
    opt = training.optimizer(task, popsize=args.popsize, compiler=cache)
    key = jax.random.key(0)
    state = es.init(opt, task.x0, key)
    marks.append(("CMA-ES state", time.perf_counter()))
    step, check, checked = training.programs_for(task, opt, key, state, mesh=mesh,
                                                 compiler=cache)
    marks.append(("trace (cold) the programs", time.perf_counter()))
    state, m = step(state, 0)
    jax.block_until_ready(m)
    marks.append(("compile or load, run generation", time.perf_counter()))
    if checked is not None:  # the second generation, with the first one's check
        jax.block_until_ready(checked(state, 1))
        marks.append(("compile or load, run generation+check", time.perf_counter()))
    if check is not None:
        jax.block_until_ready(check(es.local(state.mean)))
        marks.append(("compile or load, run check", time.perf_counter()))
    sources = (f"generation {step.source}" + (f", check {check.source}" if check else "")
               + (f", generation+check {checked.source}" if checked else ""))
    prev = T0
    for name, t in marks:
        print(f"{name:32s} {t - prev:6.2f} s")
        prev = t
    print(f"{'total':32s} {prev - T0:6.2f} s ({jax.device_count()} devices; {sources})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
