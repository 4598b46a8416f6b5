"""One training run over several processes (``jax.distributed``): joining, and
supervising each process so that a lost peer ends in one line and exit 4.

JAX's coordination service ends a process whose peer is lost by aborting it (SIGABRT,
with a C++ stack trace), where no Python code can catch it. So each process of a
multi-process run runs the training in a child process and watches it
(:func:`supervise`)."""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
from collections import deque

from jaxdmp.cli.failures import (
    EXIT_DISTRIBUTED,
    EXIT_INTERRUPTED,
    EXIT_IO,
    EXIT_TERMINATED,
    EXIT_USAGE,
    Failure,
)

WORKER = "JAXDMP_TRAIN_WORKER"  # set in the process that a multi-process run supervises
# what JAX's coordination service and collectives say when a peer is lost
_PEER_MARKERS = ("DEADLINE_EXCEEDED", "UNAVAILABLE", "heartbeat", "coordination service",
                 "Gloo", "gloo")


def num_processes(argv: list[str]) -> int:
    """``--num-processes`` as given in ``argv`` (1 when absent or not a number: the
    flag parser then reports it)."""
    for i, a in enumerate(argv):
        value = a.split("=", 1)[1] if a.startswith("--num-processes=") else (
            argv[i + 1] if a == "--num-processes" and i + 1 < len(argv) else None)
        if value is not None:
            try:
                return int(value)
            except ValueError:
                return 1
    return 1


def supervised() -> bool:
    """Whether this process is the supervised child of a multi-process run's process."""
    return bool(os.environ.get(WORKER))


def _die_with_parent() -> None:
    """In the supervised child (Linux): be killed when the supervising process dies, so
    that a killed process of the run is gone, not left running on its own."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def supervise(argv: list[str], args) -> int:
    """Run ``jaxdmp-train argv`` (parsed: ``args``) in a child process, passing its
    output through, and return its exit code; a child that JAX aborted (a peer process
    lost, or one that never arrived) ends with exit 4 and one line naming the missing
    process. SIGTERM is passed on to the child, which handles it as Ctrl-C."""
    env = dict(os.environ, **{WORKER: "1"})
    child = subprocess.Popen([sys.executable, "-m", "jaxdmp.cli", *argv], env=env,
                             stderr=subprocess.PIPE, text=True, errors="replace",
                             preexec_fn=_die_with_parent)
    tail: deque[str] = deque(maxlen=200)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the child handles Ctrl-C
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


def join(jax, args) -> None:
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
                      f"{args.coordinator} did not arrive ({first_line(exc)})") from None


def peer_lost(args, exc) -> str:
    """The one line for a peer that stopped responding mid-run."""
    others = [i for i in range(args.num_processes) if i != args.process_id]
    return (f"process {args.process_id}: another process of the run (one of {others}) "
            f"stopped responding ({first_line(exc)}); continue the whole run with "
            "--resume from process 0's checkpoint")


def first_line(exc) -> str:
    """An exception's first line (at most 300 characters)."""
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__
