"""Closed-loop DMP gaits on MJX: without feedback the open-loop episode, a phase reset
lands on its phase, phase coupling pulls the phase to the stepping's at the Kuramoto
rate, and the training tasks and the command take the choice."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax.envs")
from jaxdmp_envs import feedback, quadruped, walker  # noqa: E402

from jaxdmp import cli, tasks, training  # noqa: E402
from jaxdmp.dmp import coupling  # noqa: E402

N = 150  # control steps (1.5 s): a few steps of the walker, quick compiles
SHORT = walker.GaitConfig(t_max=N * 0.01)


@pytest.fixture(scope="module")
def env():
    return walker.Walker()


@pytest.fixture(scope="module")
def loops(env):
    loop = walker.gait_loop(env, kind="phase_reset", cfg=SHORT)
    return {k: dataclasses.replace(loop, feedback=k) for k in feedback.FEEDBACKS}


@pytest.fixture(scope="module")
def episodes(env, loops):
    """The hand-tuned start closed loop: (Episode, targets, phase, touchdown)."""
    w = jnp.asarray(walker.hand_tuned_weights())
    return {k: jax.tree.map(np.asarray, jax.jit(
        lambda w, loop=loops[k]: feedback.episode(env, env.sys, loop, w, N))(w))
        for k in ("phase_reset", "phase_coupling")}


def test_set_phases_are_the_start_gaits_touchdown_phases(loops):
    left, right = loops["phase_reset"].foot_phase
    assert 0.0 <= left < 2 * math.pi
    np.testing.assert_allclose(np.mod(right - left, 2 * math.pi), math.pi, atol=1e-9)


def test_without_feedback_the_targets_are_the_open_loop_ones(env, loops, episodes):
    w = jnp.asarray(walker.hand_tuned_weights())
    q_open = walker.gait_targets(w, N, env.dt)
    q, phase = feedback.open_loop_targets(loops["none"], w, N)
    np.testing.assert_allclose(q, q_open, atol=1e-4)
    np.testing.assert_allclose(np.diff(np.unwrap(phase)), env.dt / walker.TAU, rtol=1e-4)
    # closed loop, the same until the first touchdown
    _, q_reset, _, td = episodes["phase_reset"]
    first = np.argmax(td.any(axis=1))
    assert first > 0
    np.testing.assert_allclose(q_reset[:first + 1], q_open[:first + 1], atol=1e-4)


def test_phase_reset_lands_on_the_feet_phases(env, loops, episodes):
    _, _, phase, td = episodes["phase_reset"]
    k, j = np.nonzero(td)
    assert len(k) >= 3 and set(j) == {0, 1}  # both feet step
    np.testing.assert_allclose(phase[k], np.asarray(loops["phase_reset"].foot_phase)[j],
                               atol=1e-6)
    # between touchdowns the phase runs at 1 / tau
    rate = np.diff(np.unwrap(phase)) / env.dt
    free = ~td[1:].any(axis=1)
    np.testing.assert_allclose(rate[free], 1.0 / walker.TAU, rtol=1e-4)


def test_phase_coupling_pulls_the_phase_at_the_kuramoto_rate(env, loops, episodes):
    """After a touchdown the measured phase runs at 1 / tau from the foot's phase, and
    psi = phi - phi_measured follows tau dpsi = -k sin(psi): tan(psi / 2) decays as
    exp(-k t / tau)."""
    loop = loops["phase_coupling"]
    _, _, phase, td = episodes["phase_coupling"]
    k, j = np.nonzero(td)
    start, stop = k[0], k[1]
    steps = np.arange(start, stop)
    measured = loop.foot_phase[j[0]] + (steps - start) * env.dt / walker.TAU
    psi = np.angle(np.exp(1j * (phase[steps] - measured)))
    t = (steps - start) * env.dt
    # psi starts where the phase was when the foot landed, and decays
    expected = 2 * np.arctan(np.tan(psi[1] / 2) * np.exp(-loop.gain * (t - t[1]) / walker.TAU))
    assert stop - start > 5 and abs(psi[-1]) < abs(psi[1])
    np.testing.assert_allclose(psi[1:], expected[1:], atol=0.02 + 0.02 * abs(psi[1]))


def test_quadruped_loop_without_feedback_is_the_open_loop_trot():
    env = quadruped.Quadruped()
    g = quadruped.gait("trot")
    loop = quadruped.gait_loop(env, g, "none", quadruped.GaitConfig(t_max=0.5))
    w = jnp.asarray(quadruped.oscillator_weights(g))
    q, _ = feedback.open_loop_targets(loop, w, 50)
    np.testing.assert_allclose(q, quadruped.gait_targets(g, w, 50, env.dt), atol=1e-4)
    # the diagonal pairs' touchdowns set phases half a cycle apart
    lf, rf, lh, rh = loop.foot_phase
    assert lf == rh and rf == lh
    np.testing.assert_allclose(np.mod(rf - lf, 2 * math.pi), math.pi, atol=1e-9)


def test_closed_loop_tasks_and_the_command(tmp_path):
    task = tasks.make("walker", t_max=1.0, feedback="phase_reset")
    assert "closed loop (phase_reset)" in task.describe
    costs = jax.jit(jax.vmap(task.cost, in_axes=(0, None)))(
        jnp.stack([task.x0, task.x0 * 0.9]), jax.random.key(0))
    assert costs.shape == (2,) and np.all(np.isfinite(costs))
    with pytest.raises(ValueError, match="MJX"):
        tasks.make("walker", physics="native", feedback="phase_reset")
    with pytest.raises(ValueError, match="feedback"):
        tasks.make("quadruped", feedback="nope")
    out = str(tmp_path / "run")
    assert cli.main(["--env", "walker", "--physics", "native", "--feedback", "phase_reset",
                     "--out", out, "--no-progress"]) == 2
    assert cli.main(["--env", "toy", "--feedback", "phase_reset", "--out", out,
                     "--no-progress"]) == 2
    assert cli.main(["--env", "quadruped", "--physics", "native", "--randomize", "--out", out,
                     "--no-progress"]) == 2
    assert cli.main(["--env", "toy", "--randomize", "--out", out, "--no-progress"]) == 2


def test_closed_loop_outputs_show_the_gait_on_rough_ground(tmp_path):
    """A closed-loop task's outputs add the gait on the evaluation's first rough ground:
    its joint trajectories, plot and video, on a ground that changes the motion (the
    heightfield's contacts differ from the floor's even where it is flat, so the two
    episodes part from the first steps on). The balance loop at its start gains runs the
    start gait, which walks onto the rough part."""
    task = tasks.make("walker", t_max=3.0, feedback="posture,placement")
    paths = task.save_outputs(task.x0, str(tmp_path), training.Jit())
    assert "feedback_gains.json" in {p.rsplit("/", 1)[-1] for p in paths}
    names = {p.rsplit("/", 1)[-1] for p in paths}
    assert {"trajectories.npz", "rough_trajectories.npz", "rough_joint_trajectories.png"} <= names
    flat, rough = (np.load(tmp_path / f) for f in ("trajectories.npz", "rough_trajectories.npz"))
    assert flat["qpos"].shape == rough["qpos"].shape
    assert flat["qpos"][-1, 0] > 1.2  # past the flat start and the ramp, onto the rough ground
    assert np.all(np.isfinite(rough["qpos"])) and rough["qpos"][-1, 0] > 1.2
    assert np.max(np.abs(rough["qpos"][-1] - flat["qpos"][-1])) > 1e-2
    if "gait.mp4" in names:  # where there is offscreen OpenGL: the heightfield is drawn
        import imageio.v2 as imageio

        assert "rough_gait.mp4" in names
        a, b = (imageio.mimread(tmp_path / f) for f in ("gait.mp4", "rough_gait.mp4"))
        assert np.mean(np.abs(a[-1].astype(float) - b[-1].astype(float))) > 1.0


def test_over_the_heightfield_a_hovering_foot_reads_its_height(tmp_path, script):
    """scripts/touchdowns.py: on the floor plane a foot a few millimetres up reads its
    height, which the contact hysteresis holds as down. Over the heightfield (its flat
    start here) MuJoCo reports no contact for such a foot, so the contacts alone would
    see it lift off and touch down again; its height over the surface reads the hover
    instead, and each foot touches down once per cycle, as on the plane."""
    out = tmp_path / "t.json"
    assert script("touchdowns").main(["--env", "walker", "--feedback", "phase_reset",
                                      "--conditions", "nominal", "1 cm, ground 0",
                                      "--t-max", "1.5", "--out", str(out)]) == 0
    plane, rough = json.loads(out.read_text())["rows"]
    assert not plane["rough"] and rough["rough"]
    assert min(plane["hover_reads"]) > 0 and max(plane["no_contact_reads"]) == 0
    assert min(rough["hover_reads"]) > 0 and min(rough["no_contact_reads"]) > 0
    assert sum(plane["within_half_cycle"]) == 0 == sum(rough["within_half_cycle"])
    assert abs(sum(rough["touchdowns"]) - sum(plane["touchdowns"])) <= 1
    with pytest.raises(SystemExit, match="no condition"):
        script("touchdowns").main(["--env", "walker", "--conditions", "2 mm", "--out",
                                   str(out), "--feedback", "phase_reset"])


@pytest.mark.parametrize("robot", ["walker", "quadruped"])
def test_ground_height_is_mujocos_heightfield_surface(robot):
    """The heightfield's surface under a point, as the feedback senses it, is where MuJoCo's
    own ray cast straight down meets the heightfield (its triangulation of each cell),
    on the walker's ground (varying along x) and the quadruped's (along x and y); outside
    the field there is no ground."""
    import mujoco
    from jaxdmp_envs import robustness
    from mujoco import mjx

    r = {"walker": walker.ROBOT, "quadruped": quadruped.ROBOT}[robot]
    env = {"walker": walker.Walker, "quadruped": quadruped.Quadruped}[robot]()
    tm = robustness.terrain_model(env, r.suite)
    tm.hfield_data[:] = robustness.rough_heights(tm, r.suite, 0.02, 0)
    m = mjx.put_model(tm)
    (g,) = feedback.heightfield_geoms(m)
    d = mjx.kinematics(m, mjx.make_data(m))
    md = mujoco.MjData(tm)
    mujoco.mj_kinematics(tm, md)
    x0, x1, half = r.suite.extent
    rng = np.random.default_rng(0)
    xy = np.stack([rng.uniform(x0, x1, 100), rng.uniform(-half, half, 100)], -1)
    z = np.asarray(feedback.ground_height(m, d, g, jnp.asarray(xy, jnp.float32)))
    ray = [1.0 - mujoco.mj_rayHfield(tm, md, g, np.array([x, y, 1.0]), np.array([0.0, 0, -1]))
           for x, y in xy]
    assert np.ptp(z) > 0.02  # rough: the check is not of a flat ground
    np.testing.assert_allclose(z, ray, atol=1e-6)
    assert np.isneginf(feedback.ground_height(m, d, g, jnp.asarray([[x1 + 0.1, 0.0]])))[0]
    assert feedback.heightfield_geoms(env.mj_model) == ()


def test_on_the_plane_the_sensed_distance_is_the_contacts(env):
    """Without a heightfield the feedback reads the contacts alone, unchanged; over a flat
    heightfield at the floor's height, where MuJoCo reports no contact for a hovering
    foot, a foot's sensed distance is its height, as the plane's contact reports it."""
    from jaxdmp_envs import robustness
    from mujoco import mjx

    terrain = mjx.put_model(robustness.terrain_model(env, walker.ROBOT.suite))
    # the reset pose at zero joint angles, lifted 3 mm: both feet hover
    qpos = env.initial_qpos(jnp.zeros(env.sys.nu)).at[env.height_qpos].add(0.003)

    @jax.jit
    def sensed(qpos):
        def on(m):
            d = mjx.make_data(m).replace(qpos=qpos)
            d = mjx.collision(m, mjx.kinematics(m, d))
            return feedback.foot_distances(env, d, m), feedback.contact_distances(env, d)

        return on(env.sys), on(terrain)

    (plane, plane_contacts), (rough, rough_contacts) = map(
        lambda t: tuple(map(np.asarray, t)), sensed(qpos))
    np.testing.assert_array_equal(plane, plane_contacts)
    np.testing.assert_allclose(plane, 0.003, atol=2e-4)
    assert np.all(rough_contacts >= 0.5)  # none reported
    np.testing.assert_allclose(rough, plane, atol=1e-5)


# --- balance feedback: posture, foot placement, slope lean ------------------------------

BALANCE = "posture,placement,lean"


def _plan_and_loop(robot, feedback_terms=BALANCE, **options):
    from jaxdmp_envs import task as gait_tasks

    p = gait_tasks.plan_of(robot, t_max=SHORT.t_max, **options)
    return p, feedback.with_balance(p.loop(feedback_terms), p.env, robot, p.x0)


def _feet_x(env, loop, y):
    """The feet's x (n_feet,) m in the pose of the DMP's positions ``y`` (kinematics)."""
    import mujoco

    mj = env.mj_model
    d = mujoco.MjData(mj)
    d.qpos[:] = mj.qpos0
    d.qpos[env.joint_qpos] = np.asarray(loop.to_targets(jnp.asarray(y, jnp.float32)))
    mujoco.mj_kinematics(mj, d)
    return d.geom_xpos[np.asarray(env.feet), 0].copy()


def test_each_leg_map_moves_its_foot_forward():
    """On the walker, the quadruped's trot (diagonal legs share DoFs) and the dog from its
    file (hips whose positive angle swings the foot back): a positive shift through
    row f of the leg map moves foot f forward and leaves the other legs' joints alone,
    except a leg that shares the hip's DoF."""
    from jaxdmp_envs import task as gait_tasks
    from jaxdmp_envs.robot import Robot

    for robot, options in ((walker.ROBOT, {}), (quadruped.ROBOT, {}),
                           (Robot.from_mjcf(gait_tasks.DOG_XML), {"tuned": True})):
        p, loop = _plan_and_loop(robot, **options)
        legs = np.asarray(loop.balance.legs)
        goal = np.asarray(loop.params(jnp.asarray(p.x0)).goal)
        base = _feet_x(p.env, loop, goal)
        for f, row in enumerate(legs):
            moved = _feet_x(p.env, loop, goal + 0.05 * row) - base
            assert moved[f] > 0.005, (robot.name, f, moved)
            shared = [k for k, r in enumerate(legs) if np.any((r != 0) & (row != 0))]
            others = [k for k in range(len(legs)) if k not in shared]
            np.testing.assert_allclose(moved[others], 0.0, atol=1e-6)


def test_the_sensed_pitch_is_against_gravity(env):
    """The trunk's pitch is measured from the vertical (gravity), as an IMU gives it: on
    the suite's +6 degree slope the walker standing square to the floor leans back by 6
    degrees."""
    from jaxdmp_envs import robustness

    p, loop = _plan_and_loop(walker.ROBOT)
    q0 = jnp.asarray(walker.STAND, jnp.float32)
    g = float(np.linalg.norm(env.mj_model.opt.gravity))

    @jax.jit
    def sensed(gravity):  # (the sensed pitch, the pitch from the floor)
        m = robustness.apply(env.sys, robustness.nominal(env.mj_model)._replace(gravity=gravity))
        d0 = robustness.start(env, m, q0)
        return feedback._Sensing(env, m, loop.balance, loop.dt, jnp.float32).pitch(d0), d0.qpos[2]

    for degrees in (0.0, 6.0, -3.0):
        pitch, floor = sensed(jnp.asarray(robustness.slope_gravity(g, degrees)))
        np.testing.assert_allclose(pitch, float(floor) + math.radians(degrees), atol=1e-5)


def test_the_contact_slope_reads_the_slope_from_the_first_instant(env):
    """With ``contact_slope`` the slope estimate comes from the stance feet's contact
    normals: the walker standing on the suite's slopes reads each slope from its start,
    where the touchdown estimate reads 0 until a foot lands, and keeps it while it
    stands; the term alone, without a balance term to read it, is an error."""
    from jaxdmp_envs import robustness

    p, loop = _plan_and_loop(walker.ROBOT)
    q0 = jnp.asarray(walker.STAND, jnp.float32)
    g = float(np.linalg.norm(env.mj_model.opt.gravity))

    @jax.jit
    def sensed(gravity):  # (contact estimate at the start, after a step; touchdown's)
        m = robustness.apply(env.sys, robustness.nominal(env.mj_model)._replace(gravity=gravity))
        d0 = robustness.start(env, m, q0)
        on = feedback._Sensing(env, m, loop.balance, loop.dt, jnp.float32, from_contacts=True)
        felt = on.start(d0)
        down = feedback.foot_distances(env, d0, m) < feedback.DOWN
        later = on.update(felt._replace(slope=jnp.zeros(())), d0, down, down, down & False)
        plain = feedback._Sensing(env, m, loop.balance, loop.dt, jnp.float32).start(d0)
        return felt.slope, later.slope, plain.slope

    for degrees in (0.0, 6.0, -3.0):
        start, later, plain = sensed(jnp.asarray(robustness.slope_gravity(g, degrees)))
        np.testing.assert_allclose(start, math.radians(degrees), atol=1e-5)
        np.testing.assert_allclose(later, feedback.CONTACT_SLOPE_RATE * math.radians(degrees),
                                   atol=1e-5)  # one control step's share, from 0
        assert float(plain) == 0.0
    assert feedback.canonical("contact_slope,lean,posture") == "posture,lean,contact_slope"
    with pytest.raises(ValueError, match="combine it with one of posture"):
        feedback.parse_feedback("phase_coupling,contact_slope")


def test_the_slope_shift_moves_every_joint_by_its_gain_and_the_slope():
    """``slope_shift`` adds, to the other balance terms, each DMP DoF's goal shift
    ``k_slope[j] slope`` from the slope estimate; the walker's gains are its four
    joints'."""
    p, loop = _plan_and_loop(walker.ROBOT, "posture,slope_shift")
    names = [g.name for g in loop.balance.gains]
    assert names[-4:] == [f"k_slope[{j}]" for j in range(4)]
    k = np.array([0.4, -0.2, 0.1, 0.3])
    gain = dict(zip(names, [0.0, 0.0, 0.0, *k], strict=True))
    z = jnp.zeros(())
    felt = feedback.Felt(z, z, z, z, z, jnp.asarray(0.08))
    parts = feedback._balance_terms(loop.balance, loop.terms, gain, felt,
                                    jnp.asarray([True, False]))
    assert [type(c).__name__ for c in parts] == ["Posture", "SlopeShift"]
    np.testing.assert_allclose(parts[1].shift(), 0.08 * k, rtol=1e-6)
    np.testing.assert_array_equal(parts[0].shift(), np.zeros(2))  # kp = kd = 0


def test_the_slip_response_slows_the_gait_where_the_feet_slide(env):
    """``slip`` learns ``k_step`` and ``k_cadence`` after the other balance gains. With
    both 0 the walker runs the gait without it (to float32 rounding: the extra sensing
    changes how XLA fuses the step). With ``k_cadence`` > 0 each control step's phase
    advance is ``dt / tau (1 - k_cadence slip)``, so the slip estimate can be read back
    from the phase: it is positive, and on ground of friction 0.3 the feet slide faster
    than on the nominal ground (0.154 against 0.075 m/s on average, measured)."""
    from jaxdmp_envs import robustness

    p, loop = _plan_and_loop(walker.ROBOT, "posture,slip")
    names = [g.name for g in loop.balance.gains]
    assert names == ["kp", "kd", "pitch_ref", "k_step", "k_cadence"]
    _, base = _plan_and_loop(walker.ROBOT, "posture")
    w = jnp.asarray(p.x0)
    nominal = robustness.nominal(env.mj_model)
    slippery = nominal._replace(friction=nominal.friction * 0.3)

    def runner(loop):
        return jax.jit(lambda g, c: feedback.episode(env, env.sys, loop, {"weights": w,
                                                                          "gains": g}, N, c))

    run = runner(loop)
    zero = np.asarray(run(jnp.zeros(5), nominal)[1])
    np.testing.assert_allclose(zero, np.asarray(runner(base)(jnp.zeros(3), nominal)[1]),
                               atol=1e-4)
    k = 1.0  # s/m
    gains = jnp.zeros(5).at[4].set(k / loop.balance.gains[4].scale)
    mean_slip = {}
    for name, c in (("nominal", nominal), ("mu 0.3", slippery)):
        phase = np.unwrap(np.asarray(run(gains, c)[2]))
        rate = np.diff(phase) * float(loop.params(w).tau) / loop.dt
        slip = (1.0 - rate) / k  # m/s, the estimate each step ran on
        assert slip.min() > -1e-3 and slip.max() <= coupling.SlipResponse.MAX_SLOWING / k + 1e-3
        mean_slip[name] = float(slip.mean())
    assert 0.0 < mean_slip["nominal"] and mean_slip["mu 0.3"] > 1.5 * mean_slip["nominal"]


def test_balance_with_zero_gains_is_the_open_loop_gait_and_gains_act(env):
    """Gains of zero run the open-loop gait exactly; posture and placement gains change
    the targets of the hips only, and only once the feet are down."""
    p, loop = _plan_and_loop(walker.ROBOT)
    w = jnp.asarray(p.x0)
    gains = jnp.asarray(feedback.initial_gains(loop, p.speed))
    run = jax.jit(lambda x: feedback.episode(env, env.sys, loop, x, N)[1])
    open_q = feedback.open_loop_targets(dataclasses.replace(loop, feedback="none", balance=None),
                                        w, N)[0]
    np.testing.assert_array_equal(run({"weights": w, "gains": gains}), np.asarray(
        jax.jit(lambda w: feedback.episode(env, env.sys, dataclasses.replace(
            loop, feedback="none", balance=None), w, N)[1])(w)))
    np.testing.assert_allclose(run({"weights": w, "gains": gains}), open_q, atol=1e-4)
    shifted = np.asarray(run({"weights": w, "gains": gains + 0.5}))
    diff = np.abs(shifted - np.asarray(open_q))
    assert diff[:, :2].max() > 0.05  # the hips move
    assert diff[:, 2:].max() < diff[:, :2].max()  # the knees only through the motion


def test_balance_tasks_learn_the_gains_and_bad_input_is_one_line(tmp_path, capsys):
    from jaxdmp_envs import task as gait_tasks

    task = tasks.make("walker", t_max=1.0, feedback="slope_shift,placement,posture,phase_coupling")
    assert "closed loop (phase_coupling,posture,placement,slope_shift)" in task.describe
    names = [g.name for g in feedback.gains_of("posture,placement")]
    assert names == ["kp", "kd", "pitch_ref", "cd", "cv", "offset_ref", "velocity_ref"]
    # the slope shift learns one gain per DMP DoF (the walker's four joints)
    assert [g.name for g in feedback.gains_of("slope_shift", n_dofs=4)] == [
        "k_slope[0]", "k_slope[1]", "k_slope[2]", "k_slope[3]"]
    assert task.x0["weights"].shape == (2, 8) and task.x0["gains"].shape == (11,)
    x = jax.tree.map(lambda a: jnp.stack([a, a + 0.1]), task.x0)
    costs = jax.jit(jax.vmap(task.cost, in_axes=(0, None)))(x, jax.random.key(0))
    assert costs.shape == (2,) and np.all(np.isfinite(costs)) and costs[0] != costs[1]
    task = tasks.make("walker", t_max=1.0, feedback="posture,placement")
    assert task.x0["gains"].shape == (7,)
    # the gains, in their units
    loop = feedback.with_balance(walker.gait_loop(walker.Walker(), kind="posture,placement",
                                                  cfg=SHORT), walker.Walker(), walker.ROBOT,
                                 task.x0["weights"])
    path = gait_tasks.write_gains(tmp_path / "g.json", loop, task.x0)
    import json

    saved = json.loads(open(path).read())
    assert list(saved) == names and saved["velocity_ref"]["value"] == pytest.approx(0.4)
    # --init: an open-loop run's weights start the gains at theirs; a wrong shape is named
    np.savez(tmp_path / "open.npz", params=np.asarray(task.x0["weights"]) * 0.5)
    warm = tasks.make("walker", t_max=1.0, feedback="posture,placement",
                      init=str(tmp_path / "open.npz"))
    np.testing.assert_allclose(warm.x0["weights"], np.asarray(task.x0["weights"]) * 0.5)
    np.testing.assert_array_equal(warm.x0["gains"], task.x0["gains"])
    np.savez(tmp_path / "bad.npz", weights=np.asarray(task.x0["weights"]), gains=np.zeros(3))
    out = str(tmp_path / "run")
    capsys.readouterr()
    for flags in (["--feedback", "posture,wobble"],
                  ["--feedback", "posture,posture"],
                  ["--feedback", "posture", "--physics", "native"],
                  ["--feedback", "posture,placement", "--init", str(tmp_path / "bad.npz")],
                  ["--feedback", "posture", "--init", str(tmp_path / "missing.npz")],
                  ["--conditions", "3"], ["--fall-penalty", "2"], ["--speed-cap", "0.7"],
                  ["--friction-cap", "0.4"], ["--randomize", "--friction-cap", "0"],
                  ["--condition-weights", "slope=3"],
                  ["--randomize", "--condition-weights", "slope"],
                  ["--randomize", "--condition-weights", "slope=3,slope=2"],
                  ["--randomize", "--condition-weights", "ice=2"],
                  ["--randomize", "--condition-weights", "slope=-1"]):
        assert cli.main(["--env", "walker", *flags, "--out", out, "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err


def test_a_slope_schedule_blends_the_gaits_by_the_slope_estimate(env, loops):
    """``scheduled_params`` is the flat gait at slope 0, the uphill or downhill gait from
    their slopes on, and the linear blend between (with a dead band, from its edge); a
    schedule of the gait with itself runs the gait's own episode (to float rounding); bad
    schedules are errors."""
    p, loop = _plan_and_loop(walker.ROBOT, "posture,placement,lean")
    scales = np.array([g.scale for g in loop.balance.gains], np.float32)
    flat = dict(weights=np.asarray(p.x0, np.float32),
                gains=np.full(len(scales), 0.1, np.float32))
    up = dict(weights=flat["weights"] + 0.2, gains=flat["gains"] + 1.0)
    down = dict(weights=flat["weights"] - 0.4, gains=flat["gains"] - 2.0)
    x = jax.tree.map(jnp.asarray, feedback.slope_schedule(flat, up, down, 0.1, -0.05))
    blend = jax.jit(lambda s: feedback.scheduled_params(loop, x, s))
    for slope, a, b in ((0.0, 0, 0), (0.05, 0.5, 0), (0.1, 1, 0), (0.3, 1, 0),
                        (-0.025, 0, 0.5), (-0.05, 0, 1), (-0.2, 0, 1)):
        w, g = blend(jnp.asarray(slope, jnp.float32))
        np.testing.assert_allclose(w, flat["weights"] + 0.2 * a - 0.4 * b, atol=1e-6)
        np.testing.assert_allclose(g, (flat["gains"] + 1.0 * a - 2.0 * b) * scales,
                                   atol=1e-6)
    # a dead band d: the flat gait within it, then the blend from there to the slopes
    xd = jax.tree.map(jnp.asarray, feedback.slope_schedule(flat, up, down, 0.1, -0.05, 0.02))
    assert "dead_band" not in x and float(xd["dead_band"]) == pytest.approx(0.02)
    for slope, a, b in ((0.02, 0, 0), (-0.02, 0, 0), (0.06, 0.5, 0), (0.1, 1, 0),
                        (-0.035, 0, 0.5), (-0.05, 0, 1)):
        w, g = feedback.scheduled_params(loop, xd, jnp.asarray(slope, jnp.float32))
        np.testing.assert_allclose(w, flat["weights"] + 0.2 * a - 0.4 * b, atol=1e-6)
        np.testing.assert_allclose(g, (flat["gains"] + 1.0 * a - 2.0 * b) * scales,
                                   atol=1e-6)
    for band in (-0.01, 0.05):
        with pytest.raises(ValueError, match="dead band must be >= 0"):
            feedback.slope_schedule(flat, up, down, 0.1, -0.05, band)
    run = jax.jit(lambda x: feedback.episode(env, env.sys, loop, x, N)[1])
    # the same gait, its parameters made inside the scan: float rounding apart (4e-7 rad)
    np.testing.assert_allclose(run(feedback.slope_schedule(flat)), run(flat), atol=1e-5)
    # the estimates the flat gait reads: 0 before a touchdown; a band over all of them
    # leaves it unchanged, and without the band its schedule blends in the other gaits
    est = jax.jit(lambda x: feedback.episode(env, env.sys, loop, x, N, estimates=True))(flat)
    slope = np.asarray(est[-1])
    assert slope.shape == (N + 1,) and slope[0] == 0.0 and np.abs(slope).max() > 1e-4
    np.testing.assert_array_equal(est[1], run(flat))  # the episode itself unchanged
    band = float(np.abs(slope).max())
    assert band < 0.1
    np.testing.assert_allclose(run(feedback.slope_schedule(flat, up, down, 0.1, -0.1, band)),
                               run(flat), atol=1e-5)
    assert np.abs(run(feedback.slope_schedule(flat, up, down, 0.1, -0.1)) - run(flat)).max() > 1e-3
    with pytest.raises(ValueError, match="the slope estimate is a balance feedback's"):
        feedback.episode(env, env.sys, loops["phase_reset"], flat["weights"], N, estimates=True)
    with pytest.raises(ValueError, match="up_slope > 0 and down_slope < 0"):
        feedback.slope_schedule(flat, up, down, -0.1, -0.05)
    with pytest.raises(ValueError, match="balance terms"):
        feedback.slope_schedule(flat["weights"])
    with pytest.raises(ValueError, match="needs the slope estimate"):
        feedback.episode(env, env.sys, loops["phase_reset"], feedback.slope_schedule(flat), N)
