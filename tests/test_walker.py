"""The MJX five-link walker: model, Brax interface, tuned physics, DMP gait, cost."""

import math
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from oracles import replay_c_mujoco
from shared import SHORT, walker_env, walker_short_episode

brax_envs = pytest.importorskip("brax.envs")
import jaxdmp_envs  # noqa: E402,F401  (registers the Brax environments)
from jaxdmp_envs import common, walker  # noqa: E402

from jaxdmp import es, tasks  # noqa: E402


@pytest.fixture(scope="module")
def env():
    return walker_env()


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
    # the metrics read each joint's angle from its qpos address
    np.testing.assert_array_equal(m.jnt_qposadr[m.actuator_trnid[:, 0]], walker.JOINT_QPOS)
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in m.actuator_trnid[:, 0]
            ] == list(walker.JOINTS)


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
    assert e.observation_size == 13
    # actions map linearly onto the joint ranges and back
    q = jnp.asarray([0.1, -0.2, -1.0, -0.3])
    np.testing.assert_allclose(e.targets_from_action(e.action_from_targets(q)), q, atol=1e-6)
    # Brax's trainers wrap it (vmap, episode length, auto-reset) and step it: one
    # compile, with the reset and one step body
    from brax.envs.wrappers import training

    wrapped = training.wrap(e, episode_length=2, action_repeat=1)

    def three_steps(keys):  # the third is past the episode length: truncated and reset
        def body(s, _):
            s = wrapped.step(s, jnp.zeros((3, 4)))
            return s, (s.obs, s.reward, s.done, s.info["truncation"], s.info["steps"])

        s0 = wrapped.reset(keys)
        return s0.obs, jax.lax.scan(body, s0, None, length=3)[1]

    obs0, (obs, reward, done, truncation, steps) = jax.jit(three_steps)(
        jax.random.split(jax.random.PRNGKey(2), 3))  # raw keys, as Brax passes them
    assert obs0.shape == (3, 13) and obs.shape == (3, 3, 13) and reward.shape == (3, 3)
    assert np.all(np.isfinite(np.asarray(obs)))
    assert np.all(np.asarray(done[0]) == 0.0)  # standing, not fallen after one step
    assert np.all(np.asarray(truncation[1]) == 1.0) and np.all(np.asarray(done[1]) == 1.0)
    np.testing.assert_array_equal(steps, [[1] * 3, [2] * 3, [1] * 3])  # reset, one more


def test_reset_puts_the_lower_foot_on_the_floor(env):
    q = jnp.asarray([0.5, -0.2, -0.8, 0.0])
    _, foot_h, fallen = jax.jit(lambda q: env.observe(env.reset_to(q).pipeline_state))(q)
    assert float(jnp.min(foot_h)) == pytest.approx(0.0, abs=1e-5) and float(jnp.max(foot_h)) > 0.01
    assert not bool(fallen)


@pytest.mark.reference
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
    w = jnp.asarray(walker.hand_tuned_weights(walker.REPORT))  # stands for 2.5 s
    rec, q = walker_short_episode(w, walker.REPORT)
    ref = replay_c_mujoco(common.load_mj_model(walker.XML, tuned=False), rec.qpos[0], q,
                                 env.n_frames)
    mjx_q = np.asarray(rec.qpos[-1])
    np.testing.assert_allclose(mjx_q[:2], ref[:2], atol=0.005)
    np.testing.assert_allclose(mjx_q[2:], ref[2:], atol=0.03)


@pytest.mark.parametrize("gait", [walker.SYMMETRIC, walker.REPORT], ids=lambda g: g.name)
def test_gait_targets_are_a_limit_cycle_of_the_right_period(gait):
    w = jnp.asarray(walker.hand_tuned_weights(gait))
    assert w.shape == gait.weight_shape
    dt = 0.01
    q = np.asarray(walker.gait_targets(w, 2 * round(walker.PERIOD / dt), dt, gait))
    period = round(walker.PERIOD / dt)
    np.testing.assert_allclose(q[:period], q[period:2 * period], atol=1e-3)
    # the legs are half a cycle apart, and the hips swing about the goal
    np.testing.assert_allclose(q[: period // 2, 0], q[period // 2: period, 1], atol=1e-3)
    assert abs(q[:, 0].mean() - gait.goal[0]) < 0.02


def test_symmetric_gait_is_one_leg_copied_half_a_cycle_later():
    """Any weights, however uneven: the right leg's targets are the left leg's
    shifted by half a cycle, and every target lies inside the squash's range, which
    lies inside the joint ranges."""
    w = jnp.asarray(3.0 * jax.random.normal(jax.random.key(3), walker.SYMMETRIC.weight_shape))
    dt = 0.01
    half = round(walker.PERIOD / dt / 2)
    q = np.asarray(walker.gait_targets(w, 4 * half, dt))
    np.testing.assert_allclose(q[half:, [1, 3]], q[:-half, [0, 2]], atol=1e-4)
    low, high = walker.TARGET_LOW.astype(np.float32), walker.TARGET_HIGH.astype(np.float32)
    assert np.all(q >= low) and np.all(q <= high)
    assert np.all(walker.TARGET_LOW >= walker.Q_MIN + walker.TARGET_MARGIN)
    assert np.all(walker.TARGET_HIGH <= walker.Q_MAX - walker.TARGET_MARGIN)
    assert np.all(walker.TARGET_HIGH[2:] == -walker.KNEE_BEND)  # knees stay bent
    # large weights reach far beyond the ranges before the squash
    raw = np.asarray(walker.gait_targets(w, 4 * half, dt, walker.Gait("raw", True, False, 8)))
    assert np.any(raw < walker.Q_MIN) and np.any(raw > walker.Q_MAX)


def test_squash_is_the_identity_inside_and_bounded_outside():
    lo, hi = np.float32(-0.3), np.float32(1.5)
    y = jnp.linspace(-10.0, 10.0, 20001)
    q = walker.squash(y, lo, hi)
    assert float(q.min()) >= lo and float(q.max()) <= hi  # float32 reaches them far out
    # monotone (to float32 rounding where it saturates), so rankings keep their order
    assert np.all(np.diff(np.asarray(q)) > -2e-6)
    assert np.all(np.diff(np.asarray(q)[(y > lo - 0.1) & (y < hi + 0.1)]) > 0)
    inside = (y > lo + 0.3) & (y < hi - 0.3)  # six softnesses from the bounds
    np.testing.assert_allclose(q[inside], y[inside], atol=1e-3)
    # smooth: the derivative is continuous and in (0, 1]
    d = jax.vmap(jax.grad(lambda v: walker.squash(v, lo, hi)))(y)
    assert float(d.min()) >= 0.0 and float(d.max()) <= 1.0 + 1e-6


@pytest.mark.parametrize("gait", [walker.SYMMETRIC, walker.REPORT], ids=lambda g: g.name)
def test_imitation_reproduces_the_reference_gait(gait):
    w = walker.imitation_weights(gait)
    assert w.shape == gait.weight_shape
    dt = 0.01
    n = round(walker.PERIOD / dt)
    t = walker.START_PHASE / (2 * math.pi) * walker.PERIOD + np.arange(n + 1) * dt
    ref = walker.reference_gait(t, gait)

    def rmse(weights):
        q = np.asarray(walker.gait_targets(jnp.asarray(weights), n, dt, gait))
        return np.sqrt(np.mean((q - ref) ** 2))

    # K = 4 von Mises functions cannot draw the knee's half-sine exactly; the fit is
    # within 0.15 rad and closer to the reference than the hand-tuned weights
    assert rmse(w) < 0.15 and rmse(w) < rmse(walker.hand_tuned_weights(gait))


def test_population_of_episodes_in_one_jitted_call(env):
    w0 = jnp.asarray(walker.hand_tuned_weights())
    pop = w0 + 0.05 * jax.random.normal(jax.random.key(0), (4,) + w0.shape)

    def metrics(w):
        return walker.metrics(*walker.episode(env, w, SHORT), SHORT)

    m = jax.jit(jax.vmap(metrics))(pop)
    assert m["distance_m"].shape == (4,) and np.all(np.isfinite(np.asarray(m["distance_m"])))
    # chunked evaluation (as training does it) gives the same physics
    chunked = jax.jit(lambda p: jax.lax.map(lambda w: metrics(w)["distance_m"], p,
                                            batch_size=2))(pop)
    np.testing.assert_allclose(chunked, m["distance_m"], atol=1e-3)
    # the batched call equals single calls (same physics per candidate)
    single = jax.jit(walker.metrics, static_argnums=2)(*walker_short_episode(pop[1]), SHORT)
    assert float(single["distance_m"]) == pytest.approx(float(m["distance_m"][1]), abs=1e-3)


def test_hand_tuned_start_does_not_meet_the_criterion(env):
    """The report's start falls within 4 s. The symmetric gait's start walks from rest
    (it is chosen so, scripts/walker_starts.py), but not from every pushed start, so the
    criterion still needs training."""
    cfg = walker.GaitConfig(t_max=4.0)
    w = jnp.asarray(walker.hand_tuned_weights(walker.REPORT))
    m = walker.metrics(*jax.jit(lambda w: walker.episode(env, w, cfg, gait=walker.REPORT))(w),
                       cfg)
    assert bool(m["fell"]) and float(m["stable_time_s"]) < 4.0
    assert not bool(walker.walks(m))
    task = tasks.make("walker", physics="native")
    m = task.metrics(task.x0)
    assert bool(m["walks"]) and float(m["speed_mps"]) >= 0.4
    assert float(m["walks_pushed_fraction"]) < 1.0
    assert not bool(task.criterion(m))


def _record(x, fallen_at=None, n=100, nan_at=None, lead=(0.1, 0.1), period=25, hips=0.3,
            knees=-0.5, pitch=0.0):
    """Synthetic episode: root moving along x (n + 1,), feet alternating touchdowns.

    Left foot down on [0, 25) and [50, 75), right foot down on [25, 50) and [75, 100]
    (``period`` instants each). At its touchdown the landing foot is ``lead`` (left,
    right) m ahead of the root and the other foot as far behind, so each step is
    2 lead. Joints sit at ``hips`` and ``knees`` rad (scalars or (n + 1,) arrays) and
    the torso at ``pitch`` rad.
    """
    qpos = np.zeros((n + 1, 7), np.float32)
    qpos[:, 0] = x
    qpos[:, 2] = pitch
    qpos[:, walker.JOINT_QPOS[:2]] = np.reshape(hips, (-1, 1))
    qpos[:, walker.JOINT_QPOS[2:]] = np.reshape(knees, (-1, 1))
    t = np.arange(n + 1)
    left_down = (t // period) % 2 == 0
    foot_h = np.stack([np.where(left_down, 0.0, 0.05), np.where(left_down, 0.05, 0.0)], -1)
    foot_x = np.stack([x + np.where(left_down, lead[0], -lead[1]),
                       x + np.where(left_down, -lead[0], lead[1])], -1)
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


def _targets(n=100, hips=0.3, knees=-0.5):
    q = np.empty((n + 1, 4), np.float32)
    q[:, :2], q[:, 2:] = hips, knees
    return jnp.asarray(q)


CFG1 = walker.GaitConfig(t_max=1.0, dt=0.01)
X1 = np.linspace(0.0, 0.5, 101)  # 0.5 m/s


def test_gait_metrics_on_a_known_trajectory():
    m = walker.metrics(_record(X1), _targets(), CFG1)
    assert not bool(m["fell"]) and float(m["stable_time_s"]) == 1.0
    assert float(m["distance_m"]) == pytest.approx(0.5)
    assert int(m["n_touchdowns"]) == 4  # t = 25 (right), 50 (left), 75 (right), 100 (left)
    assert float(m["step_length_m"]) == pytest.approx(0.2, abs=1e-6)  # landing foot 0.2 m ahead
    assert float(m["step_length_left_m"]) == pytest.approx(0.2, abs=1e-6)
    assert float(m["step_length_right_m"]) == pytest.approx(0.2, abs=1e-6)
    assert float(m["alternation"]) == 1.0
    assert float(m["limit_fraction_max"]) == 0.0 and float(m["targets_outside_fraction"]) == 0.0
    assert float(m["pitch_rms_rad"]) == 0.0
    assert bool(walker.walks(m))
    m = walker.metrics(_record(X1, fallen_at=60), _targets(), CFG1)
    assert bool(m["fell"]) and float(m["stable_time_s"]) == pytest.approx(0.6)
    assert float(m["distance_m"]) == pytest.approx(X1[59]) and int(m["n_touchdowns"]) == 2
    assert not bool(walker.walks(m))


def test_gait_quality_measures_count_the_instants_before_a_fall():
    t = np.arange(101)
    # the left hip at its upper limit for the first 30 instants, the torso pitched
    # by 0.3 rad for the first 60; the walker falls at 60
    hips = np.where(t < 30, walker.Q_MAX[0] - 0.01, 0.3)
    pitch = np.where(t < 60, 0.3, 0.0)
    targets = np.asarray(_targets()).copy()
    targets[:15, 2] = 0.1  # a knee target beyond its upper bound (0) for 15 instants
    rec = _record(X1, fallen_at=60, hips=hips, pitch=pitch)
    m = walker.metrics(rec, jnp.asarray(targets), CFG1)
    assert float(m["limit_fraction_hip_left"]) == pytest.approx(30 / 60)
    assert float(m["limit_fraction_hip_right"]) == pytest.approx(30 / 60)
    assert float(m["limit_fraction_knee_left"]) == 0.0
    assert float(m["limit_fraction_max"]) == pytest.approx(0.5)
    assert float(m["targets_outside_fraction"]) == pytest.approx(15 / 60 / 4)
    assert float(m["pitch_rms_rad"]) == pytest.approx(0.3, rel=1e-5)


def test_alternation_of_touchdowns():
    def alt(seq):  # seq of feet (0 left, 1 right, 2 both at once) -> alternation
        td = np.zeros((len(seq), 2), bool)
        for i, f in enumerate(seq):  # -1: no touchdown at that instant
            td[i, [0, 1] if f == 2 else [f] if f >= 0 else []] = True
        return float(walker.alternation(jnp.asarray(td)))

    assert alt([0, 1, 0, 1, 0]) == 1.0
    assert alt([0, 0, 1, 1]) == pytest.approx(1 / 3)
    assert alt([0, 0, 0]) == 0.0
    assert alt([0]) == 0.0 and alt([]) == 0.0
    assert alt([2, 0]) == 1.0  # left and right at once (left first), then left
    assert alt([2, 1]) == pytest.approx(1 / 2)  # left, right, then right again
    # instants without touchdowns in between change nothing
    assert alt([0, -1, 1, -1, -1, 0]) == 1.0


def test_a_synthetic_scoot_fails_the_criterion():
    """The scoot that the old criterion passed: the walker reaches 0.5 m/s without
    falling, but the left foot always lands 0.86 m ahead of the right and the right
    lands 0.70 m behind the left (it never passes it), and the right hip rests at its
    lower limit 80% of the time with its targets beyond it."""
    t = np.arange(101)
    hips_r = np.where(t % 10 < 8, walker.Q_MIN[1] + 0.005, 0.0)
    rec = _record(X1, lead=(0.43, -0.35))
    qpos = np.asarray(rec.qpos).copy()
    qpos[:, walker.JOINT_QPOS[1]] = hips_r
    rec = rec._replace(qpos=jnp.asarray(qpos))
    targets = np.asarray(_targets()).copy()
    targets[:, 1] = walker.Q_MIN[1] - 0.2
    m = walker.metrics(rec, jnp.asarray(targets), CFG1)
    assert float(m["step_length_left_m"]) == pytest.approx(0.86, abs=1e-5)
    assert float(m["step_length_right_m"]) == pytest.approx(-0.70, abs=1e-5)
    assert float(m["limit_fraction_hip_right"]) == pytest.approx(81 / 101, abs=0.01)
    assert float(m["targets_outside_fraction"]) == pytest.approx(0.25)
    assert not bool(m["fell"]) and float(m["speed_mps"]) >= 0.4  # the old criterion's test
    assert not bool(walker.walks(m))
    walk = walker.metrics(_record(X1), _targets(), CFG1)
    assert float(walker.cost_from_metrics(m, CFG1)) > float(walker.cost_from_metrics(walk, CFG1))


@pytest.mark.parametrize("fault, value", [
    ("alternation", 0.85),  # a foot lands twice in a row now and then
    ("step_length_left_m", 0.09),  # a foot shuffles
    ("step_length_right_m", 0.13),  # 0.2 against 0.13: the steps differ by 35%
    ("limit_fraction_max", 0.11),  # a joint rests at its limit
    ("targets_outside_fraction", 0.001),  # one target in a thousand is clipped
    ("pitch_rms_rad", 0.36),  # the torso lurches
    ("speed_mps", 0.39),
])
def test_each_threshold_of_the_walking_criterion(fault, value):
    m = walker.metrics(_record(X1), _targets(), CFG1)
    assert bool(walker.walks(m))
    assert not bool(walker.walks({**m, fault: jnp.asarray(value)}))
    # the cost's gait penalty rises with each fault it measures
    if fault not in ("speed_mps", "targets_outside_fraction"):
        assert float(walker.gait_penalty({**m, fault: jnp.asarray(value)})) > float(
            walker.gait_penalty(m))


def test_cost_signs_reward_progress_and_stability():
    walk = dict(alternation=1.0, limit_fraction_max=0.0, step_length_left_m=0.2,
                step_length_right_m=0.2, pitch_rms_rad=0.0)
    base = dict(step_progress_m=0.2, stable_time_s=5.0, distance_m=1.0, diverged=False, **walk)
    base = {k: jnp.asarray(v) for k, v in base.items()}
    j0 = float(walker.cost_from_metrics(base))
    for key, more in [("step_progress_m", 0.3), ("stable_time_s", 8.0), ("distance_m", 3.0)]:
        assert float(walker.cost_from_metrics({**base, key: jnp.asarray(more)})) < j0, key
    # an ideal walk has no gait penalty: J is the report's three terms
    assert float(walker.gait_penalty(base)) == 0.0
    assert j0 == pytest.approx(-0.6 * 0.2 + 0.2 * 5.0 - 0.1 * 1.0)
    pitched = {**base, "pitch_rms_rad": jnp.asarray(0.2)}
    assert float(walker.cost_from_metrics(pitched)) == pytest.approx(j0 + 0.2)


def test_diverged_episode_gets_the_penalty_and_training_goes_on():
    cfg = walker.GaitConfig(t_max=1.0, dt=0.01)
    m = walker.metrics(_record(np.linspace(0, 0.5, 101), nan_at=40), _targets(), cfg)
    assert bool(m["diverged"]) and bool(m["fell"])
    assert float(walker.cost_from_metrics(m, cfg)) == walker.DIVERGED_COST
    # a NaN cost never reaches the CMA-ES state
    opt = es.cma_es(jnp.zeros(3), sigma=0.5, popsize=6)
    state = es.init(opt, jnp.zeros(3), jax.random.key(0))
    cost = es.stochastic(lambda x, key: jnp.where(x[0] > 0, jnp.nan, jnp.sum(x**2)))
    state, g = es.generation(opt, cost, state, jax.random.key(1))
    assert np.all(np.isfinite(np.asarray(state.mean))) and int(g.n_failed) > 0


def test_wrong_parameter_size_is_a_clear_error():
    with pytest.raises(ValueError, match=r"\(\.\.\., 2, 8\)"):
        walker.gait_targets(jnp.zeros((4, 4)), 10, 0.01)
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 4\)"):
        walker.gait_targets(jnp.zeros((4, 3)), 10, 0.01, walker.REPORT)
    with pytest.raises(ValueError, match="16 parameters"):
        walker.gait_targets(jnp.zeros(16), 10, 0.01, walker.REPORT)


def test_registered_training_task():
    assert {"walker", "walker_report"} <= set(tasks.names())
    task = tasks.make("walker", t_max=1.0)
    assert task.x0.shape == (2, 8) and task.final == "mean" and "symmetric" in task.describe
    assert task.cost.keyed and task.cost.host is None
    report = tasks.make("walker_report", t_max=1.0)
    assert report.x0.shape == (4, 4) and "report" in report.describe
    # each gait's documented step size: the symmetric gait's weights move the joints
    # directly, and sigma = 0.2 sent 1 seed in 5 to a backward gait (walker page)
    assert task.sigma == walker.SYMMETRIC.sigma == 0.1 and report.sigma == 0.2
    with pytest.raises(ValueError, match="init"):
        tasks.make("walker", init="nope")
    with pytest.raises(ValueError, match="gait"):
        tasks.make("walker", gait="nope")
    # the cost and the criterion's metrics are one episode function (the check can run
    # in a generation's batch), except where the cost's episodes are another's
    assert task.episodes is not None and task.metrics.fn == task.episodes.metrics
    assert tasks.make("walker", t_max=1.0, randomize=True).episodes is None
    assert tasks.make("walker", t_max=1.0, physics="native").episodes is None


def test_the_check_in_a_generations_batch_is_the_check_alone():
    """The criterion's five episodes of the mean, run beside a population's on two
    devices, give the metrics that the check alone gives."""
    task = tasks.make("walker", t_max=1.0)
    opt = es.cma_es(task.x0, sigma=task.sigma, popsize=2)
    state = es.init(opt, task.x0, jax.random.key(0))
    key = jax.random.key(1)
    _, m, metrics = jax.jit(lambda s: es.generation_checked(
        opt, task.episodes, s, key, lambda s: s.mean.reshape(task.x0.shape),
        es.population_mesh()))(state)
    want = jax.jit(task.metrics)(task.x0)
    assert set(metrics) == set(want)
    for k in want:
        np.testing.assert_allclose(metrics[k], want[k], rtol=1e-4, atol=1e-5, err_msg=k)
    assert np.isfinite(float(m.best_cost))


def test_video_renders_offscreen(env, tmp_path):
    rec, _ = walker_short_episode(jnp.asarray(walker.hand_tuned_weights()))
    path = common.render_video(env.mj_model, np.asarray(rec.qpos[:30]), 0.01, tmp_path / "g.gif",
                               fps=30, size=(120, 160))
    import imageio.v2 as imageio

    frames = imageio.mimread(path)
    assert len(frames) == 10 and frames[0].shape[:2] == (120, 160)
    assert np.asarray(frames[0]).std() > 1.0  # not a blank image


@pytest.mark.parametrize("encoder", ["ffmpeg", "missing"])
def test_the_video_is_an_mp4_or_a_gif_without_an_encoder(env, tmp_path, monkeypatch, capsys,
                                                         encoder):
    """The outputs' video is an H.264 MP4 of every frame at 20 fps; without
    imageio-ffmpeg (hidden from the import), the same frames as a GIF with one line that
    says so; "none" writes no video."""
    import imageio.v2 as imageio

    rec, _ = walker_short_episode(jnp.asarray(walker.hand_tuned_weights()))
    if encoder == "missing":
        monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    paths = common.try_render_video(env.mj_model, np.asarray(rec.qpos[:40]), 0.01,
                                    tmp_path / "gait", "mp4")
    if encoder == "missing":
        assert paths == [str(tmp_path / "gait.gif")]
        assert "no H.264 encoder" in capsys.readouterr().out
    else:
        assert paths == [str(tmp_path / "gait.mp4")]
        meta = imageio.get_reader(paths[0]).get_meta_data()
        assert meta["codec"] == "h264" and meta["fps"] == 20.0
    frames = imageio.mimread(paths[0])
    assert len(frames) == 8 and frames[0].shape[:2] == (360, 480)
    assert common.try_render_video(env.mj_model, np.asarray(rec.qpos[:40]), 0.01,
                                   tmp_path / "none", "none") == []
    assert not list(tmp_path.glob("none*"))
