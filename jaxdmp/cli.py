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
import os
import sys
import time

from jaxdmp.cpu import accelerate_cpu, request_cpu_devices

CHECKPOINT = "checkpoint.npz"
LOCK = ".jaxdmp-train.lock"  # held by the run that writes to an output folder
EXIT_USAGE, EXIT_IO, EXIT_DISTRIBUTED, EXIT_INTERRUPTED, EXIT_TERMINATED = 2, 3, 4, 130, 143
EPILOG = ("exit codes: 0 done, 2 usage error, 3 input/output error (output folder, disk, "
          "checkpoint, model file), 4 distributed failure (a peer process missing or dead), "
          "130 interrupted by Ctrl-C, 143 terminated by SIGTERM (checkpoint written)")


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM (:func:`on_sigterm`): a ``BaseException``,
    like ``KeyboardInterrupt``, so that no ``except Exception`` on the way swallows it."""


def on_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, so that a run stopped
    by a scheduler ends as one stopped by Ctrl-C: checkpoint written, exit 143."""
    import signal

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)


class Failure(Exception):
    """A failure at the command's boundary: ``code`` is the exit code, the message the
    one line the user sees."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def parse_args(argv=None) -> argparse.Namespace:
    from jaxdmp import optimizers, tasks

    ap = argparse.ArgumentParser(prog="jaxdmp-train", description=__doc__.splitlines()[0],
                                 epilog=EPILOG)
    ap.add_argument("--env", default="toy", help=f"task name ({', '.join(tasks.names())})")
    ap.add_argument("--popsize", type=int, default=None,
                    help="population size lambda (default: pycma's 4 + floor(3 ln n))")
    ap.add_argument("--generations", type=int, default=50, help="total generations")
    ap.add_argument("--sigma", type=float, default=None,
                    help="initial step size / exploration rate (default: the task's)")
    ap.add_argument("--optimizer", default="cma_es", choices=optimizers.NAMES,
                    help="the evolution strategy (default cma_es; the others with their own "
                         "papers' or libraries' settings, docs/guide.md)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init", default=None,
                    help="initial parameters, task-specific (toy: imitation|random; "
                         "walker: hand|imitation; viapoint: minjerk|zeros)")
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"),
                    help="the robots' physics: mjx (JAX, vectorized; GPUs) or native (C "
                         "MuJoCo's rollout on a thread pool; the fastest on a CPU)")
    ap.add_argument("--feedback", default="none",
                    choices=("none", "phase_reset", "phase_coupling"),
                    help="the robots' gaits: none (open loop, default), or closed loop on "
                         "MJX: phase_reset (a touchdown resets the DMP's phase) or "
                         "phase_coupling (the phase is pulled towards the stepping's)")
    ap.add_argument("--randomize", action="store_true",
                    help="train the robots under random pushes, slopes, masses, friction "
                         "and rough ground, one draw per generation (MJX; the robustness "
                         "suite's distribution)")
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
    if args.optimizer in optimizers.EVEN_POPSIZE and args.popsize and args.popsize % 2:
        ap.error(f"--optimizer {args.optimizer} samples in antithetic pairs: --popsize must "
                 f"be even; got {args.popsize}")
    if args.generations < 1:
        ap.error(f"--generations must be >= 1; got {args.generations}")
    if args.checkpoint_every < 1:
        ap.error("--checkpoint-every must be >= 1")
    if args.peer_timeout < 1:
        ap.error("--peer-timeout must be >= 1")
    from jaxdmp import stopping

    try:
        args.stop_on = ",".join(stopping.parse(args.stop_on)) or "none"
    except ValueError as exc:
        ap.error(f"--stop-on: {exc}")
    args.out = args.out or os.path.join("runs", f"{args.env}-seed{args.seed}")
    if args.resume and not os.path.exists(os.path.join(args.out, CHECKPOINT)):
        ap.error(f"--resume: no checkpoint at {os.path.join(args.out, CHECKPOINT)}")
    return args


def cpu_devices_flag(argv) -> None:
    """Ask XLA for one CPU device per core (``XLA_FLAGS``), unless ``--no-shard`` is
    given or the user set a device count. Must run before JAX starts its backends."""
    argv = sys.argv[1:] if argv is None else argv
    if "--no-shard" not in argv:
        request_cpu_devices()


WORKER = "JAXDMP_TRAIN_WORKER"  # set in the process that a multi-process run supervises


def main(argv=None) -> int:
    """The command: flags from ``argv`` (default ``sys.argv``); returns the exit code.

    A process of a multi-process run (``--num-processes`` > 1) runs the training in a
    child process and watches it (:func:`supervise`): JAX ends a process whose peer
    is lost by aborting it, and the parent turns that into exit 4 and one line that
    names the missing process."""
    try:
        if _num_processes(argv) > 1 and not os.environ.get(WORKER):
            return supervise(sys.argv[1:] if argv is None else list(argv))
        return _main(argv)
    except Failure as exc:
        print(f"jaxdmp-train: {exc}", file=sys.stderr)
        return exc.code
    except Terminated:  # before the training started: nothing to keep
        print("jaxdmp-train: terminated (SIGTERM) before the first generation; nothing "
              "was written", file=sys.stderr)
        return EXIT_TERMINATED


def _num_processes(argv) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    for i, a in enumerate(argv):
        value = a.split("=", 1)[1] if a.startswith("--num-processes=") else (
            argv[i + 1] if a == "--num-processes" and i + 1 < len(argv) else None)
        if value is not None:
            try:
                return int(value)
            except ValueError:
                return 1  # parse_args reports it
    return 1


def _die_with_parent() -> None:
    """In the supervised child (Linux): be killed when the supervising process dies, so
    that a killed process of the run is gone, not left running on its own."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


# what JAX's coordination service and collectives say when a peer is lost
_PEER_MARKERS = ("DEADLINE_EXCEEDED", "UNAVAILABLE", "heartbeat", "coordination service",
                 "Gloo", "gloo")


def supervise(argv: list[str]) -> int:
    """Run ``jaxdmp-train argv`` in a child process, passing its output through, and
    return its exit code; a child that JAX aborted (a peer process lost, or one that
    never arrived) ends with exit 4 and one line naming the missing process."""
    import re
    import signal
    import subprocess
    from collections import deque

    args = parse_args(argv)  # bad flags: exit 2 here, before a child starts
    env = dict(os.environ, **{WORKER: "1"})
    child = subprocess.Popen([sys.executable, "-m", "jaxdmp.cli", *argv], env=env,
                             stderr=subprocess.PIPE, text=True, errors="replace",
                             preexec_fn=_die_with_parent)
    tail: deque[str] = deque(maxlen=200)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the child handles Ctrl-C
    # and SIGTERM, which this process passes on to it
    before = signal.signal(signal.SIGTERM, lambda signum, frame: child.send_signal(signum))
    try:
        for line in child.stderr:
            sys.stderr.write(line)
            tail.append(line)
        code = child.wait()
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, before)
    text = "".join(tail)
    lost = code < 0 or any(m in text for m in _PEER_MARKERS)
    done = (0, EXIT_USAGE, EXIT_IO, EXIT_DISTRIBUTED, EXIT_INTERRUPTED, EXIT_TERMINATED)
    if code in done or not lost:
        return code
    others = [i for i in range(args.num_processes) if i != args.process_id]
    named = sorted({int(t) for t in re.findall(r"task:(\d+)", text)} & set(others))
    missing = named or others
    which = (f"process {missing[0]}" if len(missing) == 1 else
             f"one of processes {missing}")
    how = ("did not arrive" if "DEADLINE_EXCEEDED" in text and "heartbeat" not in text.lower()
           else "stopped responding")
    why = f"signal {-code}" if code < 0 else f"exit {code}"
    raise Failure(EXIT_DISTRIBUTED, f"process {args.process_id}: {which} of the run over "
                  f"{args.num_processes} processes {how} (JAX ended this process: {why}, "
                  f"within --peer-timeout {args.peer_timeout} s); continue the whole run "
                  "with --resume from process 0's checkpoint")


def _main(argv=None) -> int:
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


def _run(args, t_start: float) -> int:
    from jaxdmp.cache import enable_compilation_cache

    enable_compilation_cache()
    import jax

    if args.x64:  # before any array exists
        jax.config.update("jax_enable_x64", True)

    if args.num_processes > 1:  # before anything starts the backends (evosax's import does)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        _join(jax, args)

    from jaxdmp import checkpoint, optimize, outputs, strategies, tasks, training
    lead = jax.process_index() == 0  # the process that writes files
    mesh = _mesh(args)
    # Start loading the cached programs now: they load while the task is being built.
    keys = program_keys(args, mesh)
    loaded = training.load_programs(args.env, keys, mesh)

    kwargs = {} if args.init is None else {"init": args.init}
    if args.physics != "mjx":
        kwargs["physics"] = args.physics
    if args.feedback != "none":
        kwargs["feedback"] = args.feedback
    if args.randomize:
        kwargs["randomize"] = True
    try:
        task = tasks.make(args.env, **kwargs)
    except TypeError as exc:
        flag = next((f for f in ("physics", "feedback", "randomize") if f in str(exc)), None)
        if flag is None:
            raise
        what = dict(physics="physics backends", feedback="closed-loop gaits",
                    randomize="random conditions")[flag]
        print(f"jaxdmp-train: --env {args.env} has no {what} (it simulates no robot); "
              f"leave --{flag} out", file=sys.stderr)
        return 2
    except tasks.TaskFilesError as exc:
        raise Failure(EXIT_IO, f"--env {args.env}: {exc}") from None
    except ValueError as exc:
        print(f"jaxdmp-train: {exc}", file=sys.stderr)
        return 2
    if args.report == "champion" and task.criterion is None:
        print(f"jaxdmp-train: --report champion needs a task with a criterion, and --env "
              f"{args.env} has none; use --report mean or best", file=sys.stderr)
        return 2
    if args.x64:
        task = _float64(task)
    sigma = task.sigma if args.sigma is None else args.sigma
    n_params = optimize.n_params(task.x0)
    popsize = args.popsize or optimize.default_popsize(n_params)
    config = dict(env=args.env, popsize=popsize, sigma=sigma, seed=args.seed, n_params=n_params,
                  init=args.init, physics=args.physics, constants=optimize.DEFAULT_CONSTANTS,
                  stop_on=args.stop_on, x64=args.x64, optimizer=args.optimizer,
                  feedback=args.feedback, randomize=args.randomize)
    ck_path = os.path.join(args.out, CHECKPOINT)

    cache = training.ProgramCache(args.env, keys, loaded)
    if args.optimizer in strategies.EVEN_POPSIZE and popsize % 2:
        print(f"jaxdmp-train: --optimizer {args.optimizer} samples in antithetic pairs: the "
              f"default population ({popsize}) is odd; give an even --popsize", file=sys.stderr)
        return 2
    opt = training.optimizer(task, sigma=sigma, popsize=popsize, cache=cache,
                             name=args.optimizer)
    key = jax.random.key(args.seed)
    resume = None
    if args.resume:
        try:
            resume, saved = checkpoint.load(ck_path, optimize.init(opt, task.x0, key))
        except checkpoint.CheckpointError as exc:
            raise Failure(EXIT_IO, f"--resume: {exc}") from None
        saved.setdefault("optimizer", "cma_es")  # checkpoints from before the choices
        saved.setdefault("feedback", "none")
        saved.setdefault("randomize", False)
        if saved != config:
            print(f"jaxdmp-train: checkpoint was made with {saved}, not {config}", file=sys.stderr)
            return 2

    bar = _progress_bar(total=args.generations, initial=0 if resume is None else resume.generation,
               disable=args.no_progress or not lead, unit="gen", dynamic_ncols=True)
    last = [resume]  # the latest Progress: what an interrupted run writes
    startup = {}
    t_gen = [time.perf_counter()]

    def progress(g, m):
        now = time.perf_counter()
        if not startup:  # start-up: from main() to the end of the first generation
            startup.update(first_generation_s=now - t_start, first_generation_end_unix=time.time())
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
        result = training.train(task, generations=args.generations, key=key, opt=opt,
                                mesh=mesh, progress_fn=progress, checkpoint=keep,
                                resume=resume, cache=cache,
                                stop_on=() if args.stop_on == "none" else args.stop_on)
    except KeyboardInterrupt:
        stopped_by = "interrupted"
    except Terminated:
        stopped_by = "terminated"
    except jax.errors.JaxRuntimeError as exc:
        if jax.process_count() == 1:
            raise
        raise Failure(EXIT_DISTRIBUTED, _peer_lost(args, exc)) from None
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
                                  report=args.report)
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
    return 0


class _NoBar:
    """What the command uses without tqdm (the plot extra): a bar that shows nothing."""

    def update(self, n):
        pass

    def set_postfix(self, **_):
        pass

    def close(self):
        pass


def _progress_bar(**kwargs):
    """tqdm's progress bar, or :class:`_NoBar` without tqdm."""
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
    import fcntl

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
    from jaxdmp import checkpoint

    try:
        checkpoint.save(path, _local(progress), config)
    except OSError as exc:
        kept = ("no checkpoint was written before" if last_saved[0] is None else
                f"the checkpoint of generation {last_saved[0]} is kept")
        raise Failure(EXIT_IO, f"could not write {path} at generation {progress.generation} "
                      f"({exc.strerror or exc}); {kept}: free the space and run the same "
                      "command with --resume") from None
    last_saved[0] = progress.generation


def _join(jax, args) -> None:
    """``jax.distributed.initialize`` within ``--peer-timeout``; raises :class:`Failure`
    (exit 4) when the coordinator or a peer does not arrive in time."""
    try:
        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id,
                                   initialization_timeout=args.peer_timeout,
                                   heartbeat_timeout_seconds=args.peer_timeout)
    except Exception as exc:  # jax raises its runtime errors for a missing peer
        others = [i for i in range(args.num_processes) if i != args.process_id]
        raise Failure(EXIT_DISTRIBUTED, f"process {args.process_id}: the run over "
                      f"{args.num_processes} processes did not start within "
                      f"{args.peer_timeout} s: processes {others} or the coordinator "
                      f"{args.coordinator} did not arrive ({_first_line(exc)})") from None


def _peer_lost(args, exc) -> str:
    others = [i for i in range(args.num_processes) if i != args.process_id]
    return (f"process {args.process_id}: another process of the run (one of {others}) "
            f"stopped responding ({_first_line(exc)}); continue the whole run with "
            "--resume from process 0's checkpoint")


def _first_line(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__


def _float64(task):
    """``task`` with its initial parameters in float64 (the optimizer then runs in
    float64, and so does every DMP rollout of its candidates)."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    return dataclasses.replace(task, x0=jax.tree.map(lambda a: jnp.asarray(a, jnp.float64),
                                                      task.x0))


def _local(p):
    """A :class:`jaxdmp.training.Progress` with its state as this process's NumPy arrays."""
    from jaxdmp import optimize

    return p._replace(state=optimize.local(p.state))


def _mesh(args):
    """The devices a population is split over: every device (one per core on a CPU),
    but none for native physics in one process (its thread pool uses the cores). Over
    several processes, each process's devices simulate their shares on its pool."""
    import jax

    from jaxdmp import optimize

    if args.physics == "native" and jax.process_count() == 1:
        return None
    return None if args.no_shard or jax.device_count() == 1 else optimize.population_mesh()


def program_keys(args, mesh) -> dict:
    """What the generation's and the check's programs close over, from the flags alone
    (None: the task's default), so that they can load before the task exists."""
    devices = 1 if mesh is None else mesh.size
    check = dict(env=args.env, init=args.init, physics=args.physics, feedback=args.feedback,
                 randomize=args.randomize)
    return dict(generation=dict(check, popsize=args.popsize, sigma=args.sigma, devices=devices,
                                optimizer=args.optimizer),
                check=check)


if __name__ == "__main__":
    sys.exit(main())
