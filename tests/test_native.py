"""The native physics backend (C MuJoCo's rollout) against MJX, and the sensor-based
episode record against what the metrics read from MuJoCo's data before."""

import functools
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from jaxdmp_envs import common, native, quadruped, walker

from jaxdmp import cli, es, tasks

N_GAITS = 64
# At least this share of the gaits stands the whole episode on MJX, so that agreement is
# not only on early falls. The second half's centre comes from 20 generations of C
# MuJoCo training, whose rounding differs between CPUs: the walker's set has 14 of 64
# standing on one and 16 or more on another.
STANDING = 0.15


def _robots():
    trot = quadruped.gait("trot")
    w_cfg, q_cfg = walker.GaitConfig(), quadruped.GaitConfig()
    return {
        "walker": (walker.Walker(), walker.hand_tuned_weights(), 0.2, walker.PUSH,
                   lambda w: walker.gait_targets(w, w_cfg.n_steps, w_cfg.dt),
                   lambda rec, q: walker.metrics(rec, q, w_cfg)),
        "quadruped": (quadruped.Quadruped(), quadruped.oscillator_weights(trot), 0.05, 0.0,
                      lambda w: quadruped.gait_targets(trot, w, q_cfg.n_steps, q_cfg.dt),
                      lambda rec, q: quadruped.metrics(rec, 0.2, q_cfg)),
    }


@pytest.fixture(scope="module")
def robots():
    return _robots()


def _population(x0, sigma, n, seed):
    """One CMA-ES population around ``x0``: what a training run's first generation
    evaluates."""
    opt = es.cma_es(jnp.asarray(x0), sigma=sigma, popsize=n)
    state = es.init(opt, jnp.asarray(x0), jax.random.key(seed))
    return opt.es.ask(jax.random.key(seed + 1), state, opt.params)[0]


@functools.cache
def _gaits(name):
    """(weights (N_GAITS, ...), start velocities (N_GAITS,) m/s) of ``name``, as NumPy
    arrays: half from the training start's population, half from a population at a
    tenth of its step size around the gait 20 generations of native training reach."""
    _, x0, sigma, push, _, _ = _robots()[name]
    task = tasks.make(name, physics="native")
    opt = es.cma_es(task.x0, sigma=sigma, popsize=16)
    state = es.init(opt, task.x0, jax.random.key(0))
    ask = jax.jit(lambda s, k: es.generation_ask(opt, task.cost, s, k))
    tell = jax.jit(lambda s, k, *a: es.generation_tell(opt, task.cost, s, k, *a))
    stage = task.cost.host
    for g in range(20):
        k = jax.random.fold_in(jax.random.key(0), g)
        pop, state, plans = ask(state, k)
        state, _ = tell(state, k, pop, plans, stage.simulate(jax.device_get(plans)))
    trained = opt.es.get_mean(state)
    w = jnp.concatenate([_population(x0, sigma, N_GAITS // 2, 1),
                         _population(trained, sigma / 10, N_GAITS // 2, 2)])
    return np.asarray(w), np.asarray(jnp.linspace(-push, push, N_GAITS))


def _run(name, w, vx):
    """(MJX records, native records, targets, plans) of the gaits ``w`` from the start
    velocities ``vx``, in JAX's default float type (float64 under jax_enable_x64: the
    DMP and MJX both)."""
    env, _, _, _, targets_fn, _ = _robots()[name]
    nat = native.Native(env)
    real = jnp.result_type(float)
    w, vx = jnp.asarray(w, real), jnp.asarray(vx, real)

    def mjx_episode(w, v):
        q = targets_fn(w)
        return env.record(common.run_episode(env, env.reset_to(q[0], v),
                                             env.action_from_targets(q[1:]))), q

    rec, q = jax.jit(jax.vmap(mjx_episode))(w, vx)
    plans = jax.jit(jax.vmap(lambda w, v: native.plan(env, targets_fn(w), v)))(w, vx)
    plans = jax.device_get(plans)
    return rec, env.record(jax.tree.map(jnp.asarray, nat(plans))), q, plans


@functools.cache
def _episodes(name):
    """:func:`_run` of :func:`_gaits`."""
    return _run(name, *_gaits(name))


def _agreement(name, gaits=None):
    """For :func:`_episodes` of ``name`` (or :func:`_run` of ``gaits``): (fraction of the
    gaits with the same fall outcome and distances within 0.2 m or 3% of the distance
    walked, fraction with the same fall, fraction close, fraction standing on MJX)."""
    metrics = jax.jit(jax.vmap(_robots()[name][5]))
    rec_mjx, rec_nat, q, _ = _episodes(name) if gaits is None else _run(name, *gaits)
    a, b = metrics(rec_mjx, q), metrics(rec_nat, q)
    same_fall = np.asarray(a["fell"]) == np.asarray(b["fell"])
    da, db = np.asarray(a["distance_m"]), np.asarray(b["distance_m"])
    close = np.abs(da - db) <= np.maximum(0.2, 0.03 * np.abs(db))
    return (float(np.mean(same_fall & close)), float(np.mean(same_fall)),
            float(np.mean(close)), float(np.mean(~np.asarray(a["fell"]))))


# The same comparison with MJX in float64 (jax_enable_x64, set before JAX starts, so in a
# process of its own), on the same gaits: the physics both backends run, without
# float32's rounding.
_X64_SCRIPT = """
import json, sys
import numpy as np
import jaxdmp
jaxdmp.accelerate_cpu()  # as this test process: off with JAXDMP_CPU_SPEEDUPS=off
sys.path.insert(0, {tests!r})
import test_native
gaits = np.load({gaits!r})
print(json.dumps(test_native._agreement({name!r}, (gaits["w"], gaits["vx"]))))
"""


@pytest.mark.parametrize("name", [pytest.param("walker", marks=pytest.mark.reference),
                                  "quadruped"])
def test_native_and_mjx_agree_on_training_populations(name, tmp_path):
    """The same physics: with MJX in float64, the same fall outcome and distances within
    0.2 m (or 3% of the distance walked) for at least 95% of 64 gaits drawn from
    training populations (10 s each), against C MuJoCo's float64."""
    w, vx = _gaits(name)
    np.savez(tmp_path / "gaits.npz", w=w, vx=vx)
    script = _X64_SCRIPT.format(tests=os.path.dirname(__file__), name=name,
                                gaits=str(tmp_path / "gaits.npz"))
    env = dict(os.environ, JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=1200)
    assert out.returncode == 0, out.stderr[-2000:]
    agree, same_fall, close, standing = json.loads(out.stdout.strip().splitlines()[-1])
    assert agree >= 0.95, (same_fall, close)
    assert standing >= STANDING  # not only early falls


@pytest.mark.parametrize("name", ["walker", "quadruped"])
def test_float32_mjx_agrees_with_native_to_its_rounding(name):
    """MJX in float32, as training runs it, against C MuJoCo's float64 on the same 64
    gaits: at least 90% agree. Gaits that walk the whole 10 s cover 8-10 m, and float32
    rounding alone moves some of them by 0.2-0.7 m (the walker's MJX with and without
    the fused lowering of jaxdmp.cpu.fused differ that much on 4 of the 64), so this
    bar is lower than the float64 one above."""
    agree, same_fall, close, standing = _agreement(name)
    assert agree >= 0.90, (same_fall, close)
    assert standing >= STANDING  # not only early falls


@pytest.mark.parametrize("name", ["walker", "quadruped"])
def test_whole_episodes_are_a_loop_of_mj_step(robots, name):
    """A native episode (run whole, as training runs it) is bit for bit the simulation
    of a Python loop of ``mj_step`` calls from the same state with the same targets:
    qpos and sensors at every control instant, falls included."""
    env, *_ = robots[name]
    _, _, _, plans = _episodes(name)
    m = env.mj_model
    d = mujoco.MjData(m)
    idx = list(range(0, N_GAITS, N_GAITS // 4))
    ep = native.Native(env)(jax.tree.map(lambda a: a[np.asarray(idx)], plans))
    for row, i in enumerate(idx):
        targets = np.asarray(plans.targets[i], np.float64)
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = plans.qpos0[i], plans.qvel0[i]
        qpos, sens = [d.qpos.copy()], [None]
        for k in range(1, targets.shape[0]):
            d.ctrl[:] = targets[k]
            for _ in range(env.n_frames):
                mujoco.mj_step(m, d)
            qpos.append(d.qpos.copy())
            sens.append(d.sensordata.copy())
        np.testing.assert_array_equal(ep.qpos[row], np.float32(np.stack(qpos)))
        np.testing.assert_array_equal(ep.sensordata[row, 1:], np.float32(np.stack(sens[1:])))


@pytest.mark.parametrize("name", ["walker", "quadruped"])
def test_stopping_at_falls_changes_no_outcome(robots, name):
    """``Native(segment=SEGMENT)`` runs the episodes in 0.5 s segments and stops those
    that fell. The outcomes equal those of the whole episodes: every fall, and the
    distances within 2 cm (each segment restarts the solver without its warm start; in
    the quadruped's chaotic contacts that moved 2 of 64 gaits by up to 9 mm)."""
    env, *_, metrics = robots[name]
    _, rec_full, q, plans = _episodes(name)
    seg = native.Native(env, segment=native.SEGMENT)
    rec_seg = env.record(jax.tree.map(jnp.asarray, seg(plans)))
    metrics = jax.jit(jax.vmap(metrics))
    a, b = metrics(rec_seg, q), metrics(rec_full, q)
    np.testing.assert_array_equal(a["fell"], b["fell"])
    np.testing.assert_array_equal(a["diverged"], b["diverged"])
    np.testing.assert_allclose(a["stable_time_s"], b["stable_time_s"], atol=0.02)
    np.testing.assert_allclose(a["distance_m"], b["distance_m"], atol=0.02)
    assert np.mean(np.abs(np.asarray(a["distance_m"] - b["distance_m"])) < 1e-4) >= 0.9
    if name == "walker":  # some of its gaits fall, and the segments stop them
        assert np.any(np.asarray(a["fell"])) and not np.all(np.asarray(a["fell"]))


@pytest.mark.parametrize("name", ["walker", "quadruped"])
def test_sensor_record_reads_what_mujocos_data_holds(robots, name):
    """The record from the MJCF sensors equals the one read from MJX's data fields
    (geom_xpos, subtree_com, xmat), so the metrics are unchanged."""
    env, x0, *_ = robots[name]
    targets_fn = robots[name][4]
    q = targets_fn(jnp.asarray(x0))[:101]  # 1 s
    feet = env.feet

    def legacy_and_new(q):
        def snap(ps):
            old = (ps.geom_xpos[feet, 0], ps.geom_xpos[feet, 2] - env.foot_radius,
                   ps.subtree_com[1, 2], ps.xmat[1, :, 2])
            return old, common.snapshot(ps)

        def body(s, a):
            s = env.step(s, a)
            return s, snap(s.pipeline_state)

        s0 = env.reset_to(q[0])
        _, out = jax.lax.scan(body, s0, env.action_from_targets(q[1:]))
        return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), snap(s0.pipeline_state),
                            out)

    (foot_x, foot_h, com_h, up), ep = jax.jit(legacy_and_new)(q)
    rec = env.record(ep)
    np.testing.assert_allclose(rec.foot_x, foot_x, atol=1e-6)
    np.testing.assert_allclose(rec.foot_h, foot_h, atol=1e-6)
    np.testing.assert_allclose(rec.com_h, com_h, atol=1e-6)
    if name == "quadruped":
        np.testing.assert_allclose(env.sensor(ep.sensordata, "trunk_up"), up, atol=1e-6)
    assert ep.sensordata.shape == (101, env.mj_model.nsensordata)


def test_native_episodes_do_not_depend_on_the_batch(robots):
    env, x0, _, _, targets_fn, _ = robots["walker"]
    nat = native.Native(env, nthread=2)
    w = _population(x0, 0.2, 5, 7)
    plans = jax.device_get(jax.vmap(lambda w: native.plan(env, targets_fn(w)))(w))
    batch = nat(plans)
    alone = nat(jax.tree.map(lambda a: a[3], plans))
    for x, y in zip(batch, alone, strict=True):
        np.testing.assert_array_equal(x[3], y)
    again = native.Native(env, nthread=1)(plans)
    for x, y in zip(batch, again, strict=True):
        np.testing.assert_array_equal(x, y)


def test_native_marks_an_episode_that_mujoco_reset(robots):
    """C MuJoCo resets a simulation whose accelerations blow up; the episode is not ok
    from there on (as MJX's non-finite state), so the cost treats it as diverged."""
    env, x0, _, _, targets_fn, metrics = robots["walker"]
    q = targets_fn(jnp.asarray(x0))
    p = jax.device_get(native.plan(env, q))
    p = p._replace(qvel0=np.full_like(p.qvel0, 1e9))
    ep = native.Native(env)(p)
    assert ep.ok[0] and not ep.ok[-1]
    m = metrics(env.record(jax.tree.map(jnp.asarray, ep)), q)
    assert bool(m["diverged"]) and bool(m["fell"])


def test_physics_must_be_known():
    with pytest.raises(ValueError, match="physics must be one of"):
        walker.make_task(physics="bullet")


def test_native_training_resumes_where_the_uninterrupted_run_ends(tmp_path):
    """Seeds, checkpoints and --resume on the native backend (1 s episodes)."""
    tasks.register("walker_1s", functools.partial(walker.make_task, t_max=1.0))
    args = ["--env", "walker_1s", "--physics", "native", "--popsize", "6", "--seed", "5",
            "--no-progress", "--checkpoint-every", "1"]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert cli.main([*args, "--out", str(a), "--generations", "4"]) == 0
    assert cli.main([*args, "--out", str(b), "--generations", "2"]) == 0
    assert cli.main([*args, "--out", str(b), "--generations", "4", "--resume"]) == 0
    assert cli.main([*args, "--out", str(c), "--generations", "4"]) == 0
    for d in (b, c):  # resumed, and the same seed again
        np.testing.assert_array_equal(np.load(a / "best_params.npz")["params"],
                                      np.load(d / "best_params.npz")["params"])
    import json

    r = json.loads((a / "result.json").read_text())
    assert r["physics"] == "native" and 0 < r["metrics"]["stable_time_s"] <= 1.0  # t_max
    assert (a / "trajectories.npz").exists()
    mjx_args = [x if x != "native" else "mjx" for x in args]
    assert cli.main([*mjx_args, "--out", str(b), "--generations", "5", "--resume"]) == 2

