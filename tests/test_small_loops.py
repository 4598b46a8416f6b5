"""Small loops compiled as one kernel (jaxdmp.accelerate_cpu's ``small_loops``).

MJX's constraint solver runs its line search (and, where no library call is inside,
its Newton iterations) as ``while`` loops; with the option that
:func:`jaxdmp.accelerate_cpu` sets, XLA compiles them as single kernels. The states
must be those of XLA's default execution, one kernel per operation and iteration: to
float32 rounding, because a dot inside a loop compiled as one kernel is XLA's own loop
code, not a library call, and sums in another order.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("mujoco.mjx")

# A ball dropped and thrown onto a plane: contacts every step after the first few,
# so the solver's loops run; the smallest MJX model that compiles them (seconds).
SCRIPT = textwrap.dedent('''
    import json
    import os, sys
    import jaxdmp
    if sys.argv[1] == "on":
        assert jaxdmp.accelerate_cpu(fused=False, lapack=False).enabled == ("small_loops",)
    import jax, jax.numpy as jnp, mujoco, numpy as np
    from mujoco import mjx
    XML = """<mujoco><option timestep="0.005"/><worldbody>
      <geom type="plane" size="5 5 0.1"/>
      <body pos="0 0 0.3"><freejoint/><geom type="sphere" size="0.05" mass="1"/></body>
    </worldbody></mujoco>"""
    mx = mjx.put_model(mujoco.MjModel.from_xml_string(XML))
    d0 = mjx.make_data(mx)

    def episode(qvel):
        return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None),
                            d0.replace(qvel=qvel), None, length=60)[0].qpos

    qvel = jnp.asarray(np.random.default_rng(0).normal(size=(8, 6)), jnp.float32)
    compiled = jax.jit(jax.vmap(episode)).lower(qvel).compile()
    qpos = np.asarray(compiled(qvel))
    print(json.dumps(dict(small_calls=compiled.as_text().count("xla_cpu_small_call"),
                          min_height=float(qpos[:, 2].min()),
                          qpos=qpos.astype(np.float64).tolist())))
''')


def _run(mode: str) -> subprocess.Popen:
    """The script with the small-loop option asked for ("on") or not ("off")."""
    env = {k: v for k, v in os.environ.items() if k != "JAXDMP_CPU_SPEEDUPS"}
    env.update(XLA_FLAGS="--xla_force_host_platform_device_count=1", JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-c", SCRIPT, mode], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_mjx_solver_loops_run_as_one_kernel_with_the_same_states():
    runs = {"on": _run("on"), "xla_default": _run("off")}
    out = {}
    for name, proc in runs.items():
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, stderr[-2000:]
        out[name] = json.loads(stdout.strip().splitlines()[-1])
    assert out["on"]["small_calls"] >= 1  # at least the line search: one kernel
    assert out["xla_default"]["small_calls"] == 0  # importing jaxdmp asks for nothing
    assert out["on"]["min_height"] < 0.06  # the ball reached the plane: contacts
    np.testing.assert_allclose(out["on"]["qpos"], out["xla_default"]["qpos"],
                               rtol=0, atol=1e-5)  # the same physics, float32 rounding
