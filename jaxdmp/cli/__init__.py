"""``jaxdmp-train``, the training command (:mod:`~jaxdmp.cli.command`): flags in,
files out (:mod:`~jaxdmp.cli.outputs`), its program cache (:mod:`~jaxdmp.cli.programs`,
:mod:`~jaxdmp.cli.cache`), its failures and exit codes (:mod:`~jaxdmp.cli.failures`),
and runs over several processes (:mod:`~jaxdmp.cli.distributed`)."""

from jaxdmp.cli.command import CHECKPOINT, LOCK, cpu_devices_flag, entry, main, parse_args, program_keys
from jaxdmp.cli.distributed import WORKER
from jaxdmp.cli.failures import (
    EXIT_DISTRIBUTED,
    EXIT_INTERRUPTED,
    EXIT_IO,
    EXIT_TERMINATED,
    EXIT_USAGE,
    Failure,
    Terminated,
)

__all__ = ["CHECKPOINT", "EXIT_DISTRIBUTED", "EXIT_INTERRUPTED", "EXIT_IO", "EXIT_TERMINATED",
           "EXIT_USAGE", "LOCK", "WORKER", "Failure", "Terminated", "cpu_devices_flag", "entry", "main",
           "parse_args", "program_keys"]
