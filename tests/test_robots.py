"""Robots from their MJCF files: the description read from the public conventions, the
gait made from the stand pose, the generic metrics against closed forms, one line and
the documented exit code for each bad file, and a run of the command on a robot file."""

import hashlib
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from jaxdmp_envs import common, legged, native, robustness
from jaxdmp_envs import task as gait_tasks
from jaxdmp_envs.controller import GaitController
from jaxdmp_envs.robot import GAITS, Robot
from oracles import replay_c_mujoco

import jaxdmp
from jaxdmp import cli, tasks

DOG = gait_tasks.DOG_XML
BIPED = Path(__file__).resolve().parent / "models" / "biped.xml"


def open_loop(env, g, w, cfg):
    """One MJX episode of the gait's targets from the stand pose: (Episode, targets)."""
    q = g.targets(w, cfg.n_steps, cfg.dt)
    return common.run_episode(env, env.reset_to(q[0]), env.action_from_targets(q[1:])), q


@pytest.fixture(scope="module")
def dog():
    return Robot.from_mjcf(DOG)


@pytest.fixture(scope="module")
def biped():
    return Robot.from_mjcf(BIPED)


def test_the_dog_is_read_from_its_file(dog):
    """Joints in actuator order, the feet found as each leaf body's lowest collision
    geom, each leg's place, the figures the file was written to, and the file itself
    untouched: the sensors exist only in the compiled model."""
    assert dog.root == "free" and len(dog.joints) == 12
    assert dog.feet == ("FL_foot", "FR_foot", "RL_foot", "RR_foot")
    assert dog.legs == ("FL", "FR", "HL", "HR")
    assert dog.leg_joints == ((0, 1, 2), (3, 4, 5), (6, 7, 8), (9, 10, 11))
    assert dog.stand == (0.0, 0.8, -1.6) * 4
    assert dog.body_length == pytest.approx(0.39, abs=1e-9)
    assert dog.foot_radius == (0.02,) * 4
    # standing: thigh and calf 0.21 m at 0.8 rad from vertical, a 0.02 m foot
    assert dog.stand_height == pytest.approx(2 * 0.21 * math.cos(0.8) + 0.02, abs=1e-3)
    assert dog.period == pytest.approx(2.5 * math.sqrt(dog.leg_length / 9.81), abs=1e-3)
    assert dog.digest == hashlib.sha256(DOG.read_bytes()).hexdigest()
    plain = mujoco.MjModel.from_xml_path(str(DOG))
    assert plain.nsensor == 0 and plain.ngeom == dog.model().ngeom - 1  # + the floor
    m = dog.model()
    assert m.body_subtreemass[1] == pytest.approx(15.0)
    assert m.opt.iterations == plain.opt.iterations  # the file's solver unless tuned
    assert dog.model(tuned=True).opt.iterations == common.TUNED_OPTIONS["iterations"]
    assert {m.sensor(i).name for i in range(m.nsensor)} >= {
        "jaxdmp/FL_foot", "jaxdmp/com", "jaxdmp/trunk_up", "jaxdmp/trunk_pos"}


def test_a_planar_biped_with_mirrored_axes(biped):
    """A file of another shape: a planar root, <general> servos, flat feet, and a right
    leg whose axes are mirrored. Its legs share one set of weights, the right leg's
    negated, so the start gait is the same motion on both legs half a cycle apart."""
    assert biped.root == "planar" and biped.legs == ("L", "R")
    assert biped.feet == ("sole_l", "sole_r") and biped.gait == "alternate"
    env = legged.LeggedEnv(biped)
    g = legged.leg_gait(env)
    assert g.rows == ("leg hip", "leg knee", "leg ankle")
    assert g.sign == (1.0,) * 3 + (-1.0,) * 3
    t = np.arange(0.0, 2 * g.period, 0.01)
    q = legged.start_targets(env, g, t)
    half = round(g.period / 2 / 0.01)
    # the right leg's angles are the left's half a cycle later, negated (mirrored axes)
    np.testing.assert_allclose(q[half:, 3:], -q[:-half, :3], atol=0.02)
    # the start gait swings the foot forward at the start of the cycle: left hip turns
    # negative (its axis is +y)
    assert q[round(g.period / 4 / 0.01), 0] < biped.stand[0]


def test_phase_error_against_a_closed_form():
    """Feet lifted as sinusoids with known lags: the error is zero for the pattern, and
    the shift of the one leg that is out of it (on a circle of one cycle)."""
    period, dt, n = 0.5, 0.01, 500
    t = np.arange(n)[:, None] * dt
    trot = np.array([GAITS[4]["trot"][p] for p in ("FL", "FR", "HL", "HR")])
    alive = jnp.ones(n, bool)
    for shift in (0.0, 0.07, -0.2):
        lag = trot + np.array([0.0, 0.0, shift, 0.0])
        h = 0.03 * np.maximum(np.sin(2 * np.pi * (t / period - lag)), 0.0)
        err = legged.phase_error(jnp.asarray(h), alive, trot, period, dt)
        assert float(err) == pytest.approx(abs(shift), abs=2e-3)


@pytest.mark.parametrize("edit, flags, code, message", [
    ([("<freejoint name=\"root\"/>", ""), ("qpos=\"0 0 0.313 1 0 0 0 ", "qpos=\"")], (), 3,
     "needs a free joint"),
    (("<position name=\"FL_hip\" joint=\"FL_hip\" class=\"dog\"/>",
      "<motor name=\"FL_hip\" joint=\"FL_hip\" ctrlrange=\"-23 23\"/>"), (), 3,
     "actuator FL_hip is not a position servo"),
    ("no actuators", (), 3, "has no actuators"),
    (("<key name=\"home\"", "<key name=\"stand\""), (), 3, "no keyframe 'home'"),
    (("<key name=\"home\" qpos=\"0 0 0.313 1 0 0 0  0 0.8 -1.6",
      "<key name=\"home\" qpos=\"0 0 0.313 1 0 0 0  0 0.8 -2.6"), (), 3,
     "the feet FL_foot"),
    (("kp=\"60\" kv=\"1.5\"", "kp=\"3\" kv=\"0.1\""), (), 3, "falls standing still"),
    (None, ("--feet", "a,b,c,d"), 2, "has no geom 'a'"),
    (None, ("--gait", "alternate"), 2, "has the gaits trot, pace, bound, walk"),
    (None, ("--period", "-1"), 2, "period must be > 0"),
    (None, ("--env", "walker"), 2, "leave out --env walker"),
    ("missing", (), 3, "no MJCF file"),
])
def test_a_bad_robot_file_or_option(tmp_path, capsys, edit, flags, code, message):
    """One line on stderr and the exit code: 3 for what the file lacks, 2 for options
    that do not fit it. Nothing is compiled before the file is checked."""
    xml = DOG
    if edit is not None:
        text = DOG.read_text()
        if edit == "no actuators":
            text = text[:text.index("<actuator>")] + text[text.index("</actuator>") + 11:]
            text = text.replace(' ctrl="0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6"', "")
        elif edit != "missing":
            for old, new in edit if isinstance(edit, list) else [edit]:
                assert old in text
                text = text.replace(old, new)
        xml = tmp_path / "robot.xml"
        if edit != "missing":
            xml.write_text(text)
    argv = ["--robot", str(xml), *flags, "--physics", "native", "--generations", "1",
            "--no-progress", "--out", str(tmp_path / "run")]
    try:
        got = cli.main(argv)
    except SystemExit as exc:  # argparse's usage errors
        got = exc.code
    assert got == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [x for x in err.strip().splitlines() if x.startswith("jaxdmp-train:")]
    assert len(lines) == 1 and message in lines[0], err


def test_robot_flags_belong_to_robots(tmp_path, capsys):
    assert cli.main(["--env", "walker", "--feet", "a,b", "--generations", "1", "--no-progress",
                     "--out", str(tmp_path)]) == cli.EXIT_USAGE
    assert "only --robot takes it" in capsys.readouterr().err


def test_the_dog_task_is_the_file_loaded(dog):
    """``--env dog`` is the file read by from_mjcf, with the fast solver options."""
    task = tasks.make("dog", physics="native", t_max=1.0)
    assert task.cache_key[0][1] == dog.cache_key
    assert task.x0.shape == (4, legged.N_BASIS)


@pytest.fixture(scope="module")
def dog_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dog") / "run"
    code = cli.main(["--robot", str(DOG), "--physics", "native", "--popsize", "6",
                     "--generations", "2", "--no-progress", "--out", str(out)])
    return code, out


def test_the_command_trains_a_robot_file(dog_run):
    """``jaxdmp-train --robot FILE`` on the native backend writes every output, and
    result.json names the file and its digest."""
    code, out = dog_run
    assert code == 0
    r = json.loads((out / "result.json").read_text())
    assert r["robot"] == str(DOG) and r["robot_sha256"] == hashlib.sha256(
        DOG.read_bytes()).hexdigest()
    for key in ("speed_bl_s", "duty_factor", "phase_error_cycles", "tilt_rms_rad",
                "roll_rms_rad", "pitch_rms_rad", "limit_fraction", "targets_out_of_range"):
        assert np.isfinite(r["metrics"][key]), key
    assert (out / "joint_trajectories.png").stat().st_size > 0
    traj = np.load(out / "trajectories.npz")
    assert traj["targets"].shape == (1001, 12) and list(traj["joints"]) == list(
        Robot.from_mjcf(DOG).joints)


def test_the_biped_trains(biped):
    """The biped's task trains (two generations of a small population, C MuJoCo) with
    finite costs; its trunk pitches but, planar, never rolls."""
    task = gait_tasks.gait_task(biped, physics="native", t_max=2.0)
    result = jaxdmp.train(task, generations=2, popsize=4, key=jax.random.key(0))
    costs = result.history.generation.best_cost
    assert np.all(np.isfinite(costs)) and costs.shape == (2,)
    m = jax.device_get(task.metrics(task.x0))
    assert m["roll_rms_rad"] == 0.0 and m["pitch_rms_rad"] > 0.0
    assert m["pitch_rms_rad"] == pytest.approx(m["tilt_rms_rad"], rel=1e-5)


def test_a_robot_from_its_file_closes_the_loop(biped):
    """The builder closes any robot's loop: each foot's set phase is measured on the
    start gait, the two feet's half a cycle apart as the pattern has them, and a
    generation of the closed-loop task (MJX) has finite costs and reports the foot
    phases in its cache key."""
    p = gait_tasks.plan_of(biped, t_max=2.0)
    loop = p.loop("phase_reset")
    assert np.all(np.isfinite(loop.foot_phase))
    gap = (loop.foot_phase[1] - loop.foot_phase[0]) % (2 * math.pi)
    assert gap == pytest.approx(2 * math.pi * (biped.phase[1] - biped.phase[0]), abs=1e-9)
    task = gait_tasks.gait_task(biped, feedback="phase_reset", t_max=2.0)
    assert loop.foot_phase in task.cache_key
    result = jaxdmp.train(task, generations=1, popsize=4, key=jax.random.key(0))
    assert np.all(np.isfinite(result.history.generation.best_cost))


def test_mjx_tracks_c_mujoco_on_the_dog(dog):
    """1 s of the dog's start trot: MJX with the tuned solver (float32) against C MuJoCo
    with the file's default solver (float64), from the same pose. Tolerance: 1 cm in the
    trunk position (2.5% of the body length; the start gait moves the trunk 9 cm) and
    0.03 rad in the joints (hip swings of 0.15 rad). Measured: 5.7 mm and 0.021 rad, the
    same against C MuJoCo's tuned solver and with MJX in float64: the two implementations'
    contacts differ by 0.8 mrad after the first 10 ms, as the robot drops from one foot
    onto four."""
    env = legged.LeggedEnv(dog, tuned=True)
    g = legged.leg_gait(env)
    cfg = common.GaitConfig(t_max=1.0, dt=env.dt)
    ep, q = jax.jit(lambda w: open_loop(env, g, w, cfg))(
        jnp.asarray(legged.start_weights(env, g)))
    ref = replay_c_mujoco(dog.model(), ep.qpos[0], q, env.n_frames)
    got = np.asarray(ep.qpos[-1])
    assert bool(np.all(ep.ok))
    np.testing.assert_allclose(got[:3], ref[:3], atol=0.01)
    np.testing.assert_allclose(got[env.joint_qpos], ref[env.joint_qpos], atol=0.03)
    # the reset stands the robot on its lowest foot: the record's foot heights (the
    # added sensors, less each foot's radius) put it on the floor
    assert float(np.min(env.record(ep).foot_h[0])) == pytest.approx(0.0, abs=1e-6)


def test_gait_csv_replays_to_the_runs_metrics(dog_run):
    """``gait.csv`` holds what a robot's servos would be sent: replayed in C MuJoCo from
    the stand pose, it gives the run's reported metrics back."""
    _, out = dog_run
    joints, t, q = gait_tasks.read_csv(out / gait_tasks.CSV)
    robot = Robot.from_mjcf(DOG)
    assert joints == robot.joints and q.shape == (1001, 12)
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)
    env = legged.LeggedEnv(robot)  # --robot: the file's solver options
    ep = native.Native(env).full(jax.tree.map(np.asarray, jax.jit(
        lambda q: native.plan(env, q))(jnp.asarray(q))))
    m = jax.device_get(jax.jit(lambda ep, q: legged.metrics(env, env.record(ep), q, 10.0))(
        ep, q))
    r = json.loads((out / "result.json").read_text())["metrics"]
    for k in legged.SUMMARY:
        assert float(m[k]) == pytest.approx(r[k], abs=1e-6), k


def test_the_controller_steps_the_training_targets(dog_run):
    """The controller loaded from the run gives the training episode's targets: all at
    once bit for bit, and one control period at a time by joint name (integrated step by
    step, to 1e-4 rad: 2e-5 measured over 10 s); a measured phase equal to its own
    changes nothing, and another moves the targets."""
    _, out = dog_run
    ctrl = GaitController.load(out)
    _, _, q = gait_tasks.read_csv(out / gait_tasks.CSV)
    np.testing.assert_array_equal(ctrl.run(1000), q)
    s = ctrl.reset()
    assert list(ctrl.targets(s)) == list(ctrl.joints)
    np.testing.assert_allclose(list(ctrl.targets(s).values()), q[0], atol=1e-6)
    stepped = []
    for _ in range(1000):
        s_own, targets = ctrl.step(s)
        stepped.append(list(targets.values()))
        s = s_own
    np.testing.assert_allclose(np.array(stepped), q[1:], rtol=0, atol=1e-4)
    s = ctrl.reset()
    for _ in range(3):
        s_own, targets = ctrl.step(s)
        _, again = ctrl.step(s, phase=float(s.phase))
        assert again == targets
        s = s_own
    _, nominal = ctrl.step(s)
    _, shifted = ctrl.step(s, phase=float(s.phase) + math.pi)
    assert max(abs(shifted[j] - nominal[j]) for j in ctrl.joints) > 1e-3


def test_the_robustness_suite_reads_the_robot(dog, biped):
    """The suite's sizes come from the description (pushes over one gait cycle, rough
    ground scaled to the leg), and its rough-ground model moves the feet's pairs from
    the floor to the heightfield: C MuJoCo finds the dog's four feet on it."""
    s = dog.suite
    assert s.trunk == "trunk" and not s.planar and biped.suite.planar
    assert s.push_times[-1] - s.push_times[0] == pytest.approx(0.75 * dog.period, abs=1e-3)
    assert s.roughness == pytest.approx((0.0125 * dog.leg_length, 0.025 * dog.leg_length),
                                        abs=1e-4)
    env = legged.LeggedEnv(dog, tuned=True)
    names, flat, rough_names, rough, tm = robustness.suite(env, s)
    assert len(names) == 1 + 2 * 2 * 4 + 4 + 4 + 4 and flat.friction.shape == (len(names), 4)
    terrain = mujoco.mj_name2id(tm, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    assert all(terrain in pair for pair in zip(tm.pair_geom1, tm.pair_geom2, strict=True))
    assert tm.npair == 4
    d = mujoco.MjData(tm)
    d.qpos[:] = np.asarray(env.initial_qpos(jnp.asarray(dog.stand)))
    d.qpos[2] -= 1e-3  # a millimetre into the flat heightfield
    mujoco.mj_forward(tm, d)
    assert sorted(int(c.geom1 + c.geom2 - terrain) for c in d.contact[:d.ncon]) == sorted(
        mujoco.mj_name2id(tm, mujoco.mjtObj.mjOBJ_GEOM, f) for f in dog.feet)


@pytest.mark.parametrize("kind", ["box", "capsule", "cylinder", "ellipsoid", "sphere"])
def test_a_turned_foots_lowest_point(kind):
    """The height of a foot's lowest point below its centre, from its axes, against C
    MuJoCo's: the geom in random orientations, just touching a plane."""
    from jaxdmp_envs.robot import lowest_offset

    size = {"box": "0.1 0.04 0.02", "capsule": "0.03 0.08", "cylinder": "0.04 0.05",
            "ellipsoid": "0.1 0.05 0.03", "sphere": "0.03"}[kind]
    m = mujoco.MjModel.from_xml_string(
        f'<mujoco><worldbody><geom type="plane" size="1 1 .1"/><body><freejoint/>'
        f'<geom type="{kind}" size="{size}"/></body></worldbody></mujoco>')
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(5):
        quat = rng.normal(size=4)
        d.qpos[:] = [0, 0, 0.5, *(quat / np.linalg.norm(quat))]
        mujoco.mj_kinematics(m, d)
        offset = lowest_offset(int(m.geom_type[1]), m.geom_size[1],
                               d.geom_xmat[1].reshape(3, 3)[2])
        d.qpos[2] -= d.geom_xpos[1, 2] - offset + 1e-3  # the lowest point 1 mm into the plane
        mujoco.mj_forward(m, d)
        dist = min((c.dist for c in d.contact[:d.ncon]), default=np.inf)
        assert dist == pytest.approx(-1e-3, abs=1e-6), (kind, dist)


def test_the_foot_pairs_change_no_physics(dog):
    """The compiled model's explicit foot-floor pairs give the contacts MuJoCo makes
    from the file's own collision settings (the mixing rules of this MuJoCo): 2 s of
    the dog standing on its servos, bit for bit with and without them."""
    from jaxdmp_envs import robot as robot_module

    def qpos_after(spec):
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[2] -= 0.005  # dropped onto the floor from just above it
        d.ctrl[:] = np.asarray(dog.stand) + 0.1 * np.sin(np.arange(12))
        for _ in range(400):
            mujoco.mj_step(m, d)
        return d.qpos.copy(), d.ncon

    plain = robot_module._read_spec(DOG)
    robot_module._add_scene(plain, dog.trunk, dog.leg_length)
    (with_pairs, n_pairs), (without, n_dynamic) = qpos_after(dog.spec()), qpos_after(plain)
    assert n_pairs == n_dynamic > 0 and dog.model().npair == 4
    np.testing.assert_array_equal(with_pairs, without)
