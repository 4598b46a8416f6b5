"""The MJX quadruped: model, Brax interface, tuned physics, trot and full gaits, cost."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import replay_c_mujoco

brax_envs = pytest.importorskip("brax.envs")
import jaxdmp_envs  # noqa: E402,F401  (registers the Brax environments)
from jaxdmp_envs import common  # noqa: E402
from jaxdmp_envs import quadruped as quad  # noqa: E402

from jaxdmp import tasks  # noqa: E402

SHORT = quad.GaitConfig(t_max=1.0)  # 100 control steps: quick compiles
TROT = quad.gait("trot")
FULL = quad.gait("full")


@pytest.fixture(scope="module")
def env():
    return quad.Quadruped()


@pytest.fixture(scope="module")
def h_des(env):
    return quad.desired_height(env)


@pytest.fixture(scope="module")
def short_trot(env):
    return jax.jit(lambda w: quad.episode(env, TROT, w, SHORT))


def test_model_is_the_documented_cat_sized_quadruped():
    m = common.load_mj_model(quad.XML, tuned=False)
    assert (m.nq, m.nv, m.nu) == (19, 18, 12)
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    assert m.body_subtreemass[trunk] == pytest.approx(5.1)  # the Oncilla's 5.1 kg
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)]
    assert tuple(names) == quad.JOINTS
    # only the four feet touch the floor, through explicit pairs
    assert m.npair == 4 and not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], quad.KP)
    np.testing.assert_allclose(-m.actuator_biasprm[:, 2], quad.KV)
    np.testing.assert_allclose(m.jnt_range[m.actuator_trnid[:, 0]], m.actuator_ctrlrange)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_brax_registry_and_interface():
    e = brax_envs.get_environment("jaxdmp_quadruped")
    assert isinstance(e, quad.Quadruped) and e.backend == "mjx" and e.action_size == 12

    def reset_and_step(keys):  # one compile: three resets, and one step of each
        states = jax.vmap(e.reset)(keys)
        stand = e.action_from_targets(jnp.tile(quad.STAND, (3, 1)))
        return states, jax.vmap(e.step)(states, stand)

    reset, states = jax.jit(reset_and_step)(jax.random.split(jax.random.key(1), 3))
    assert reset.obs.shape == (3, 35) and e.observation_size == 35
    assert states.reward.shape == (3,) and np.all(np.asarray(states.done) == 0.0)
    q = jnp.asarray(quad.STAND) + 0.1
    np.testing.assert_allclose(e.targets_from_action(e.action_from_targets(q)), q, atol=1e-6)


def test_reset_puts_the_lowest_foot_on_the_floor_and_it_stands(env):
    ps = jax.jit(lambda q: env.reset_to(q).pipeline_state)(jnp.asarray(quad.STAND))
    _, foot_h, fallen = jax.jit(env.observe)(ps)
    np.testing.assert_allclose(foot_h, 0.0, atol=1e-5)  # the stand pose: all four feet down
    assert not bool(fallen) and float(ps.qpos[2]) == pytest.approx(0.24, abs=0.01)


def test_trot_mode_maps_diagonal_legs_and_holds_ab_adduction(env):
    w = jnp.asarray(quad.oscillator_weights(TROT))
    assert w.shape == (4, 8) and TROT.n_params == 32 and FULL.n_params == 96
    dt = 0.01
    n = round(quad.PERIOD / dt)
    q = np.asarray(quad.gait_targets(TROT, w, 2 * n, dt))
    j = {name: i for i, name in enumerate(quad.JOINTS)}
    # report eqs. 10-11: left-fore = right-hind, left-hind = right-fore
    for a, b in (("LF", "RH"), ("LH", "RF")):
        for part in ("hip", "knee"):
            np.testing.assert_array_equal(q[:, j[f"{a}_{part}"]], q[:, j[f"{b}_{part}"]])
    np.testing.assert_array_equal(q[:, [j[f"{leg}_abad"] for leg in quad.LEGS]], 0.0)
    # a limit cycle of the gait's period, the fore legs half a period apart
    np.testing.assert_allclose(q[:n], q[n:2 * n], atol=1e-3)
    np.testing.assert_allclose(q[: n // 2, j["LF_hip"]], q[n // 2: n, j["RF_hip"]], atol=2e-3)


@pytest.mark.reference
def test_initial_weights_reproduce_the_sinusoidal_oscillators():
    dt = 0.01
    n = round(quad.PERIOD / dt)
    t = quad.START_PHASE / (2 * math.pi) * quad.PERIOD + np.arange(n + 1) * dt
    for g in (TROT, FULL):
        ref = quad.oscillator_targets(g, t)  # (n + 1, n_dofs)
        q = np.asarray(quad.gait_targets(g, jnp.asarray(quad.oscillator_weights(g)), n, dt))
        joint_ref = np.concatenate([ref, np.zeros((n + 1, 1))], -1)[:, np.where(
            g.joint_dof < 0, g.n_dofs, g.joint_dof)]
        np.testing.assert_allclose(q, joint_ref, atol=0.02)  # 8 von Mises functions: close fit
    # full mode started from the oscillators drives the same joint targets as the trot
    q_trot = quad.gait_targets(TROT, jnp.asarray(quad.oscillator_weights(TROT)), n, dt)
    q_full = quad.gait_targets(FULL, jnp.asarray(quad.oscillator_weights(FULL)), n, dt)
    np.testing.assert_allclose(q_full, q_trot, atol=1e-3)


@pytest.mark.reference
def test_tuned_mjx_tracks_c_mujoco_reference(env, short_trot):
    """1 s of the initial trot: MJX with the tuned solver against C MuJoCo with its
    default solver (100 Newton iterations, 50 line-search steps, float64). Tolerance:
    5 mm in the trunk position and 0.03 rad in the joints, small against the gait
    (about 0.1 m per second, hip swings of 0.3 rad)."""
    rec, q = short_trot(jnp.asarray(quad.oscillator_weights(TROT)))
    ref = replay_c_mujoco(common.load_mj_model(quad.XML, tuned=False), rec.qpos[0], q,
                                 env.n_frames)
    mjx_q = np.asarray(rec.qpos[-1])
    np.testing.assert_allclose(mjx_q[:3], ref[:3], atol=0.005)
    np.testing.assert_allclose(mjx_q[7:], ref[7:], atol=0.03)


def test_population_of_full_mode_episodes_in_one_jitted_call(env, h_des):
    w0 = jnp.asarray(quad.oscillator_weights(FULL))
    pop = w0 + 0.02 * jax.random.normal(jax.random.key(0), (3,) + w0.shape)
    f = jax.jit(lambda p: jax.lax.map(
        lambda w: quad.metrics(quad.episode(env, FULL, w, SHORT)[0], h_des, SHORT), p,
        batch_size=2))
    m = f(pop)
    assert m["distance_m"].shape == (3,) and np.all(np.isfinite(np.asarray(m["distance_m"])))
    assert not np.any(np.asarray(m["fell"]))


def test_step_frequency_is_the_cycle_even_when_feet_bounce():
    dt = 0.01
    t = np.arange(1001) * dt
    lift = 0.04 * np.maximum(np.sin(2 * np.pi * 0.5 * t), 0.0)  # one 4 cm swing per 2 s
    bounce = 0.008 * (np.abs(np.mod(t, 2.0) - 1.3) < 0.05)  # and a small hop in stance
    foot_h = np.stack([lift + bounce, np.roll(lift, 100), lift, np.roll(lift, 100)], -1)
    alive = np.ones(1001, bool)
    f = quad.stride_frequency(jnp.asarray(foot_h), jnp.asarray(alive), dt)
    assert float(f) == pytest.approx(0.5, abs=0.05)
    # the touchdown count sees the bounce as a second step of foot 0
    c = np.asarray(common.contact_states(jnp.asarray(foot_h)))
    assert int(np.sum(c[1:, 0] & ~c[:-1, 0])) == 10
    # after a fall only the standing part counts: 1 Hz swings for 6 s, then nothing
    fast = 0.04 * np.maximum(np.sin(2 * np.pi * 1.0 * t), 0.0)[:, None] * np.ones(4)
    alive[600:] = False
    f = quad.stride_frequency(jnp.asarray(fast), jnp.asarray(alive), dt)
    assert float(f) == pytest.approx(1.0, abs=0.1)


def _record(h_des, fallen_at=None, n=100):
    """Synthetic episode: trunk moving 0.2 m in x at a CoM height 0.01 m below h_des."""
    qpos = np.zeros((n + 1, 19), np.float32)
    qpos[:, 0] = np.linspace(0.0, 0.2, n + 1)
    fallen = np.zeros(n + 1, bool)
    if fallen_at is not None:
        fallen[fallen_at:] = True
    arrays = (qpos, np.zeros((n + 1, 4)), np.zeros((n + 1, 4)), fallen, np.ones(n + 1, bool),
              np.full(n + 1, h_des - 0.01))
    return common.EpisodeRecord(*(jnp.asarray(a) for a in arrays))


def test_height_error_and_cost_reward_staying_up_and_moving_forward(h_des):
    m = quad.metrics(_record(h_des), h_des, SHORT)
    assert float(m["height_error_sum"]) == pytest.approx(100 * 0.01**2, rel=1e-3)
    assert float(m["com_height_rmse_m"]) == pytest.approx(0.01, rel=1e-3)
    expected = -0.25e-4 * 1000.0 + 0.4 * 100 * 0.01**2 - 1e-3 * 200.0  # ms, m^2, mm
    assert float(quad.cost_from_metrics(m)) == pytest.approx(expected, rel=1e-4)
    # a fall: the instants after it count as a CoM on the floor, so falling costs more
    fell = quad.metrics(_record(h_des, fallen_at=50), h_des, SHORT)
    assert bool(fell["fell"]) and float(fell["stable_time_s"]) == pytest.approx(0.5)
    assert float(fell["height_error_sum"]) == pytest.approx(49 * 1e-4 + 51 * h_des**2, rel=1e-3)
    assert float(quad.cost_from_metrics(fell)) > float(quad.cost_from_metrics(m))
    base = {k: m[k] for k in ("stable_time_s", "height_error_sum", "distance_m", "diverged")}
    j0 = float(quad.cost_from_metrics(base))
    for key, value in [("stable_time_s", 0.2), ("height_error_sum", 0.5), ("distance_m", -0.1)]:
        assert float(quad.cost_from_metrics({**base, key: jnp.asarray(value)})) > j0, key
    nan = {**base, "diverged": jnp.asarray(True)}
    assert float(quad.cost_from_metrics(nan)) == quad.DIVERGED_COST


def test_wrong_parameter_size_and_mode_are_clear_errors():
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 8\).*32 parameters"):
        quad.gait_targets(TROT, jnp.zeros((12, 8)), 10, 0.01)
    with pytest.raises(ValueError, match="96 parameters"):
        quad.gait_targets(FULL, jnp.zeros(96), 10, 0.01)
    with pytest.raises(ValueError, match="mode"):
        quad.gait("gallop")
    with pytest.raises(ValueError, match="init"):
        tasks.make("quadruped", init="random")


def test_registered_training_tasks():
    assert {"quadruped", "quadruped_full"} <= set(tasks.names())
    trot = tasks.make("quadruped", t_max=1.0)
    full = tasks.make("quadruped_full", t_max=1.0)
    assert trot.x0.shape == (4, 8) and full.x0.shape == (12, 8)
    assert trot.sigma == 0.05 and trot.cost.keyed and trot.cost.host is None


def test_initial_oscillators_alone_do_not_meet_the_criterion():
    task = tasks.make("quadruped")  # 10 s episodes, as training runs them
    m = jax.jit(task.metrics)(task.x0)
    # it trots, stays up and keeps the 0.5 Hz cycle, but at about 0.12 m/s, not 0.18
    assert not bool(m["fell"]) and float(m["step_frequency_hz"]) == pytest.approx(0.5, abs=0.01)
    assert 0.05 < float(m["speed_mps"]) < 0.18
    assert not bool(task.criterion(m))
