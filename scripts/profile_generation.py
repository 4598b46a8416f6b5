"""Where a training generation's time goes before the criterion is met: the generation
(the population's episodes and the CMA-ES update) and the criterion check of the mean.

    python scripts/profile_generation.py --env walker --physics mjx --popsize 12 \
        --out profile_generation.json
    python scripts/profile_generation.py --env walker --popsize 12 --loop-forms ls_while

Builds the task and its programs as ``jaxdmp.train`` does (without the program cache),
runs two generations and two checks to compile and warm up, then times ``--generations``
more of each, one after the other. Until the criterion is met, the training loop checks
the CMA-ES mean after every generation (the task's episodes from its nominal and pushed
starts); these check episodes are not counted as rollouts, but they take wall time.
For a task with :class:`jaxdmp.es.Episodes` (MJX), it also times the program
training runs instead: the generation with the check of the state before it, whose
episodes run in the same batch as the population's.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import time

import jaxdmp

jaxdmp.request_cpu_devices()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import profile_step  # noqa: E402  (this folder's step profile: MJX's solver loop forms)

from jaxdmp import es, tasks, training  # noqa: E402


def profile(env: str, physics: str, popsize: int, generations: int, seed: int = 0,
            loop_forms=()) -> dict:
    task = tasks.make(env, physics=physics)
    opt = training.optimizer(task, popsize=popsize)
    mesh = None if jax.device_count() == 1 else es.population_mesh()
    key = jax.random.key(seed)
    state = es.init(opt, task.x0, key)
    step, check, checked = training.programs_for(task, opt, key, state, mesh=mesh)
    if check is None:
        raise SystemExit(f"{env} has no criterion to check")
    if loop_forms and checked is None:
        raise SystemExit("--loop-forms times the generation with its check (MJX)")
    forms = {}
    for form in loop_forms:  # the same program, MJX's solver loops written another way
        with profile_step.loop_form(form):
            forms[form] = training.programs_for(task, opt, key, state, mesh=mesh).checked
    gen_s, check_s, checked_s = [], [], []
    form_s = {form: [] for form in forms}
    for g in range(2 + generations):
        t0 = time.perf_counter()
        after, m = step(state, g)
        jax.block_until_ready(m)
        t1 = time.perf_counter()
        bool(check(es.local(training.reported_flat(task, after))))
        t2 = time.perf_counter()
        if checked is not None:  # the same generation, checking the state before it
            ref = jax.device_get(checked(state, g))
        t3 = time.perf_counter()
        for form, fn in forms.items():
            t = time.perf_counter()
            same = jax.device_get(fn(state, g))
            form_s[form].append(time.perf_counter() - t)
            if not all(np.array_equal(a, b) for a, b in zip(
                    jax.tree.leaves(ref), jax.tree.leaves(same), strict=True)):
                raise SystemExit(f"{form}: another result than MJX's own loops")
        state = after
        if g >= 2:  # the first two compile and warm up
            gen_s.append(t1 - t0)
            check_s.append(t2 - t1)
            checked_s.append(t3 - t2)
    out = dict(env=env, physics=physics, popsize=popsize, devices=jax.device_count(),
               generation_s=gen_s, check_s=check_s,
               generation_median_s=float(np.median(gen_s)),
               check_median_s=float(np.median(check_s)),
               check_share=float(np.median(check_s) / (np.median(gen_s) + np.median(check_s))))
    if checked is not None:
        out.update(checked_s=checked_s, checked_median_s=float(np.median(checked_s)),
                   checked_speedup=float((np.median(gen_s) + np.median(check_s))
                                         / np.median(checked_s)))
    out["loop_forms"] = {form: dict(checked_s=ts[2:], checked_median_s=float(np.median(ts[2:])),
                                    share=float(np.median(ts[2:]) / np.median(checked_s)))
                         for form, ts in form_s.items()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker")
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"))
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--generations", type=int, default=5)
    ap.add_argument("--loop-forms", nargs="*", default=[], choices=profile_step.LOOP_FORMS,
                    help="also time the generation with its check traced with MJX's solver "
                         "loops written these ways (profile_step.py), checked bit for bit")
    ap.add_argument("--out", default="profile_generation.json")
    args = ap.parse_args(argv)
    r = profile(args.env, args.physics, args.popsize, args.generations,
                loop_forms=args.loop_forms)
    print(f"{r['env']}, {r['physics']}, population {r['popsize']}, {r['devices']} device(s): "
          f"generation {r['generation_median_s']:.3f} s, criterion check "
          f"{r['check_median_s']:.3f} s (median of {args.generations}); the check is "
          f"{100 * r['check_share']:.0f}% of a generation before the criterion is met")
    if "checked_median_s" in r:
        print(f"the generation with the check's episodes in its batch (as training runs "
              f"them): {r['checked_median_s']:.3f} s, {r['checked_speedup']:.2f}x faster than "
              "the two one after the other")
    for form, f in r["loop_forms"].items():
        print(f"  traced with {form}: {f['checked_median_s']:.3f} s ({f['share']:.2f} of it), "
              "the same result bit for bit")
    with open(args.out, "w") as f:
        json.dump(r, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
