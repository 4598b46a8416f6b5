"""Small loops compiled as one kernel (jaxdmp.devices.request_small_loop_kernels).

MJX's constraint solver runs its line search (and, where no library call is inside,
its Newton iterations) as ``while`` loops; with the option that importing jaxdmp
sets, XLA compiles them as single kernels. The states must be those of XLA's default
execution, one kernel per operation and iteration: to float32 rounding, because a dot
inside a loop compiled as one kernel is XLA's own loop code, not a library call, and
sums in another order.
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
    import jaxdmp_envs  # noqa: F401  (asks for the loop option before JAX starts)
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


def _run(xla_flags: str) -> subprocess.Popen:
    env = dict(os.environ, XLA_FLAGS=xla_flags, JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-c", SCRIPT], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_mjx_solver_loops_run_as_one_kernel_with_the_same_states():
    count = "--xla_force_host_platform_device_count=1"
    runs = {"jaxdmp": _run(count),  # the option as importing jaxdmp_envs sets it
            "xla_default": _run(f"{count} --xla_backend_extra_options="
                                "xla_cpu_small_while_loop_byte_threshold=1024")}
    out = {}
    for name, proc in runs.items():
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, stderr[-2000:]
        out[name] = json.loads(stdout.strip().splitlines()[-1])
    assert out["jaxdmp"]["small_calls"] >= 1  # at least the line search: one kernel
    assert out["xla_default"]["small_calls"] == 0  # the user's setting wins
    assert out["jaxdmp"]["min_height"] < 0.06  # the ball reached the plane: contacts
    np.testing.assert_allclose(out["jaxdmp"]["qpos"], out["xla_default"]["qpos"],
                               rtol=0, atol=1e-5)  # the same physics, float32 rounding
