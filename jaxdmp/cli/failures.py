"""How the training command ends when something goes wrong: its exit codes, the
:class:`Failure` that carries one with its one line, and SIGTERM as an exception."""

from __future__ import annotations

import signal

EXIT_USAGE, EXIT_IO, EXIT_DISTRIBUTED, EXIT_INTERRUPTED, EXIT_TERMINATED = 2, 3, 4, 130, 143
EPILOG = ("exit codes: 0 done, 2 usage error, 3 input/output error (output folder, disk, "
          "checkpoint, model file), 4 distributed failure (a peer process missing or dead), "
          "130 interrupted by Ctrl-C, 143 terminated by SIGTERM (checkpoint written)")


class Failure(Exception):
    """A failure at the command's boundary: ``code`` is the exit code, the message the
    one line the user sees."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM (:func:`on_sigterm`): a ``BaseException``,
    like ``KeyboardInterrupt``, so that no ``except Exception`` on the way swallows it."""


def on_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, so that a run stopped
    by a scheduler ends as one stopped by Ctrl-C: checkpoint written, exit 143."""

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)
