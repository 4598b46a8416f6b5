"""The MJX five-link walker: model, Brax interface, tuned physics, DMP gait, cost."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

brax_envs = pytest.importorskip("brax.envs")
import jaxdmp_envs  # noqa: E402,F401  (registers the Brax environments)
from jaxdmp_envs import common, walker  # noqa: E402

from jaxdmp import optimize, tasks  # noqa: E402

SHORT = walker.GaitConfig(t_max=1.0)  # 100 control steps: quick compiles


@pytest.fixture(scope="module")
def env():
    return walker.Walker()


@pytest.fixture(scope="module")
def short_episode(env):
    return jax.jit(lambda w: walker.episode(env, w, SHORT))


def test_model_is_the_documented_five_link_biped():
    m = walker.common.load_mj_model(walker.XML, tuned=False)
    assert (m.nq, m.nv, m.nu) == (7, 7, 4)
    body = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i): m.body_mass[i] for i in range(m.nbody)}
    assert body["torso"] == 12.0 and body["thigh_left"] == 6.8 and body["shank_right"] == 3.2
    # only the two feet touch the floor, through explicit pairs
    assert m.npair == 2 and not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], walker.KP)
    np.testing.assert_allclose(-m.actuator_biasprm[:, 2], walker.KV)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 0], walker.Q_MIN, atol=1e-4)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], walker.Q_MAX, atol=1e-4)
    np.testing.assert_allclose(m.jnt_range[m.actuator_trnid[:, 0]], m.actuator_ctrlrange)


def test_report_angles_map_to_ours():
    np.testing.assert_allclose(walker.from_report([math.pi, math.pi, 0.0, -1.0]), [0, 0, 0, -1])
    np.testing.assert_allclose(walker.from_report([2.8, 4.7, -2.6, 0.0]),
                               [2.8 - math.pi, 4.7 - math.pi, -2.6, 0.0])


def test_tuned_settings():
    tuned = common.load_mj_model(walker.XML, tuned=True)
    ref = common.load_mj_model(walker.XML, tuned=False)
    assert tuned.opt.iterations == common.TUNED_OPTIONS["iterations"] < ref.opt.iterations
    assert tuned.opt.ls_iterations == common.TUNED_OPTIONS["ls_iterations"] < ref.opt.ls_iterations
    assert tuned.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP


def test_brax_registry_and_interface(env):
    e = brax_envs.get_environment("jaxdmp_walker")
    assert isinstance(e, walker.Walker) and e.backend == "mjx" and e.action_size == 4
    state = jax.jit(e.reset)(jax.random.key(0))
    assert state.obs.shape == (13,) and e.observation_size == 13
    step = jax.jit(jax.vmap(e.step))
    states = jax.jit(jax.vmap(e.reset))(jax.random.split(jax.random.key(1), 3))
    states = step(states, jnp.zeros((3, 4)))
    assert states.obs.shape == (3, 13) and states.reward.shape == (3,)
    assert np.all(np.asarray(states.done) == 0.0)  # standing, not fallen after one step
    # actions map linearly onto the joint ranges and back
    q = jnp.asarray([0.1, -0.2, -1.0, -0.3])
    np.testing.assert_allclose(e.targets_from_action(e.action_from_targets(q)), q, atol=1e-6)


def test_reset_puts_the_lower_foot_on_the_floor(env):
    q = jnp.asarray([0.5, -0.2, -0.8, 0.0])
    ps = env.reset_to(q).pipeline_state
    _, foot_h, fallen = env.observe(ps)
    assert float(jnp.min(foot_h)) == pytest.approx(0.0, abs=1e-5) and float(jnp.max(foot_h)) > 0.01
    assert not bool(fallen)


def test_tuned_mjx_tracks_c_mujoco_reference(env):
    """1 s of the hand-tuned gait: MJX with the tuned solver against C MuJoCo with its
    default solver (100 Newton iterations, 50 line-search steps, float64).

    Measured (README): MJX tuned vs the reference differ by 0.3 mm in the root position
    and 0.012 rad in the angles after 1 s. C MuJoCo with the same tuned settings agrees
    with MJX to 1e-7, so the whole gap comes from the solver settings. The tolerance is
    5 mm and 0.03 rad: small against the gait (steps of about 0.2 m, joint swings of
    0.4 rad), and it catches the common "1 iteration, 4 line-search steps" setting,
    which misses by 21 mm and changes whether gaits fall.
    """
    cfg = SHORT
    w = jnp.asarray(walker.hand_tuned_weights())
    rec, q = jax.jit(lambda w: walker.episode(env, w, cfg))(w)
    ref = common.replay_c_mujoco(common.load_mj_model(walker.XML, tuned=False), rec.qpos[0], q,
                                 env._n_frames)
    mjx_q = np.asarray(rec.qpos[-1])
    np.testing.assert_allclose(mjx_q[:2], ref[:2], atol=0.005)
    np.testing.assert_allclose(mjx_q[2:], ref[2:], atol=0.03)


def test_gait_targets_are_a_limit_cycle_of_the_right_period():
    w = jnp.asarray(walker.hand_tuned_weights())
    dt = 0.01
    q = np.asarray(walker.gait_targets(w, 2 * round(walker.PERIOD / dt), dt))
    period = round(walker.PERIOD / dt)
    np.testing.assert_allclose(q[:period], q[period:2 * period], atol=1e-3)
    # the legs are half a cycle apart, and the hips swing about the goal
    np.testing.assert_allclose(q[: period // 2, 0], q[period // 2: period, 1], atol=1e-3)
    assert abs(q[:, 0].mean() - walker.GOAL[0]) < 0.02


def test_imitation_reproduces_the_reference_gait():
    w = walker.imitation_weights()
    assert w.shape == (4, walker.GAIT_DMP.n_basis)
    dt = 0.01
    n = round(walker.PERIOD / dt)
    t = walker.START_PHASE / (2 * math.pi) * walker.PERIOD + np.arange(n + 1) * dt
    ref = walker.reference_gait(t)

    def rmse(weights):
        q = np.asarray(walker.gait_targets(jnp.asarray(weights), n, dt))
        return np.sqrt(np.mean((q - ref) ** 2))

    # K = 4 von Mises functions cannot draw the knee's half-sine exactly; the fit is
    # within 0.15 rad and closer to the reference than the hand-tuned weights
    assert rmse(w) < 0.15 and rmse(w) < rmse(walker.hand_tuned_weights())


def test_population_of_episodes_in_one_jitted_call(env):
    w0 = jnp.asarray(walker.hand_tuned_weights())
    pop = w0 + 0.05 * jax.random.normal(jax.random.key(0), (4, 4, 4))
    f = jax.jit(jax.vmap(lambda w: walker.metrics(walker.episode(env, w, SHORT)[0], SHORT)))
    m = f(pop)
    assert m["distance_m"].shape == (4,) and np.all(np.isfinite(np.asarray(m["distance_m"])))
    # chunked evaluation (as training does it) gives the same physics
    chunked = jax.jit(lambda p: jax.lax.map(
        lambda w: walker.metrics(walker.episode(env, w, SHORT)[0], SHORT)["distance_m"], p,
        batch_size=2))(pop)
    np.testing.assert_allclose(chunked, m["distance_m"], atol=1e-3)
    # the batched call equals single calls (same physics per candidate)
    single = jax.jit(lambda w: walker.metrics(walker.episode(env, w, SHORT)[0], SHORT))(pop[1])
    assert float(single["distance_m"]) == pytest.approx(float(m["distance_m"][1]), abs=1e-3)


def test_hand_tuned_start_does_not_meet_the_criterion(env):
    cfg = walker.GaitConfig(t_max=4.0)  # it falls well before 4 s
    rec, _ = jax.jit(lambda w: walker.episode(env, w, cfg))(jnp.asarray(walker.hand_tuned_weights()))
    m = walker.metrics(rec, cfg)
    assert bool(m["fell"]) and float(m["stable_time_s"]) < 4.0


def _record(x, fallen_at=None, n=100, nan_at=None):
    """Synthetic episode: root moving along x (n + 1,), feet alternating touchdowns."""
    qpos = np.zeros((n + 1, 7), np.float32)
    qpos[:, 0] = x
    t = np.arange(n + 1)
    # left foot down on [0, 25) and [50, 75); right foot down on [25, 50) and [75, 100]
    left_down = (t // 25) % 2 == 0
    foot_h = np.stack([np.where(left_down, 0.0, 0.05), np.where(left_down, 0.05, 0.0)], -1)
    foot_x = np.stack([x + np.where(left_down, 0.1, -0.1), x + np.where(left_down, -0.1, 0.1)], -1)
    fallen = np.zeros(n + 1, bool)
    if fallen_at is not None:
        fallen[fallen_at:] = True
    finite = np.ones(n + 1, bool)
    if nan_at is not None:
        qpos[nan_at:] = np.nan
        finite[nan_at:] = False
        fallen[nan_at:] = True
    com_h = np.full(n + 1, 0.9)
    return common.EpisodeRecord(*(jnp.asarray(a) for a in (qpos, foot_x, foot_h, fallen, finite,
                                                           com_h)))


def test_gait_metrics_on_a_known_trajectory():
    cfg = walker.GaitConfig(t_max=1.0, dt=0.01)
    x = np.linspace(0.0, 0.5, 101)
    m = walker.metrics(_record(x), cfg)
    assert not bool(m["fell"]) and float(m["stable_time_s"]) == 1.0
    assert float(m["distance_m"]) == pytest.approx(0.5)
    assert int(m["n_touchdowns"]) == 4  # t = 25 (right), 50 (left), 75 (right), 100 (left)
    assert float(m["step_length_m"]) == pytest.approx(0.2, abs=1e-6)  # landing foot 0.2 m ahead
    m = walker.metrics(_record(x, fallen_at=60), cfg)
    assert bool(m["fell"]) and float(m["stable_time_s"]) == pytest.approx(0.6)
    assert float(m["distance_m"]) == pytest.approx(x[59]) and int(m["n_touchdowns"]) == 2


def test_cost_signs_reward_progress_and_stability():
    base = dict(step_progress_m=jnp.asarray(0.2), stable_time_s=jnp.asarray(5.0),
                distance_m=jnp.asarray(1.0), diverged=jnp.asarray(False))
    j0 = float(walker.cost_from_metrics(base))
    for key, more in [("step_progress_m", 0.3), ("stable_time_s", 8.0), ("distance_m", 3.0)]:
        assert float(walker.cost_from_metrics({**base, key: jnp.asarray(more)})) < j0, key
    assert float(walker.cost_from_metrics(base)) == pytest.approx(-0.6 * 0.2 + 0.2 * 5.0 - 0.1 * 1.0)


def test_diverged_episode_gets_the_penalty_and_training_goes_on():
    cfg = walker.GaitConfig(t_max=1.0, dt=0.01)
    m = walker.metrics(_record(np.linspace(0, 0.5, 101), nan_at=40), cfg)
    assert bool(m["diverged"]) and bool(m["fell"])
    assert float(walker.cost_from_metrics(m, cfg)) == walker.DIVERGED_COST
    # a NaN cost never reaches the CMA-ES state
    opt = optimize.cma_es(jnp.zeros(3), sigma=0.5, popsize=6)
    state = optimize.init(opt, jnp.zeros(3), jax.random.key(0))
    cost = optimize.stochastic(lambda x, key: jnp.where(x[0] > 0, jnp.nan, jnp.sum(x**2)))
    state, g = optimize.generation(opt, cost, state, jax.random.key(1))
    assert np.all(np.isfinite(np.asarray(state.mean))) and int(g.n_failed) > 0


def test_wrong_parameter_size_is_a_clear_error():
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 4\)"):
        walker.gait_targets(jnp.zeros((4, 3)), 10, 0.01)
    with pytest.raises(ValueError, match="16 parameters"):
        walker.gait_targets(jnp.zeros(16), 10, 0.01)


def test_registered_training_task():
    assert "walker" in tasks.names()
    task = tasks.make("walker", t_max=1.0)
    assert task.x0.shape == (4, 4) and task.final == "mean"
    assert isinstance(task.cost, optimize.StochasticCost)
    with pytest.raises(ValueError, match="init"):
        tasks.make("walker", init="nope")


def test_video_renders_offscreen(env, short_episode, tmp_path):
    rec, _ = short_episode(jnp.asarray(walker.hand_tuned_weights()))
    path = common.render_video(env.mj_model, np.asarray(rec.qpos[:30]), 0.01, tmp_path / "g.gif",
                               fps=30, size=(120, 160))
    import imageio.v2 as imageio

    frames = imageio.mimread(path)
    assert len(frames) == 10 and frames[0].shape[:2] == (120, 160)
    assert np.asarray(frames[0]).std() > 1.0  # not a blank image
