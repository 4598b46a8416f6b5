"""The rollout benchmark runs end to end on a tiny setting and writes its JSON (speed
itself is measured by running the script, never by tests)."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from jaxdmp_envs import walker

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_rollouts.py"


@pytest.mark.slow
def test_bench_rollouts_writes_rows_and_the_ratio(tmp_path):
    out = tmp_path / "bench.json"
    # one population size (each size and backend is a compile): the one the ratios read
    cmd = [sys.executable, str(SCRIPT), "--out", str(out), "--pops", "256", "--seconds",
           "0.05", "--repeats", "1", "--envs", "walker", "--library-ops"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    r = json.loads(out.read_text())
    assert [(row["popsize"], row["backend"]) for row in r["rows"]] == [
        (256, b) for b in ("mjx", "mjx_library", "native_full", "native")]
    by = {(row["popsize"], row["backend"]): row for row in r["rows"]}
    assert r["ratio_vs_native"] == r["ratio_vs_native_walker"] == by[256, "mjx"]["ratio"]
    assert (r["native_backend_ratio"] == r["native_backend_ratio_walker"]
            == by[256, "native_full"]["ratio"])
    for row in r["rows"]:  # each backend against the raw rollout of its own controls
        assert row["ratio"] == pytest.approx(row["steps_per_s"] / row["raw_steps_per_s"])
        assert row["physics_steps"] == 10  # 0.05 s of 5 ms steps
    # the two rows of a population size time the same raw rollout
    assert by[256, "mjx"]["raw_steps_per_s"] == by[256, "native"]["raw_steps_per_s"]
    assert by[256, "mjx_library"]["raw_steps_per_s"] == by[256, "mjx"]["raw_steps_per_s"]


def test_bench_rollouts_reports_each_robots_ratios(script):
    """``ratio_vs_native_<robot>`` for every robot of the run, ``ratio_vs_native`` for the
    walker (or the first robot without it); None where population 256 was not run."""
    bench = script("bench_rollouts")
    rows = [dict(env=e, popsize=p, backend=b, ratio=r)
            for e, p, b, r in (("walker", 256, "mjx", 0.8), ("walker", 256, "native_full", 0.9),
                               ("quadruped", 256, "mjx", 0.3),
                               ("quadruped", 256, "native_full", 1.0),
                               ("dog", 64, "mjx", 0.5), ("dog", 256, "mjx", 0.4))]
    out = bench.ratio_keys(rows, ["walker", "quadruped", "dog"], "walker")
    assert out == dict(ratio_vs_native=0.8, native_backend_ratio=0.9,
                       ratio_vs_native_walker=0.8, native_backend_ratio_walker=0.9,
                       ratio_vs_native_quadruped=0.3, native_backend_ratio_quadruped=1.0,
                       ratio_vs_native_dog=0.4, native_backend_ratio_dog=None)
    assert bench.ratio_keys(rows[-2:], ["dog"], "dog")["ratio_vs_native"] == 0.4


def test_end_to_end_keeps_each_backends_fastest_repeat(script):
    e2e = script("bench_end_to_end")
    runs = [dict(criterion_rollouts=60, criterion_wall_s=t) for t in (6.2, 3.9, 4.4)]
    assert e2e.fastest(runs) == dict(criterion_rollouts=60, criterion_wall_s=3.9,
                                     repeats_wall_s=[6.2, 3.9, 4.4])
    never = [dict(criterion_rollouts=None, criterion_wall_s=None)] * 2
    assert e2e.fastest(never)["criterion_wall_s"] is None
    with pytest.raises(AssertionError, match="rollouts"):  # a repeat is the same run
        e2e.fastest([runs[0], dict(criterion_rollouts=72, criterion_wall_s=1.0)])
    rows = [dict(env="walker", seed=s, native=dict(criterion_wall_s=n),
                 sequential=dict(criterion_wall_s=q)) for s, n, q in ((0, 1.0, 3.0), (1, 2.0, 2.0))]
    assert e2e.speedup(rows, "walker", "native") == pytest.approx(2.0)


def test_end_to_end_reads_a_history_with_unchecked_generations(script, tmp_path):
    """A generation whose parameters were not checked leaves ``criterion_passed`` empty
    in ``history.csv``; the benchmark still reads the first generation's wall time."""
    e2e = script("bench_end_to_end")
    from jaxdmp.cli import outputs

    history = tmp_path / "history.csv"
    head = ",".join(outputs.HISTORY_HEADER)
    n = len(outputs.HISTORY_HEADER)
    rows = [["1"] * (n - 1) + ["1.25"], ["2"] * (n - 2) + ["", "2.5"]]
    history.write_text("\n".join([head] + [",".join(r) for r in rows]) + "\n")
    assert e2e.first_generation_wall(str(history)) == 1.25


def test_the_sequential_loop_scores_as_the_task(script):
    """The end-to-end benchmark's sequential loop reads the walker's description: its
    one-``mj_step``-at-a-time episode of the start gait gets the native task's cost and
    criterion, from rest and from each pushed start. (The task's functions run compiled:
    op by op, XLA rounds the metrics differently, enough to move a touchdown.)"""
    e2e = script("bench_end_to_end")
    x0, evaluate, criterion = e2e.sequential_task("walker")
    task = walker.make_task(physics="native")
    m = jax.device_get(jax.jit(task.metrics)(task.x0))  # compiled, as training runs it
    np.testing.assert_array_equal(x0, np.asarray(task.x0))
    j, ok = evaluate(x0)
    assert j == pytest.approx(float(m["cost"]), abs=1e-5) and ok == bool(m["walks"])
    pushed = [evaluate(x0, v)[1] for v in np.linspace(-walker.PUSH, walker.PUSH, 4)]
    assert np.mean(pushed) == pytest.approx(float(m["walks_pushed_fraction"]))
    assert criterion(x0) == bool(task.criterion(m))


@pytest.mark.slow
def test_the_gpu_check_runs_on_the_cpu(tmp_path):
    """``scripts/gpu_check.py`` runs end to end on the CPU at tiny sizes, so that it runs
    the first time it gets a GPU: each part's row, the device and the ratio."""
    out = tmp_path / "gpu.json"
    cmd = [sys.executable, str(SCRIPT.with_name("gpu_check.py")), "--tiny", "--robots",
           "walker", "--repeats", "1", "--out", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    r = json.loads(out.read_text())
    assert r["platform"] == "cpu" and r["seconds"] == 0.05
    (mjx,), (train,), (nat,) = r["throughput"], r["training"], r["native"]
    assert mjx["popsize"] == 8 and mjx["batch_size"] is None and mjx["steps_per_s"] > 0
    assert mjx["physics_steps_per_episode"] == 10  # 0.05 s of 5 ms steps
    assert train["env"] == "walker" and train["popsize"] == 16 and train["generations"] == 1
    assert nat["backend"] == "native" and nat["steps_per_s"] > 0
    assert r["mjx_over_native"]["walker"] == pytest.approx(mjx["steps_per_s"] / nat["steps_per_s"])


@pytest.fixture(scope="module")
def profile_step(script):
    """``scripts/profile_step.py`` (it imports bench_rollouts from its folder), and a
    walker population of 4 members over 6 physics steps: (MJX's inputs, C MuJoCo's)."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        ps = script("profile_step")
    finally:
        sys.path.remove(str(SCRIPT.parent))
    return ps, ps._population("walker", 4, 6)


def _c_final_qpos(ps, m, s0, ctrl):
    import mujoco
    import mujoco.rollout

    return ps.final_qpos(m, mujoco.rollout.rollout(m, mujoco.MjData(m), s0, ctrl)[0])


def test_the_step_profiles_cg_rows_run_mujocos_cg_solver(profile_step):
    """``profile_step.py --cg N``: MJX's step with the CG solver of at most N iterations
    (and the tuned line search) follows C MuJoCo's with the same options, not the Newton
    solver's; ``reference`` is the file's own options."""
    import jax.numpy as jnp
    import mujoco

    ps, (inputs, (s0, ctrl)) = profile_step
    cg, newton = ps._model("walker", "cg_2"), ps._model("walker", "full")
    assert (cg.opt.solver, cg.opt.iterations, cg.opt.ls_iterations) == (
        mujoco.mjtSolver.mjSOL_CG, 2, newton.opt.ls_iterations)
    ref = ps._model("walker", "reference")
    assert (ref.opt.iterations, ref.opt.ls_iterations) == (100, 50)  # MuJoCo's defaults
    ours = np.asarray(ps._steps_fn(cg, False, 32)(*(jnp.asarray(a) for a in inputs)))
    np.testing.assert_allclose(ours, _c_final_qpos(ps, cg, s0, ctrl), atol=2e-5)
    assert np.abs(ours - _c_final_qpos(ps, newton, s0, ctrl)).max() > 1e-4


def test_the_step_profiles_sparse_rows_factor_the_mass_matrix_along_the_tree(profile_step):
    """``profile_step.py --sparse``: MJX takes its sparse mass-matrix path for the
    ``sparse`` model, and its states follow the dense step's to float rounding."""
    import jax.numpy as jnp
    import mujoco
    from mujoco.mjx._src import support

    ps, (inputs, _) = profile_step
    sparse, dense = ps._model("walker", "sparse"), ps._model("walker", "full")
    assert sparse.opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
    assert support.is_sparse(sparse) and not support.is_sparse(dense)
    args = tuple(jnp.asarray(a) for a in inputs)
    ours = np.asarray(ps._steps_fn(sparse, False, 32)(*args))
    np.testing.assert_allclose(ours, np.asarray(ps._steps_fn(dense, False, 32)(*args)),
                               atol=1e-5)


def test_the_step_profiles_warp_row_follows_c_mujoco(profile_step):
    """``profile_step.py --warp``: MuJoCo Warp's steps on its CPU device start every call
    from the population's starts, and follow C MuJoCo's."""
    pytest.importorskip("mujoco_warp")
    ps, (inputs, (s0, ctrl)) = profile_step
    m = ps._model("walker", "full")
    run = ps._warp_fn(m, *inputs)
    first = run()
    np.testing.assert_array_equal(run(), first)
    np.testing.assert_allclose(first, _c_final_qpos(ps, m, s0, ctrl), atol=2e-5)


def test_the_step_profiles_batch_minor_dots_agree_with_dot_general(profile_step):
    """``profile_step.py --minor-dots N``: each of MJX's dot patterns, written batch-minor,
    agrees with XLA's ``dot_general``, and the row's lowering is undone after it."""
    from jax import lax
    from test_fused import DOTS, _operands

    from jaxdmp.cpu import fused

    ps, _ = profile_step
    for lhs_shape, rhs_shape, dn in DOTS + [((32, 18, 28), (32, 28, 18),
                                             (((2,), (1,)), ((0,), (0,))))]:
        a, b = _operands(lhs_shape, rhs_shape)
        want = np.asarray(lax.dot_general(a, b, dn, precision=lax.Precision.HIGHEST))
        got = np.asarray(jax.jit(lambda a, b, dn=dn: ps.dot_batch_minor(a, b, dn))(a, b))
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    saved = fused.SMALL_DOT_MACS, fused.dot
    with ps.loop_form("fused_minor_12000"):
        assert (fused.SMALL_DOT_MACS, fused.dot) == (12000, ps.dot_batch_minor)
    assert (fused.SMALL_DOT_MACS, fused.dot) == saved


def test_the_solver_work_counts_each_members_newton_iterations(script):
    """``scripts/solver_work.py``: MJX's solve with its iteration count gives ``mjx.step``'s
    states bit for bit; each member's count is its own (chunks of 1 run what each member
    needs), a chunk runs its slowest member's, and C MuJoCo's counts are within the
    model's bounds, over fewer rows than MJX's."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        sw = script("solver_work")
    finally:
        sys.path.remove(str(SCRIPT.parent))
    (row,) = sw.solver_work("walker", 4, 6, [1e-8], repeats=1, time_steps=False)
    m = sw.model("walker", 1e-8)
    c, mj = row["c"], row["mjx"]
    assert 1 <= c["newton_iterations"] <= m.opt.iterations and c["line_search_evals"] >= 1
    assert 0 < c["active_rows"] <= c["rows"] < mj["rows"] == 12  # 2 feet x 4 + 4 limits
    assert 1 <= mj["newton_iterations"] <= mj["chunk_iterations"] <= m.opt.iterations
    assert mj["chunk"] == 4 and mj["line_search_evals"] == pytest.approx(
        mj["chunk_iterations"] * (2 + 3 * m.opt.ls_iterations))
    inputs, _ = sw.profile_step._population("walker", 4, 6)
    alone, counted_q = sw.mjx_counts(m, inputs, 1)
    assert alone["chunk_iterations"] == alone["newton_iterations"] == mj["newton_iterations"]
    plain, plain_q = sw.mjx_counts(m, inputs, 1, count=False)
    np.testing.assert_array_equal(counted_q, plain_q)  # counting changes no state
    assert plain["newton_iterations"] == 0  # MJX's own solve leaves the count at 0
    # a robot file's model has the file's solver options, or the tuned ones; copies
    from jaxdmp_envs import task as gait_tasks
    from jaxdmp_envs.robot import Robot

    dog = Robot.from_mjcf(gait_tasks.DOG_XML)
    own, fast = sw.model(dog), sw.model(dog, 1e-6, tuned=True)
    assert (own.opt.iterations, own.opt.ls_iterations, own.opt.tolerance) == (100, 50, 1e-8)
    assert (fast.opt.iterations, fast.opt.ls_iterations, fast.opt.tolerance) == (4, 8, 1e-6)
    assert sw.model(dog).opt.iterations == 100  # the robot's own model is left as it was
