"""Importing the packages changes nothing in the process; the CPU speed-ups are one
explicit call, gated on the JAX versions they were tested on; and the package's
modules import each other in one direction only."""

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# What a process looks like: its environment, JAX's lowering tables for the primitives
# the speed-ups replace, XLA's flags, MuJoCo's GL setting and matplotlib's backend.
SNAPSHOT = textwrap.dedent("""
    import json, os, sys
    def snapshot():
        from jax._src.interpreters import mlir
        from jax._src.lax import lax, linalg
        prims = (lax.dot_general_p, lax.reduce_sum_p, linalg.cholesky_p,
                 linalg.triangular_solve_p)
        rules = {str(p): [repr(getattr(mlir._platform_specific_lowerings["cpu"].get(p),
                                       "rule", None)),
                          repr(getattr(mlir._lowerings.get(p), "rule", None))]
                 for p in prims}
        from jax._src import xla_bridge
        backend = (sys.modules["matplotlib"].get_backend()
                   if "matplotlib" in sys.modules else None)
        # started backends would freeze XLA_FLAGS: no device count or speed-up after
        return dict(environ=dict(os.environ), rules=rules, backend=backend,
                    started=bool(xla_bridge.backends_are_initialized()))
""")


def _python(code: str, **env) -> str:
    base = {k: v for k, v in os.environ.items() if k != "JAXDMP_CPU_SPEEDUPS"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(base, **env), timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.strip().splitlines()[-1]


def test_importing_jaxdmp_and_jaxdmp_envs_changes_nothing():
    code = SNAPSHOT + textwrap.dedent("""
        import jax, matplotlib
        import mujoco  # what MuJoCo's own import does (under MUJOCO_GL=egl: PyOpenGL's platform)
        before = snapshot()
        import jaxdmp, jaxdmp_envs, jaxdmp.cli, jaxdmp.cli.outputs, jaxdmp_envs.walker
        import jaxdmp.tasks.toy, jaxdmp.tasks.viapoint, jaxdmp.es.strategies, jaxdmp.training
        import jaxdmp_envs.quadruped, jaxdmp_envs.robustness, jaxdmp_envs.native
        after = snapshot()
        print(json.dumps(dict(same=before == after, before=before, after=after)))
    """)
    for gl in ("", "egl"):  # MUJOCO_GL unset, and set by the user
        env = {"MUJOCO_GL": gl} if gl else {}
        if not gl:
            env["MUJOCO_GL"] = ""  # removed below
        out = json.loads(_python(code.replace("import jax, matplotlib",
                                              "import jax, matplotlib\n"
                                              + ("" if gl else "os.environ.pop('MUJOCO_GL')")),
                                 XLA_FLAGS="--xla_force_host_platform_device_count=1", **env))
        assert out["after"]["environ"].get("MUJOCO_GL") == (gl or None)
        b, a = out["before"]["environ"], out["after"]["environ"]
        assert out["same"], ({k: (b.get(k), a.get(k)) for k in set(a) | set(b)
                              if a.get(k) != b.get(k)},
                             {k: (out["before"][k], out["after"][k])
                              for k in ("rules", "backend", "started")
                              if out["before"][k] != out["after"][k]})


def test_writing_the_outputs_leaves_matplotlibs_backend_as_it_was(tmp_path):
    code = textwrap.dedent(f"""
        import matplotlib
        matplotlib.use("svg")
        import jax, jax.numpy as jnp, jaxdmp
        from jaxdmp import tasks
        from jaxdmp.cli import outputs
        task = tasks.make("viapoint")
        r = jaxdmp.train(task, generations=2, popsize=6, key=jax.random.key(0))
        outputs.write_outputs({str(tmp_path)!r}, task, r, dict(env="viapoint", popsize=6,
                              init=None))
        print(matplotlib.get_backend())
    """)
    assert _python(code) == "svg"
    assert (tmp_path / "viapoint.png").exists() and (tmp_path / "learning_curve.png").exists()


def test_accelerate_cpu_says_what_it_enabled_and_the_lowerings_apply_inside_the_scope():
    """In a fresh process: the three speed-ups on, the lowering rules replaced, and a
    dot of the physics step's size lowered as XLA loop code inside the scope only."""
    code = SNAPSHOT + textwrap.dedent("""
        import jax, jax.numpy as jnp, jaxdmp
        from jaxdmp.cpu import scope
        before = snapshot()
        report = jaxdmp.accelerate_cpu()
        again = jaxdmp.accelerate_cpu()
        after = snapshot()
        f = jax.vmap(lambda a, b: a @ b)
        def scoped(a, b):
            with scope():
                return f(a, b)
        a = jnp.ones((128, 7, 12)); b = jnp.ones((128, 12, 7))
        outside = jax.jit(f).lower(a, b).compile().as_text().count("__ynn_fusion")
        inside = jax.jit(scoped).lower(a, b).compile().as_text().count("__ynn_fusion")
        print(json.dumps(dict(enabled=report.enabled, skipped=report.skipped,
                              again=again.enabled, flags=os.environ["XLA_FLAGS"],
                              rules=[before["rules"][k] != after["rules"][k]
                                     for k in before["rules"]],
                              outside=outside, inside=inside)))
    """)
    out = json.loads(_python(code, XLA_FLAGS="--xla_force_host_platform_device_count=1"))
    assert out["enabled"] == out["again"] == ["small_loops", "fused", "lapack"]
    assert out["skipped"] == {}
    assert "xla_cpu_small_while_loop_byte_threshold=1000000" in out["flags"]
    assert all(out["rules"])  # dot_general, reduce_sum, cholesky, triangular_solve
    assert out["outside"] >= 1 and out["inside"] == 0


def test_the_switch_in_the_environment_turns_every_speed_up_off():
    code = SNAPSHOT + textwrap.dedent("""
        import jaxdmp
        before = snapshot()
        report = jaxdmp.accelerate_cpu()
        print(json.dumps(dict(enabled=report.enabled, skipped=report.skipped,
                              same=before == snapshot())))
    """)
    out = json.loads(_python(code, JAXDMP_CPU_SPEEDUPS="off"))
    assert out["enabled"] == [] and out["same"]
    assert out["skipped"] == {n: "JAXDMP_CPU_SPEEDUPS=off"
                              for n in ("small_loops", "fused", "lapack")}


def test_an_untested_jax_gets_one_warning_and_unpatched_results():
    """A JAX version outside the tested ones: accelerate_cpu warns once, enables
    nothing, and a physics-sized Cholesky in the scope lowers (and computes) as jaxlib
    does: bit for bit the result without the call."""
    code = SNAPSHOT + textwrap.dedent("""
        import warnings
        import jax, jax.numpy as jnp, numpy as np, jaxdmp
        from jaxdmp.cpu import scope, speedups
        speedups.versions = lambda: {"jax": "0.99.0", "jaxlib": "0.99.0"}
        before = snapshot()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            report = jaxdmp.accelerate_cpu()
            jaxdmp.accelerate_cpu()
        same = before == snapshot()
        def chol(a):
            with scope():
                return jnp.linalg.cholesky(a)
        x = jax.random.normal(jax.random.key(0), (64, 7, 7))
        a = x @ jnp.swapaxes(x, -1, -2) + 7 * jnp.eye(7)
        scoped = np.asarray(jax.jit(chol)(a))
        plain = np.asarray(jax.jit(jnp.linalg.cholesky)(a))
        print(json.dumps(dict(
            enabled=report.enabled, skipped=report.skipped, same=same,
            warnings=[f"{w.category.__name__}: {w.message}" for w in caught],
            equal=bool(np.array_equal(scoped, plain)))))
    """)
    out = json.loads(_python(code))
    assert out["enabled"] == [] and out["same"] and out["equal"]
    assert len(out["warnings"]) == 1
    assert out["warnings"][0].startswith("UntestedJaxWarning")
    assert "jax 0.99.0" in out["warnings"][0] and "0.10.2" in out["warnings"][0]
    assert set(out["skipped"].values()) == {
        "jax 0.99.0 and jaxlib 0.99.0 is not a tested version (jax 0.10.2, jaxlib 0.10.2)"}


def _modules(package: Path, name: str) -> dict[str, Path]:
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(package).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join((name,) + parts)] = path
    return out


def _imports(path: Path, module: str, known: set[str]) -> set[str]:
    """The known modules that ``module``'s top level imports (function bodies and
    ``TYPE_CHECKING`` blocks excluded)."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n and n != module and not module.startswith(n + "."):  # not its own package
                found.add(n)
    return found


def test_no_module_imports_a_module_that_imports_it_back():
    """The top-level imports of jaxdmp and jaxdmp_envs form no cycle (a package's
    ``__init__`` counts as the package; a module's own packages, which Python imports
    before it, are not counted as its imports)."""
    mods = _modules(ROOT / "jaxdmp", "jaxdmp") | _modules(ROOT / "envs", "jaxdmp_envs")
    graph = {m: _imports(p, m, set(mods)) for m, p in mods.items()}
    cycles = []

    def visit(m, path, done):
        for n in sorted(graph[m]):
            if n in path:
                cycles.append(path[path.index(n):] + [n])
            elif n not in done:
                done.add(n)
                visit(n, path + [n], done)

    for m in sorted(graph):
        visit(m, [m], {m})
    assert not cycles, cycles[:5]


def test_every_module_imports_first():
    """Each module of both packages imports first, the packages' other modules not
    loaded yet, as ``python -c "import jaxdmp.X"`` would: no import order in which a
    cycle leaves a name undefined (one interpreter, the packages unloaded each time)."""
    mods = sorted(m for m in _modules(ROOT / "jaxdmp", "jaxdmp") | _modules(ROOT / "envs", "jaxdmp_envs")
                  if not m.endswith(".__main__"))  # running the command is not importing it
    code = textwrap.dedent(f"""
        import importlib, sys
        failed = []
        for name in {mods!r}:
            for m in [m for m in sys.modules if m.split(".")[0] in ("jaxdmp", "jaxdmp_envs")]:
                del sys.modules[m]
            try:
                importlib.import_module(name)
            except Exception as exc:
                failed.append(f"{{name}}: {{type(exc).__name__}}: {{exc}}")
        print(failed)
    """)
    assert _python(code) == "[]"
