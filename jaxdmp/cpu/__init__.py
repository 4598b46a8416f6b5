"""Running on a CPU: one device per core, batches split over them, and the speed-ups
for vmapped physics that change how JAX lowers a physics step (opt-in, version-gated).

- :func:`request_cpu_devices`, :func:`shard_batch` (:mod:`jaxdmp.cpu.devices`);
- :func:`accelerate_cpu` (:mod:`jaxdmp.cpu.speedups`): small loops as one kernel, and
  inside :func:`scope` the fused dots and sums (:mod:`jaxdmp.cpu.fused`) and the
  small-matrix and sub-batched LAPACK kernels (:mod:`jaxdmp.cpu.lapack`).

Importing this package changes nothing in the process.
"""

from jaxdmp.cpu.devices import cpu_cores, request_cpu_devices, shard_batch
from jaxdmp.cpu.scoped import scope
from jaxdmp.cpu.speedups import Speedups, UntestedJaxWarning, accelerate_cpu

__all__ = ["Speedups", "UntestedJaxWarning", "accelerate_cpu", "cpu_cores",
           "request_cpu_devices", "scope", "shard_batch"]
