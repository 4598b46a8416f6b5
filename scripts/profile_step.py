"""Where an MJX population step spends its time on the CPU: a breakdown by stage.

    python scripts/profile_step.py --env walker --popsize 256 --out profile_step.json

For one environment and population, times (best of ``--repeats`` rounds that run every
variant in turn, after compiling)
``--steps`` physics steps of the whole population, vmapped in chunks of the task's
``EVAL_BATCH`` (32) as training does. The population is the task's initial gait plus noise (as in
``bench_rollouts.py``): each member starts where its training episode starts and follows
its DMP servo targets, each held for the environment's frame skip. Timed:

- ``full``: ``mjx.step`` with the tuned solver, lowered as XLA does (see ``--fused``);
- ``solver_1_1``: the same with 1 Newton iteration and 1 line-search step;
- ``no_constraints``: contacts and joint limits disabled (no constraint solve);
- ``kinematics``: the position stage alone (``mjx.fwd_position``: kinematics, CoM,
  inertia factorisation, collision), repeated without integrating;
- ``native``: C MuJoCo ``mujoco.rollout`` with one thread per core, same model, states
  and controls.

Each row gives steps/s and microseconds per step and per population member; the JSON
has the rows. The differences between rows attribute the step's time to the collision
and constraint solve, the smooth dynamics and the integrator.

``--loop-forms`` adds the full step with the solver's loops written other ways, each
giving the same states bit for bit (checked; the row's ``same_as_full``):

- ``ls_while``: the line search as a ``while_loop`` (MJX runs it as a fixed-length
  ``scan`` of ``cond``, which ``vmap`` turns into a select: all its iterations run);
- ``newton_scan``: the Newton iterations as that fixed-length ``scan`` instead of
  MJX's ``while_loop``;
- ``ls_unrolled``: the line search's ``scan`` unrolled.

``--chunks 8 16 64``: the full step in chunks of those sizes too.

``--fused``: the full step traced inside :func:`jaxdmp.cpu.scope`, as the
environments' episodes run it (row ``fused``): with :func:`jaxdmp.accelerate_cpu`'s
lowerings, its small dots and sums lower as XLA loop code instead of YNNPACK calls, and
its small Cholesky factorizations and triangular solves as unrolled XLA ops
(:mod:`jaxdmp.cpu.lapack`), so that the solver's loops run as single kernels; its
states agree with ``full`` to float rounding. ``full`` is ``mjx.step`` as MJX lowers
it. Beside it, each lowering's share: ``fused_dots`` with the dots' rule alone (the sums
as XLA lowers them), ``fused_sums`` with the sums' rule alone, and ``small_kernels``
with neither (only the small Cholesky and triangular-solve kernels). ``--dot-macs 12000``
adds the fused step with dots of up to 12,000 multiply-adds per member as loop code
(row ``fused_macs_12000``; the default bound is ``jaxdmp.cpu.fused.SMALL_DOT_MACS``).

``--minor-dots 12000``: the same, with those dots written batch-minor
(:func:`dot_batch_minor`: the contracted axes first and the batch axes last, so that
the broadcast product and its sum run along the population, the contiguous axis;
row ``fused_minor_12000``).

``--small-order N``: every row traced inside the scope (``fused`` and the rows beside
it) lowers Cholesky factorizations and triangular solves of order up to N to the
small-matrix kernels, instead of up to ``jaxdmp.cpu.lapack.SMALL_ORDER`` (12): 18 puts
the quadruped's factorizations in them too, so that with ``--dot-macs 12000`` its Newton
loop calls no library routine.

``--rolled-order N``: the fused step with factorizations and triangular solves of order
up to N as loops over their columns and rows (``fori_loop``, each step over the whole
matrix) instead of unrolled, so that the program stays small (row ``fused_rolled_N``;
18 covers the quadruped's).

``--lapack``: the ``fused`` step with jaxlib's LAPACK calls for its Cholesky
factorizations and triangular solves (row ``lapack``), instead of the small-matrix
kernels; its states agree to float rounding, not bit for bit.

``--sparse``: the full step, and the ``fused`` step, with MJX's sparse mass matrix
(``opt.jacobian`` sparse: the mass matrix factored along the kinematic tree, as C MuJoCo
factors it, instead of one dense Cholesky per member; rows ``sparse`` and
``sparse_fused``). The Newton solver's Hessian stays dense either way.

``--cg N``: the step with MuJoCo's other solver, conjugate gradients (CG; no Hessian and
no factorization in its loop), at most N iterations of the tuned line search's at most
8 steps: rows ``cg_N`` (XLA's lowering), ``cg_N_fused`` (as the episodes lower it) and
``native_cg_N`` (C MuJoCo with the same options). Its states are not the Newton
solver's.

``--warp``: MuJoCo Warp's step (``mujoco_warp``, ``pip install mujoco-warp``) on Warp's
CPU device, the whole population as its worlds, the servo targets set before each step
(row ``warp``).

Every row but ``kinematics`` has ``qpos_dev``: the median over the members of the
largest |qpos - qpos_ref| after the last step (rad and m), where ``qpos_ref`` is C
MuJoCo's with the model file's own solver options (the reference that the tuned model
is tested against).
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import contextlib
import functools
import inspect
import json
import os
import textwrap
import time

import bench_rollouts  # this folder's population benchmark: the same population
import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from jaxdmp_envs import quadruped, walker
from jaxdmp_envs import task as gait_tasks
from mujoco import mjx
from mujoco.mjx._src import solver

from jaxdmp.cpu import fused, lapack, scope

LOOP_FORMS = ("ls_while", "newton_scan", "ls_unrolled")
FUSED_PARTS = {"fused_dots": "dots", "fused_sums": "sums", "small_kernels": None}


def _model(env_name: str, variant: str) -> mujoco.MjModel:
    """The environment's model: tuned (``full``), or as ``variant`` changes it
    (``reference``: the file's own solver options; ``cg_N``: the CG solver with at most
    N iterations; ``sparse``: the sparse mass matrix)."""
    env_class = walker.Walker if env_name == "walker" else quadruped.Quadruped
    m = env_class(tuned=variant != "reference").mj_model
    if variant.startswith("cg_"):
        m.opt.solver = mujoco.mjtSolver.mjSOL_CG
        m.opt.iterations = int(variant.split("_")[1])
    if variant == "solver_1_1":
        m.opt.iterations, m.opt.ls_iterations = 1, 1
    if variant == "no_constraints":
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    if variant == "sparse":
        m.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
    return m


def _ls_while(cond_fun, body_fun, init_val, max_iter):
    def cond(c):
        return (c[0] < max_iter) & cond_fun(c[1])

    return jax.lax.while_loop(cond, lambda c: (c[0] + 1, body_fun(c[1])),
                              (jnp.asarray(0), init_val))[1]


def _ls_unrolled(cond_fun, body_fun, init_val, max_iter):
    def one(c, _):
        val, go = c
        nxt = jax.lax.cond(go, lambda v: (body_fun(v), True), lambda v: (v, False), val)
        return (nxt[0], nxt[1] & cond_fun(nxt[0])), None

    return jax.lax.scan(one, (init_val, cond_fun(init_val)), None, length=max_iter,
                        unroll=True)[0][0]


def solve_replacing(old: str, new: str):
    """MJX's ``solve`` from its own source with the text ``old`` replaced by ``new``,
    compiled in MJX's solver module's namespace (an error if MJX's source no longer
    has ``old``)."""
    src = textwrap.dedent(inspect.getsource(solver.solve))
    assert old in src, f"MJX's solve changed (no {old!r}): update this variant"
    namespace = dict(vars(solver))
    exec(compile(src.replace(old, new), solver.__file__, "exec"), namespace)
    return namespace["solve"]


def _newton_scan_solve():
    """MJX's ``solve`` with its Newton ``while_loop`` as the fixed-length scan of its
    line search (the same source, one call replaced)."""
    return solve_replacing("jax.lax.while_loop(cond, body, ctx)",
                           "_while_loop_scan(cond, body, ctx, m.opt.iterations)")


def _cholesky_rolled(a):
    """:func:`jaxdmp.cpu.lapack.cholesky` as a ``fori_loop`` over the n columns instead
    of unrolled: each step updates the whole n x n matrix (zeros outside the trailing
    block), so the program is small."""
    n = a.shape[-1]
    idx = jnp.arange(n)

    def body(j, carry):
        at, u = carry  # row j of at: column j of a; u: the factor's transpose
        r = jax.lax.dynamic_index_in_dim(at, j, axis=-2, keepdims=False)
        d = jnp.sqrt(jax.lax.dynamic_index_in_dim(r, j, axis=-1, keepdims=True))
        c = jnp.where(idx > j, r / d, jnp.zeros((), a.dtype))
        u = jax.lax.dynamic_update_index_in_dim(u, jnp.where(idx == j, d, c), j, axis=-2)
        return at - c[..., :, None] * c[..., None, :], u

    _, u = jax.lax.fori_loop(0, n, body, (jnp.swapaxes(a, -1, -2), jnp.zeros_like(a)))
    out = jnp.swapaxes(u, -1, -2)
    return jnp.where(jnp.all(jnp.isfinite(out), axis=(-2, -1), keepdims=True), out, jnp.nan)


def _triangular_solve_rolled(a, b, *, left_side, lower, transpose_a, conjugate_a,
                             unit_diagonal):
    """:func:`jaxdmp.cpu.lapack.triangular_solve` as a ``fori_loop`` over the rows."""
    a, b, lower = lapack.left_sided(a, b, left_side=left_side, lower=lower,
                                    transpose_a=transpose_a, conjugate_a=conjugate_a)
    m = a.shape[-1]
    idx = jnp.arange(m)

    def body(step, x):
        i = step if lower else m - 1 - step
        row = jax.lax.dynamic_index_in_dim(a, i, axis=-2, keepdims=False)
        coef = jnp.where((idx < i) if lower else (idx > i), row, jnp.zeros((), a.dtype))
        r = jax.lax.dynamic_index_in_dim(b, i, axis=-2, keepdims=False)
        r = r - jnp.sum(coef[..., :, None] * x, axis=-2)
        if not unit_diagonal:
            r = r / jax.lax.dynamic_index_in_dim(row, i, axis=-1, keepdims=True)
        return jax.lax.dynamic_update_index_in_dim(x, r, i, axis=-2)

    x = jax.lax.fori_loop(0, m, body, jnp.zeros_like(b))
    return x if left_side else jnp.swapaxes(x, -1, -2)


@contextlib.contextmanager
def _rolled_kernels(order: int):
    """Lower factorizations and solves of order up to ``order`` as the rolled loops
    above, and larger ones as LAPACK's calls (in place of the small-matrix kernels'
    bound, :data:`jaxdmp.cpu.lapack.SMALL_ORDER`)."""
    saved = lapack.SMALL_ORDER, dict(lapack._SMALL_IMPL)
    lapack.SMALL_ORDER = order
    lapack._SMALL_IMPL.update({lapack._linalg.cholesky_p: _cholesky_rolled,
                               lapack._linalg.triangular_solve_p: _triangular_solve_rolled})
    jax.clear_caches()
    try:
        with scope():
            yield
    finally:
        lapack.SMALL_ORDER = saved[0]
        lapack._SMALL_IMPL.clear()
        lapack._SMALL_IMPL.update(saved[1])
        jax.clear_caches()


def dot_batch_minor(lhs, rhs, dimension_numbers):
    """``lax.dot_general(lhs, rhs, dimension_numbers)`` as
    :func:`jaxdmp.cpu.fused.dot` writes it (a broadcast multiply and a sum), with the
    operands laid out (contracted, free, batch) instead of (batch, free, contracted):
    the sum runs over the leading axes, element-wise along the batch; the result is
    transposed back to (batch, lhs free, rhs free)."""
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    nb, nl, nr, nc = len(lb), len(lf), len(rf), len(lc)
    a = jnp.transpose(lhs, list(lc) + lf + list(lb))  # (C, Lf, B)
    b = jnp.transpose(rhs, list(rc) + rf + list(rb))  # (C, Rf, B)
    a = a.reshape(a.shape[:nc + nl] + (1,) * nr + a.shape[nc + nl:])  # (C, Lf, 1, B)
    b = b.reshape(b.shape[:nc] + (1,) * nl + b.shape[nc:])  # (C, 1, Rf, B)
    prod = a * b
    out = fused._sum(prod, tuple(range(nc))) if nc else prod  # (Lf, Rf, B)
    return jnp.transpose(out, list(range(nl + nr, nl + nr + nb)) + list(range(nl + nr)))


@contextlib.contextmanager
def loop_form(form: str | None):
    """Trace MJX's solver with its loops written as ``form`` (None: as MJX has them)."""
    if form == "lapack":
        with scope(), lapack.small_kernels(False):
            yield
        return
    if form == "fused":
        with scope():
            yield
        return
    if form is not None and form.startswith("fused_rolled_"):
        with _rolled_kernels(int(form.split("_")[-1])):
            yield
        return
    if form is not None and form.startswith(("fused_macs_", "fused_minor_")):
        # dots up to N multiply-adds as loop code, batch-major or batch-minor
        saved = fused.SMALL_DOT_MACS, fused.dot
        fused.SMALL_DOT_MACS = int(form.split("_")[-1])
        if form.startswith("fused_minor_"):
            fused.dot = dot_batch_minor
        jax.clear_caches()  # nothing lowered with another bound or form is reused
        try:
            with scope():
                yield
        finally:
            fused.SMALL_DOT_MACS, fused.dot = saved
            jax.clear_caches()
        return
    if form in FUSED_PARTS:
        choice = fused.library_ops() if form == "small_kernels" else fused.only(FUSED_PARTS[form])
        with scope(), choice:
            yield
        return
    saved = solver.solve, solver._while_loop_scan
    if form == "ls_while":
        solver._while_loop_scan = _ls_while
    elif form == "ls_unrolled":
        solver._while_loop_scan = _ls_unrolled
    elif form == "newton_scan":
        solver.solve = _newton_scan_solve()
    try:
        yield
    finally:
        solver.solve, solver._while_loop_scan = saved


def robot_of(robot):
    """The :class:`jaxdmp_envs.robot.Robot` ``robot`` names ("walker" or "quadruped"), or
    ``robot`` itself."""
    if isinstance(robot, str):
        return {"walker": walker.ROBOT, "quadruped": quadruped.ROBOT}[robot]
    return robot


def _population(env_name, popsize: int, steps: int):
    """(qpos0 (pop, nq), qvel0 (pop, nv), ctrl (pop, steps, nu)) float32, and
    ``mujoco.rollout``'s (initial states, controls) for them: the starts and
    per-physics-step servo targets of the task's initial gait plus noise, as
    ``bench_rollouts.py`` benchmarks them, for the robot ``env_name`` ("walker" or
    "quadruped", or a :class:`jaxdmp_envs.robot.Robot`)."""
    robot = robot_of(env_name)
    env = gait_tasks.plan_of(robot).env
    task = gait_tasks.gait_task(robot, t_max=-(-steps // env.n_frames) * float(env.dt),
                                physics="native")
    stage = task.cost.host
    w = bench_rollouts.population(task.x0, popsize)
    if task.cost.keyed:
        p = jax.vmap(stage.plan, in_axes=(0, None))(w, jax.random.key(0))
    else:
        p = jax.vmap(stage.plan)(w)
    p = jax.device_get(p)
    s0, ctrl = bench_rollouts.raw_inputs(env.mj_model, p, env.n_frames)
    ctrl = ctrl[:, :steps]
    return ((np.asarray(p.qpos0, np.float32), np.asarray(p.qvel0, np.float32),
             ctrl.astype(np.float32)), (s0, ctrl))


def _steps_fn(m: mujoco.MjModel, kinematics: bool, chunk: int, form=None):
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)
    stage = mjx.fwd_position if kinematics else mjx.step

    def one(q, qd, u):  # u: (steps, nu), one target per physics step
        d = d0.replace(qpos=q, qvel=qd)

        def body(d, u_t):
            if kinematics:  # move the pose a little, so no step is skipped
                d = stage(mx, d.replace(qpos=d.qpos + 1e-6))
                return d.replace(qpos=d.qpos + 1e-9 * jnp.sum(d.xpos)), None
            return stage(mx, d.replace(ctrl=u_t)), None

        d, _ = jax.lax.scan(body, d, u)
        return d.qpos

    fn = jax.jit(lambda q, qd, u: jax.lax.map(lambda a: one(*a), (q, qd, u),
                                               batch_size=chunk))
    if form is None:
        return fn
    compiled = None

    def traced(*args):  # trace and compile under the loop form, then run as compiled
        nonlocal compiled
        if compiled is None:
            with loop_form(form):
                compiled = fn.lower(*args).compile()
        return compiled(*args)

    return traced


def final_qpos(m: mujoco.MjModel, state: np.ndarray) -> np.ndarray:
    """The qpos (pop, nq) after the last step of ``mujoco.rollout``'s states (pop, steps,
    nstate) of the full physics (time, then qpos)."""
    return state[:, -1, 1:1 + m.nq]


def _warp_fn(m: mujoco.MjModel, q0: np.ndarray, qd0: np.ndarray, ctrl: np.ndarray):
    """A call that runs the population's steps with MuJoCo Warp on its CPU device, from
    (q0 (pop, nq), qd0 (pop, nv)) with the targets ``ctrl`` (pop, steps, nu), and
    returns the final qpos (pop, nq)."""
    try:
        import warp as wp
    except ImportError:
        raise SystemExit("--warp needs MuJoCo Warp: pip install mujoco-warp") from None
    wp.config.log_level = wp.LOG_WARNING  # no line per compiled module
    import mujoco_warp as mjw

    with wp.ScopedDevice("cpu"):
        mw = mjw.put_model(m)  # its solver stops at the tuned iterations, as MJX's does
        mw.opt.warn_overflow &= ~(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS)
        dw = mjw.put_data(m, mujoco.MjData(m), nworld=len(q0))

    def run():
        with wp.ScopedDevice("cpu"):
            dw.qpos.assign(q0)
            dw.qvel.assign(qd0)
            dw.qacc_warmstart.zero_()
            dw.time.zero_()
            for t in range(ctrl.shape[1]):
                dw.ctrl.assign(ctrl[:, t])
                mjw.step(mw, dw)
            wp.synchronize()
            return dw.qpos.numpy()

    return run


def profile(env_name: str, popsize: int, steps: int, repeats: int,
            loop_forms: bool = False, chunks=(), with_lapack: bool = False,
            with_fused: bool = False, dot_macs=(), rolled=(), cg=(),
            with_warp: bool = False, with_sparse: bool = False, minor_dots=()) -> list[dict]:
    rows = []
    chunk = gait_tasks.EVAL_BATCH
    cases = [(v, None, chunk) for v in ("full", "solver_1_1", "no_constraints", "kinematics")]
    cases += [(f"cg_{n}", form, chunk) for n in cg for form in (None, "fused")]
    cases += [("full", form, chunk) for form in (LOOP_FORMS if loop_forms else ())]
    cases += [("full", "lapack", chunk)] if with_lapack else []
    cases += [("full", form, chunk) for form in ("fused", *FUSED_PARTS)] if with_fused else []
    cases += [("full", f"fused_macs_{n}", chunk) for n in dot_macs]
    cases += [("full", f"fused_minor_{n}", chunk) for n in minor_dots]
    cases += [("full", f"fused_rolled_{n}", chunk) for n in rolled]
    cases += [("full", None, c) for c in chunks if c != chunk]
    cases += [("sparse", form, chunk) for form in (None, "fused")] if with_sparse else []
    inputs, (s0, ctrl64) = _population(env_name, popsize, steps)
    args = tuple(jnp.asarray(a) for a in inputs)
    runs = []  # (the row's name and chunk, the call, its final qpos (pop, nq))
    for variant, form, c in cases:
        m = _model(env_name, "full" if variant == "kinematics" else variant)
        fn = functools.partial(_steps_fn(m, variant == "kinematics", c, form), *args)
        if variant != "full":
            name = f"{variant}_{form}" if form else variant
        else:
            name = form or ("full" if c == chunk else f"full_chunk_{c}")
        fields = dict(variant=name, chunk=c)
        out = np.asarray(jax.block_until_ready(fn()))  # compile, warm up
        if variant == "full" and (form is not None or c != chunk):
            fields["same_as_full"] = bool(np.array_equal(out, runs[0][2]))
        runs.append((fields, fn, out))
    threads = os.cpu_count() or 1
    for variant in ["full", *(f"cg_{n}" for n in cg)]:  # C MuJoCo's rows, after MJX's
        m = _model(env_name, variant)
        fn = functools.partial(mujoco.rollout.rollout, m,
                               [mujoco.MjData(m) for _ in range(threads)], s0, ctrl64)
        name = "native" if variant == "full" else f"native_{variant}"
        runs.append((dict(variant=name), fn, final_qpos(m, fn()[0])))
    if with_warp:
        fn = _warp_fn(_model(env_name, "full"), *inputs)
        runs.append((dict(variant="warp"), fn, fn()))
    ref = _model(env_name, "reference")
    ref_qpos = final_qpos(ref, mujoco.rollout.rollout(
        ref, [mujoco.MjData(ref) for _ in range(threads)], s0, ctrl64)[0])
    best = [np.inf] * len(runs)
    for _ in range(repeats):  # in turn, so that a slow spell falls on every variant alike
        for i, (_, fn, _) in enumerate(runs):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[i] = min(best[i], time.perf_counter() - t0)
    for (fields, _, out), t in zip(runs, best, strict=True):
        row = dict(env=env_name, **fields, popsize=popsize, steps=steps,
                   steps_per_s=popsize * steps / t, us_per_step=1e6 * t / (popsize * steps))
        if row["variant"] != "kinematics":
            row["qpos_dev"] = float(np.median(np.max(np.abs(out - ref_qpos), axis=-1)))
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=["walker", "quadruped"])
    ap.add_argument("--popsize", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--loop-forms", action="store_true",
                    help="also time the solver's loops written other ways (same states)")
    ap.add_argument("--chunks", type=int, nargs="*", default=[],
                    help="also time the full step vmapped in chunks of these sizes")
    ap.add_argument("--lapack", action="store_true",
                    help="also time the full step with jaxlib's LAPACK kernels")
    ap.add_argument("--fused", action="store_true",
                    help="also time the full step as the episodes lower it (jaxdmp.cpu.fused), "
                         "and with each of its rules alone")
    ap.add_argument("--dot-macs", type=int, nargs="*", default=[],
                    help="also time the fused step with dots of up to each of these many "
                         "multiply-adds per member as loop code (rows fused_macs_N)")
    ap.add_argument("--minor-dots", type=int, nargs="*", default=[],
                    help="also time the fused step with dots of up to each of these many "
                         "multiply-adds per member as batch-minor loop code (rows "
                         "fused_minor_N)")
    ap.add_argument("--rolled-order", type=int, nargs="*", default=[],
                    help="also time the fused step with factorizations and solves of order "
                         "up to each N as rolled loops (rows fused_rolled_N)")
    ap.add_argument("--small-order", type=int, default=None, metavar="N",
                    help="lower factorizations and solves of order up to N to the small-"
                         f"matrix kernels in the scoped rows (default {lapack.SMALL_ORDER})")
    ap.add_argument("--cg", type=int, nargs="*", default=[], metavar="N",
                    help="also time the step with the CG solver of at most N iterations, "
                         "on MJX (both lowerings) and in C MuJoCo (rows cg_N)")
    ap.add_argument("--warp", action="store_true",
                    help="also time MuJoCo Warp's step on its CPU device (pip install "
                         "mujoco-warp)")
    ap.add_argument("--sparse", action="store_true",
                    help="also time the step with MJX's sparse mass matrix (rows sparse, "
                         "sparse_fused)")
    ap.add_argument("--out", default="profile_step.json")
    args = ap.parse_args(argv)
    if args.small_order is not None:
        if args.small_order < 1:
            ap.error(f"--small-order must be at least 1; got {args.small_order}")
        lapack.SMALL_ORDER = args.small_order
    if any(n < 1 for n in args.rolled_order):
        ap.error(f"--rolled-order must be at least 1; got {args.rolled_order}")
    if any(n < 1 for n in args.cg):
        ap.error(f"--cg must be at least 1; got {args.cg}")
    rows = profile(args.env, args.popsize, args.steps, args.repeats, args.loop_forms,
                   args.chunks, args.lapack, args.fused, args.dot_macs,
                   args.rolled_order, args.cg, args.warp, args.sparse, args.minor_dots)
    full = rows[0]["us_per_step"]
    print(f"{args.env}, population {args.popsize}, {args.steps} steps, one CPU device")
    print("variant          steps/s   us/step   share of full   same states   qpos_dev")
    for r in rows:
        same = {True: "yes", False: "NO"}.get(r.get("same_as_full"), "")
        dev = f"{r['qpos_dev']:.1e}" if "qpos_dev" in r else ""
        print(f"{r['variant']:15s} {r['steps_per_s']:9.0f} {r['us_per_step']:8.2f} "
              f"{r['us_per_step'] / full:8.2f}        {same:11s}   {dev}")
    with open(args.out, "w") as f:
        json.dump(dict(rows=rows, small_order=lapack.SMALL_ORDER,
                       dot_macs=fused.SMALL_DOT_MACS), f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
