"""``jaxdmp-train``: the training command, flags in and files out around :func:`jaxdmp.train`.

    jaxdmp-train --env toy --popsize 8 --generations 20 --out runs/toy

Writes to ``--out``: ``result.json``, ``history.csv`` (one row per generation),
``best_params.npz``, ``learning_curve.png``, any task-specific outputs, and
``checkpoint.npz`` every ``--checkpoint-every`` generations, at the end, on Ctrl-C and
on SIGTERM. The parameters it saves, renders and reports are the run's champion (the
latest that met the task's criterion) when there is one, else the task's rule (the
CMA-ES mean or the best candidate); ``--report`` chooses. ``--resume`` continues from
the checkpoint and ends exactly where the uninterrupted run with the same seed ends
(generation g always uses the key ``fold_in(seed_key, g)``).

Exit codes: 0 done; 2 a usage error (a bad flag, an unknown env, a resume with other
flags); 3 an input or output error (an output folder that is a file, read-only or in
use by another run, a disk that fills up, an unreadable or foreign checkpoint, an
env's model file that does not load); 4 a
distributed failure (a peer process that never arrives or stops responding within
``--peer-timeout`` seconds); 130 interrupted (Ctrl-C) and 143 terminated (SIGTERM, as a
cluster's scheduler sends before it kills a job), the checkpoint written either way.
Every one of them ends with one line on stderr that says what happened.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import hashlib
import os
import sys
import time
from typing import NoReturn

import jax
import jax.numpy as jnp

from jaxdmp import es, tasks
from jaxdmp.cli import distributed, outputs
from jaxdmp.cli.cache import enable_compilation_cache
from jaxdmp.cli.failures import (
    EPILOG,
    EXIT_DISTRIBUTED,
    EXIT_INTERRUPTED,
    EXIT_IO,
    EXIT_TERMINATED,
    EXIT_USAGE,
    Failure,
    Terminated,
    on_sigterm,
)
from jaxdmp.cli.programs import ProgramCache
from jaxdmp.cpu import accelerate_cpu, request_cpu_devices
from jaxdmp.es import stopping
from jaxdmp.es.names import EVEN_POPSIZE
from jaxdmp.training import Jit, checkpoint, optimizer, train

CHECKPOINT = "checkpoint.npz"
LOCK = ".jaxdmp-train.lock"  # held by the run that writes to an output folder
# the flags that are a task's options, their defaults (left out of the call), and what
# a task without the option lacks
OPTIONS = dict(init=(None, "initial parameters"), physics=("mjx", "physics backends"),
               feedback=("none", "closed-loop gaits"), randomize=(False, "random conditions"),
               conditions=(1, "random conditions"), fall_penalty=(0.0, "random conditions"),
               speed_cap=(None, "random conditions"), friction_cap=(None, "random conditions"),
               condition_weights=(None, "random conditions"),
               robot=(None, "robot file"), gait=(None, "gait choice"),
               feet=(None, "feet to name"), period=(None, "gait period"),
               contacts=("file", "contact choice"))
ROBOT_ENV = "robot"  # the task that --robot PATH runs


def parse_args(argv=None) -> argparse.Namespace:
    """The command's flags, checked (exit 2 with one line for a bad one)."""
    ap = argparse.ArgumentParser(prog="jaxdmp-train", description=__doc__.splitlines()[0],
                                 epilog=EPILOG)
    ap.add_argument("--env", default=None,
                    help=f"task name ({', '.join(tasks.names())}; default toy)")
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="train a gait for the legged robot in this MJCF file (a free-joint "
                         "root, position servos, a home keyframe; docs/robots.md)")
    ap.add_argument("--gait", default=None,
                    help="the gait: with --robot, trot, pace, bound or walk for four legs "
                         "(default trot) and alternate for two; walker: symmetric|report")
    ap.add_argument("--feet", default=None, metavar="A,B,...",
                    help="with --robot: the foot geoms (default: the lowest collision geom "
                         "of each leaf body in the stand pose)")
    ap.add_argument("--period", type=float, default=None, metavar="S",
                    help="with --robot: seconds per gait cycle (default: from the leg "
                         "length, by Froude similarity)")
    ap.add_argument("--contacts", default="file", choices=("file", "floor", "feet"),
                    help="with --robot: what collides; file (default): the file's "
                         "collisions; floor: each collision geom with the floor, none between "
                         "the robot's own bodies (far fewer contact pairs for MJX to check); "
                         "feet: only the feet, with the floor")
    ap.add_argument("--popsize", type=int, default=None,
                    help="population size lambda (default: pycma's 4 + floor(3 ln n))")
    ap.add_argument("--generations", type=int, default=50, help="total generations")
    ap.add_argument("--sigma", type=float, default=None,
                    help="initial step size / exploration rate (default: the task's)")
    ap.add_argument("--optimizer", default="cma_es", choices=es.NAMES,
                    help="the evolution strategy (default cma_es; the others with their own "
                         "papers' or libraries' settings, docs/guide.md)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init", default=None,
                    help="initial parameters, task-specific (toy: imitation|random; "
                         "walker: hand|imitation; viapoint: minjerk|zeros), or for the "
                         "robots a run's best_params.npz (or its folder) to start from")
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"),
                    help="the robots' physics: mjx (JAX, vectorized; GPUs) or native (C "
                         "MuJoCo's rollout on a thread pool; the fastest on a CPU)")
    ap.add_argument("--feedback", default="none", metavar="TERM[,TERM...]",
                    help="the robots' gaits: none (open loop, default), or closed loop on "
                         "MJX, a comma-separated combination of phase_reset (a touchdown "
                         "resets the DMP's phase), phase_coupling (the phase is pulled "
                         "towards the stepping's), posture (the stance hips servo the "
                         "trunk's pitch), placement (the swing hips follow the trunk's "
                         "offset and velocity), lean (into the ground's slope), "
                         "slope_shift (every joint's goal follows the slope), slip "
                         "(shorter, slower steps while the feet slide) and, with a "
                         "balance term, contact_slope (the slope sensed from the stance "
                         "feet's contact normals); the balance terms' gains are learned "
                         "with the weights")
    ap.add_argument("--randomize", action="store_true",
                    help="train the robots under random pushes, slopes, masses, friction "
                         "and rough ground, one draw per generation (MJX; the robustness "
                         "suite's distribution)")
    ap.add_argument("--conditions", type=int, default=1, metavar="K",
                    help="with --randomize: random conditions per generation; each candidate "
                         "runs all K and its cost is their mean (default 1)")
    ap.add_argument("--fall-penalty", type=float, default=0.0, metavar="P",
                    help="with --randomize: what a fall adds to an episode's cost (default 0)")
    ap.add_argument("--speed-cap", type=float, default=None, metavar="V",
                    help="with --randomize: m/s; each m/s of mean speed above V adds twice "
                         "what the task's cost credits for it, so speed beyond V is a loss "
                         "(default: no cap)")
    ap.add_argument("--friction-cap", type=float, default=None, metavar="MU",
                    help="with --randomize: the share of an episode's single-support time "
                         "in which the ground force needs more friction than MU "
                         "(|F_t| / F_n) adds to its cost (default: no cap)")
    ap.add_argument("--condition-weights", default=None,
                    metavar="GROUP=W[,...]",
                    help="with --randomize: how often each group of conditions is drawn, "
                         "relative (nominal, push, slope, mass, friction, rough; those left "
                         "out weigh 1), for example slope=3 (default: all alike)")
    ap.add_argument("--video", default="mp4", choices=("mp4", "gif", "none"),
                    help="the robots' video of the reported gait: mp4 (H.264; a GIF where "
                         "imageio-ffmpeg is missing), gif, or none")
    ap.add_argument("--report", default=None, choices=tasks.REPORTS,
                    help="the parameters the outputs save, render and describe: champion (the "
                         "default: the latest that met the task's criterion, else the task's "
                         "rule), mean (the final CMA-ES mean) or best (the best candidate)")
    ap.add_argument("--stop-on", default="none", metavar="CONDITIONS",
                    help="stop before --generations when one of these holds, comma-separated: "
                         "criterion (the task's), tolx, tolfun, tolstagnation, conditioncov, "
                         "flatfitness (pycma's definitions and tolerances), pycma (those "
                         "five), none (default: run every generation)")
    ap.add_argument("--x64", action="store_true",
                    help="run the optimizer and the DMP in float64 (long or fine runs: "
                         "float32 variances underflow below about 1e-12)")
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
    ap.add_argument("--peer-timeout", type=int, default=60, metavar="S",
                    help="seconds to wait for the other processes to arrive, and for a "
                         "silent one before it counts as dead (default 60)")
    args = ap.parse_args(argv)
    if args.robot is not None:
        if args.env not in (None, ROBOT_ENV):
            ap.error(f"--robot runs the robot in its file; leave out --env {args.env}")
        args.env = ROBOT_ENV
    args.env = args.env or "toy"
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
    if args.optimizer in EVEN_POPSIZE and args.popsize and args.popsize % 2:
        ap.error(f"--optimizer {args.optimizer} samples in antithetic pairs: --popsize must "
                 f"be even; got {args.popsize}")
    if args.generations < 1:
        ap.error(f"--generations must be >= 1; got {args.generations}")
    if args.checkpoint_every < 1:
        ap.error("--checkpoint-every must be >= 1")
    if args.peer_timeout < 1:
        ap.error("--peer-timeout must be >= 1")
    try:
        args.stop_on = ",".join(stopping.parse(args.stop_on)) or "none"
    except ValueError as exc:
        ap.error(f"--stop-on: {exc}")
    name = args.env if args.robot is None else os.path.splitext(os.path.basename(args.robot))[0]
    args.out = args.out or os.path.join("runs", f"{name}-seed{args.seed}")
    if args.resume and not os.path.exists(os.path.join(args.out, CHECKPOINT)):
        ap.error(f"--resume: no checkpoint at {os.path.join(args.out, CHECKPOINT)}")
    return args


def cpu_devices_flag(argv) -> None:
    """Ask XLA for one CPU device per core (``XLA_FLAGS``), unless ``--no-shard`` is
    given or the user set a device count. Must run before JAX starts its backends."""
    argv = sys.argv[1:] if argv is None else argv
    if "--no-shard" not in argv:
        request_cpu_devices()


def main(argv=None) -> int:
    """The command: flags from ``argv`` (default ``sys.argv``); returns the exit code.

    A process of a multi-process run (``--num-processes`` > 1) runs the training in a
    child process and watches it (:func:`jaxdmp.cli.distributed.supervise`): JAX ends a
    process whose peer is lost by aborting it, and the parent turns that into exit 4
    and one line that names the missing process."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if distributed.num_processes(argv) > 1 and not distributed.supervised():
            return distributed.supervise(argv, parse_args(argv))  # bad flags: exit 2 here
        return _main(argv)
    except Failure as exc:
        print(f"jaxdmp-train: {exc}", file=sys.stderr)
        return exc.code
    except Terminated:  # before the training started: nothing to keep
        print("jaxdmp-train: terminated (SIGTERM) before the first generation; nothing "
              "was written", file=sys.stderr)
        return EXIT_TERMINATED


# a run's task, programs and result, kept by entry() until the process ends: freeing
# them (their compiled programs' native destructors) takes a noticeable part of a second
_kept_until_exit: list | None = None


def entry() -> NoReturn:
    """The console script ``jaxdmp-train`` (and ``python -m jaxdmp.cli``): :func:`main`,
    then the process ends at once with its exit code. Every file is written and closed
    by then, so a run of one process skips freeing what it built and the interpreter's
    teardown (JAX's compiled programs and MuJoCo's and OpenGL's objects, one by one:
    about a second in all); a process of a multi-process run exits normally, so that
    JAX's distributed service shuts down."""
    global _kept_until_exit
    if distributed.num_processes(sys.argv[1:]) > 1:
        sys.exit(main())
    _kept_until_exit = []
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _main(argv) -> int:
    t_start = time.perf_counter()
    on_sigterm()
    cpu_devices_flag(argv)
    accelerate_cpu()  # before JAX's first computation; version-gated, JAXDMP_CPU_SPEEDUPS=off
    args = parse_args(argv)  # every flag is checked before anything is compiled
    # the process that writes files checks and locks the output folder first
    lock = output_folder(args.out) if args.process_id == 0 else None
    try:
        return _run(args, t_start)
    finally:
        if lock is not None:
            lock.close()  # releases the lock


def task_options(args) -> dict:
    """The task options the flags ask for (those not at their defaults)."""
    return {k: getattr(args, k) for k, (default, _) in OPTIONS.items()
            if getattr(args, k) != default}


def _run(args, t_start: float) -> int:
    enable_compilation_cache()
    if args.x64:  # before any array exists
        jax.config.update("jax_enable_x64", True)
    if args.num_processes > 1:  # before anything starts the backends
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        distributed.join(jax, args)

    lead = jax.process_index() == 0  # the process that writes files
    mesh = _mesh(args)
    options = task_options(args)
    for flag in options:
        if not tasks.takes(args.env, flag):
            why = ("it simulates no robot" if not tasks.takes(args.env, "physics") else
                   "only --robot takes it")
            print(f"jaxdmp-train: --env {args.env} has no {OPTIONS[flag][1]} ({why}); leave "
                  f"--{flag.replace('_', '-')} out", file=sys.stderr)
            return EXIT_USAGE
    try:
        if "condition_weights" in options:
            options["condition_weights"] = _condition_weights(options["condition_weights"])
        task = tasks.make(args.env, **options)
    except tasks.TaskFilesError as exc:
        flag = f"--env {args.env}" if args.robot is None else "--robot"
        raise Failure(EXIT_IO, f"{flag}: {exc}") from None
    except ValueError as exc:
        print(f"jaxdmp-train: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.report == "champion" and task.criterion is None:
        print(f"jaxdmp-train: --report champion needs a task with a criterion, and --env "
              f"{args.env} has none; use --report mean or best", file=sys.stderr)
        return EXIT_USAGE
    if args.x64:
        task = _float64(task)
    compiler = Jit() if task.cache_key is None else ProgramCache(
        args.env, program_keys(args, mesh, task), mesh).load()
    sigma = task.sigma if args.sigma is None else args.sigma
    n_params = es.n_params(task.x0)
    popsize = args.popsize or es.default_popsize(n_params)
    config = dict(env=args.env, popsize=popsize, sigma=sigma, seed=args.seed, n_params=n_params,
                  init=args.init, physics=args.physics, constants=es.DEFAULT_CONSTANTS,
                  stop_on=args.stop_on, x64=args.x64, optimizer=args.optimizer,
                  feedback=args.feedback, randomize=args.randomize)
    if args.conditions != 1 or args.fall_penalty != 0.0:  # (older records have neither)
        config.update(conditions=args.conditions, fall_penalty=args.fall_penalty)
    if args.speed_cap is not None:
        config.update(speed_cap=args.speed_cap)
    if args.friction_cap is not None:
        config.update(friction_cap=args.friction_cap)
    if args.condition_weights is not None:
        config.update(condition_weights=options["condition_weights"])
    if args.robot is not None:  # the file the run learned on, and its exact bytes
        config.update(robot=os.path.abspath(args.robot), robot_sha256=_sha256(args.robot),
                      gait=args.gait, feet=args.feet, period=args.period)
        if args.contacts != "file":  # (older records have none: the file's)
            config.update(contacts=args.contacts)
    ck_path = os.path.join(args.out, CHECKPOINT)

    if args.optimizer in EVEN_POPSIZE and popsize % 2:
        print(f"jaxdmp-train: --optimizer {args.optimizer} samples in antithetic pairs: the "
              f"default population ({popsize}) is odd; give an even --popsize", file=sys.stderr)
        return EXIT_USAGE
    opt = optimizer(task, sigma=sigma, popsize=popsize, compiler=compiler, name=args.optimizer)
    key = jax.random.key(args.seed)
    resume = None
    if args.resume:
        try:
            resume, saved = checkpoint.load(ck_path, es.init(opt, task.x0, key))
        except checkpoint.CheckpointError as exc:
            raise Failure(EXIT_IO, f"--resume: {exc}") from None
        saved.setdefault("optimizer", "cma_es")  # checkpoints from before the choices
        saved.setdefault("feedback", "none")
        saved.setdefault("randomize", False)
        if saved != config:
            print(f"jaxdmp-train: checkpoint was made with {saved}, not {config}", file=sys.stderr)
            return EXIT_USAGE

    bar = _progress_bar(total=args.generations, initial=0 if resume is None else resume.generation,
                        disable=args.no_progress or not lead, unit="gen", dynamic_ncols=True)
    last = [resume]  # the latest Progress: what an interrupted run writes
    startup = {}
    t_gen = [time.perf_counter()]

    def progress(g, m):
        now = time.perf_counter()
        if not startup:  # start-up: from main() to the end of the first generation
            startup.update(first_generation_s=now - t_start, first_generation_end_unix=time.time())
            if isinstance(compiler, ProgramCache):  # the end's programs compile meanwhile
                startup["prefetched"] = compiler.prefetch()
        startup["last_generation_end_unix"] = time.time()
        bar.update(1)
        bar.set_postfix(best=f"{float(m.best_so_far):.4g}", sigma=f"{float(m.sigma):.3g}",
                        rollouts_s=f"{popsize / (now - t_gen[0]):.0f}")
        t_gen[0] = now

    def keep(p):
        last[0] = p
        if lead and p.generation % args.checkpoint_every == 0:
            _write_checkpoint(ck_path, p, config, last_saved)

    last_saved = [None if resume is None else resume.generation]
    stopped_by = None  # "interrupted" (Ctrl-C) or "terminated" (SIGTERM)
    try:
        result = train(task, generations=args.generations, key=key, opt=opt, mesh=mesh,
                       progress_fn=progress, checkpoint=keep, resume=resume, compiler=compiler,
                       stop_on=() if args.stop_on == "none" else args.stop_on)
    except KeyboardInterrupt:
        stopped_by = "interrupted"
    except Terminated:
        stopped_by = "terminated"
    except jax.errors.JaxRuntimeError as exc:
        if jax.process_count() == 1:
            raise
        raise Failure(EXIT_DISTRIBUTED, distributed.peer_lost(args, exc)) from None
    finally:
        bar.close()
    code = {"interrupted": EXIT_INTERRUPTED, "terminated": EXIT_TERMINATED}.get(stopped_by, 0)
    if not lead:
        return code
    if stopped_by is not None:
        done = 0 if last[0] is None else last[0].generation
        if last[0] is not None:
            _write_checkpoint(ck_path, last[0], config, last_saved)
        how = "interrupted" if stopped_by == "interrupted" else "terminated (SIGTERM)"
        print(f"{how} at generation {done}; checkpoint written to {ck_path} "
              "(continue with --resume)", file=sys.stderr)
        return code
    if last_saved[0] != last[0].generation:  # the last generation's, unless keep() wrote it
        _write_checkpoint(ck_path, last[0], config, last_saved)
    startup["programs"] = result.programs
    resume_hint = (f"the checkpoint of the whole run is in {ck_path}: run the same command "
                   "with --resume to write them")
    try:
        r = outputs.write_outputs(args.out, task, result, config,
                                  devices=1 if mesh is None else mesh.size,
                                  processes=jax.process_count(), startup=startup,
                                  report=args.report, compiler=compiler, video=args.video)
    except OSError as exc:
        raise Failure(EXIT_IO, f"could not write the outputs to {args.out} ({exc}); free the "
                      f"space: {resume_hint}") from None
    except Terminated:
        raise Failure(EXIT_TERMINATED, f"terminated (SIGTERM) while writing the outputs; "
                      f"{resume_hint}") from None
    stopped = ("" if result.stop.reason == "generations" else
               f"stopped on {', '.join(result.stop.conditions)}; ")
    print(f"best cost {r['best_cost']:.6g} after {r['rollouts']} rollouts, "
          f"{r['wall_s']:.1f} s; {stopped}{outputs.summary_line(r)}; "
          f"wrote {args.out}/result.json")
    if _kept_until_exit is not None:  # entry() ends the process next: nothing to free
        _kept_until_exit.append((task, compiler, result, opt))
    return 0


def _condition_weights(text: str) -> dict[str, float]:
    """``--condition-weights``: ``{name: weight}`` from ``"slope=3,push=0.5"`` (the task
    checks the names and the values)."""
    out = {}
    for item in text.split(","):
        name, eq, value = (part.strip() for part in item.partition("="))
        try:
            if not eq or not name or name in out:
                raise ValueError
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--condition-weights takes GROUP=WEIGHT[,GROUP=WEIGHT...] with "
                             f"each group once, for example slope=3; got {text!r}") from None
    return out


def _sha256(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


class _NoBar:
    """What the command uses without tqdm (the plot extra): a bar that shows nothing."""

    def update(self, n):
        pass

    def set_postfix(self, **_):
        pass

    def close(self):
        pass


def _progress_bar(**kwargs):
    """tqdm's progress bar, or :class:`_NoBar` without tqdm (an optional dependency)."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(**kwargs)


def output_folder(out: str):
    """Make ``out`` (or check it), check that it takes a file, and lock it for this run:
    returns the open lock file (closing it releases the lock). Raises :class:`Failure`
    (exit 3) for a path that is a file, a folder that cannot be made or written, or one
    that another run holds."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise Failure(EXIT_IO, f"--out {out} is a file, not a folder")
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, f".jaxdmp-train-probe-{os.getpid()}")
        with open(probe, "w") as f:
            f.write("ok")
        os.remove(probe)
        lock = open(os.path.join(out, LOCK), "a+")  # noqa: SIM115  (held open)
    except OSError as exc:
        raise Failure(EXIT_IO, f"cannot write to the output folder {out} "
                      f"({exc.strerror or exc})") from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.seek(0)
        holder = lock.read().strip() or "another process"
        lock.close()
        raise Failure(EXIT_IO, f"{out} is in use by another run ({holder}); give this one "
                      "another --out") from None
    lock.seek(0)
    lock.truncate()
    lock.write(f"pid {os.getpid()}")
    lock.flush()
    return lock


def _write_checkpoint(path: str, progress, config: dict, last_saved: list) -> None:
    """Write a checkpoint; a failed write (a full disk) keeps the last good one, leaves
    no temporary file and ends the run with exit 3 and how to resume."""
    try:
        checkpoint.save(path, progress._replace(state=es.local(progress.state)), config)
    except OSError as exc:
        kept = ("no checkpoint was written before" if last_saved[0] is None else
                f"the checkpoint of generation {last_saved[0]} is kept")
        raise Failure(EXIT_IO, f"could not write {path} at generation {progress.generation} "
                      f"({exc.strerror or exc}); {kept}: free the space and run the same "
                      "command with --resume") from None
    last_saved[0] = progress.generation


def _float64(task):
    """``task`` with its initial parameters in float64 (the optimizer then runs in
    float64, and so does every DMP rollout of its candidates)."""
    return dataclasses.replace(task, x0=jax.tree.map(lambda a: jnp.asarray(a, jnp.float64),
                                                      task.x0))


def _mesh(args):
    """The devices a population is split over: every device (one per core on a CPU),
    but none for native physics in one process (its thread pool uses the cores). Over
    several processes, each process's devices simulate their shares on its pool."""
    if args.physics == "native" and jax.process_count() == 1:
        return None
    return None if args.no_shard or jax.device_count() == 1 else es.population_mesh()


def program_keys(args, mesh, task) -> dict:
    """What the generation's and the check's programs close over: the task (its name,
    options and declared :attr:`jaxdmp.training.Task.cache_key`) and, for the
    generation, the population size, step size, devices and optimizer."""
    devices = 1 if mesh is None else mesh.size
    check = dict(env=args.env, options=task_options(args), task=task.cache_key)
    return dict(generation=dict(check, popsize=args.popsize, sigma=args.sigma, devices=devices,
                                optimizer=args.optimizer),
                check=check)
