"""A robot file written as public robot files are (``tests/models/pup.xml``: nested
default classes, actuators in another order than the joints, a collision geom on every
link, its own sensors), and the choice of what collides (``Robot.contacts``): each
choice's collisions in C MuJoCo, no change to the physics where the robot does not touch
itself, MJX's candidate pairs, one line where MJX cannot simulate a file's collisions and
C MuJoCo running them, and the choices recorded with a run and read back with it."""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
from jaxdmp_envs import common, legged, trained
from jaxdmp_envs.controller import GaitController
from jaxdmp_envs.robot import CONTACTS, Robot
from jaxdmp_envs.task import DOG_XML
from mujoco import mjx

from jaxdmp import cli
from jaxdmp.tasks import TaskFilesError

PUP = Path(__file__).resolve().parent / "models" / "pup.xml"


@pytest.fixture(scope="module")
def pups():
    return {c: Robot.from_mjcf(PUP, contacts=c) for c in CONTACTS}


def test_a_file_in_public_conventions_is_read(pups):
    """The joints in actuator order (the file's FR, FL, RR, RL), the feet found as the
    paws (not the links' boxes, cylinders and capsules), each leg's joints by its
    actuators' indices, the file's own sensors kept beside the ones the metrics read."""
    pup = pups["file"]
    assert pup.joints[:3] == ("FR_abad", "FR_hip", "FR_knee")
    assert pup.feet == ("FL", "FR", "RL", "RR") and pup.legs == ("FL", "FR", "HL", "HR")
    assert pup.leg_joints == ((3, 4, 5), (0, 1, 2), (9, 10, 11), (6, 7, 8))
    assert pup.body_length == pytest.approx(0.4)
    m = pup.model()
    names = {m.sensor(i).name for i in range(m.nsensor)}
    assert {"gyro", "accelerometer", "orientation", "jaxdmp/com", "jaxdmp/FL"} <= names


def _robot_contacts(m, qpos):
    """(between two of the robot's bodies, of the robot with the floor) after the
    kinematics and collision of the pose ``qpos``."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    world = [m.geom_bodyid[c.geom1] == 0 or m.geom_bodyid[c.geom2] == 0
             for c in d.contact[:d.ncon]]
    return d.ncon - sum(world), sum(world)


@pytest.mark.parametrize("contacts", CONTACTS)
def test_what_each_choice_collides(pups, contacts):
    """C MuJoCo, two poses: the fore legs swung in until they cross (the robot touches
    itself only with the file's collisions), and the trunk lying on the floor (it
    touches the floor unless only the feet collide)."""
    m = pups[contacts].model()
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    crossed = m.key_qpos[key].copy()
    for joint, angle in (("FL_abad", -0.8), ("FR_abad", 0.8)):
        crossed[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)]] = angle
    crossed[2] = 1.0  # in the air
    lying = m.key_qpos[key].copy()
    lying[2] = 0.04  # the trunk's box (0.05 m half height) into the floor
    own, _ = _robot_contacts(m, crossed)
    _, on_floor = _robot_contacts(m, lying)
    assert (own > 0) == (contacts == "file")
    assert (on_floor > 4) == (contacts != "feet")  # more than the feet's four


def test_the_floor_choice_changes_no_physics_without_self_contact(pups):
    """2 s of the pup on its servos (targets about the stand pose), bit for bit with the
    file's collisions and with the floor's, when it never touches itself."""
    def run(robot):
        m = robot.model()
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[2] -= 0.002
        own = 0
        for i in range(400):
            d.ctrl[:] = np.asarray(robot.stand) + 0.15 * np.sin(0.05 * i + np.arange(12))
            mujoco.mj_step(m, d)
            own += sum(m.geom_bodyid[c.geom1] != 0 and m.geom_bodyid[c.geom2] != 0
                       for c in d.contact[:d.ncon])
        return d.qpos.copy(), own

    (q_file, own), (q_floor, _) = run(pups["file"]), run(pups["floor"])
    assert own == 0
    np.testing.assert_array_equal(q_file, q_floor)


@pytest.fixture(scope="module")
def cylinder_pup(tmp_path_factory):
    """The pup with cylinders for its hips' capsules: MJX has no collision of a cylinder
    with a box (another leg's thigh)."""
    path = tmp_path_factory.mktemp("cylinders") / "pup.xml"
    text = PUP.read_text()
    assert text.count('type="capsule" size="0.035 0.02"') == 4
    path.write_text(text.replace('type="capsule" size="0.035 0.02"',
                                 'type="cylinder" size="0.035 0.02"'))
    return path


def test_mjx_candidates_and_its_refusal(pups, cylinder_pup):
    """MJX checks every candidate pair at every step: the file's collisions have many
    (each link against each other one and the floor), the floor's fewer, the feet's one
    per foot. A cylinder against a box, which MJX has no collision for, gets an error
    that says what to do; the floor's choice leaves that pair out."""
    counts = [mjx.make_data(pups[c].model())._impl.contact.geom.shape[0] for c in CONTACTS]
    assert counts[0] > 5 * counts[1] and counts[1] > counts[2] == 4, counts
    with pytest.raises(TaskFilesError, match="--contacts floor.*--physics native"):
        _ = legged.LeggedEnv(Robot.from_mjcf(cylinder_pup)).sys
    assert legged.LeggedEnv(Robot.from_mjcf(cylinder_pup, contacts="floor")).sys.ngeom


def test_the_command_says_so_in_one_line(cylinder_pup, tmp_path, capsys):
    argv = ["--robot", str(cylinder_pup), "--generations", "1", "--no-progress", "--out",
            str(tmp_path / "run")]
    assert cli.main(argv) == cli.EXIT_IO
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [x for x in err.strip().splitlines() if x.startswith("jaxdmp-train:")]
    assert len(lines) == 1 and "MJX cannot simulate" in lines[0], err


def test_c_mujoco_runs_what_mjx_cannot(cylinder_pup, tmp_path):
    """The native backend never builds the MJX model of the physics (its start poses
    use the kinematics alone), so the file's every collision runs."""
    assert cli.main(["--robot", str(cylinder_pup), "--physics", "native", "--popsize", "2",
                     "--generations", "1", "--no-progress", "--video", "none",
                     "--out", str(tmp_path / "run")]) == 0
    assert json.loads((tmp_path / "run" / "result.json").read_text())["rollouts"] == 2


@pytest.fixture(scope="module")
def pup_run(tmp_path_factory):
    """A short run on C MuJoCo with the floor's choice and another gait than the
    default, to read back."""
    out = tmp_path_factory.mktemp("pup") / "run"
    assert cli.main(["--robot", str(PUP), "--physics", "native", "--contacts", "floor",
                     "--gait", "pace", "--popsize", "4", "--generations", "1",
                     "--no-progress", "--video", "none", "--out", str(out)]) == 0
    return out


def test_a_run_records_its_choices_and_reads_them_back(pup_run):
    r = json.loads((pup_run / "result.json").read_text())
    assert r["contacts"] == "floor" and r["gait"] == "pace"
    robot = Robot.from_record(r)
    assert (robot.contacts, robot.gait) == ("floor", "pace")
    assert Robot.from_record(r, contacts="file").contacts == "file"
    ctrl = GaitController.load(pup_run)
    assert ctrl.robot.contacts == "floor" and ctrl.robot.gait == "pace"
    # the evaluation scripts read the robot as the runs learned on it
    assert trained.robot_of_runs(str(PUP), [str(pup_run)]).gait == "pace"


def test_runs_of_other_options_or_other_bytes_are_refused(pup_run, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    r = json.loads((pup_run / "result.json").read_text())
    (other / "result.json").write_text(json.dumps({**r, "gait": "trot"}))
    with pytest.raises(ValueError, match="different gait"):
        trained.robot_of_runs(str(PUP), [str(pup_run), str(other)])
    edited = tmp_path / "pup.xml"
    edited.write_text(PUP.read_text().replace('mass="7"', 'mass="8"'))
    with pytest.raises(ValueError, match="not the file the run learned on"):
        trained.robot_of_runs(str(edited), [str(pup_run)])


def test_the_walker_and_quadruped_keep_their_files_contacts():
    from jaxdmp_envs import walker

    with pytest.raises(ValueError, match="files' contacts"):
        walker.ROBOT.replace(contacts="floor")
    with pytest.raises(ValueError, match="contacts must be one of"):
        Robot.from_mjcf(PUP, contacts="none")


def test_the_flag_belongs_to_robot_files(tmp_path, capsys):
    assert cli.main(["--env", "dog", "--contacts", "floor", "--generations", "1",
                     "--no-progress", "--out", str(tmp_path)]) == cli.EXIT_USAGE
    assert "only --robot takes it" in capsys.readouterr().err


def test_the_video_draws_the_links_of_a_file_without_meshes(pups):
    """The pup's links are in group 3, which MuJoCo hides: with no visual geoms in the
    file, the video's model draws them all; where the file has visual geoms (here the
    trunk's box made one), only the links that show nothing get theirs drawn. The
    project's dog, whose geoms all show, is drawn as it is."""
    on = np.asarray(mujoco.MjvOption().geomgroup, bool)
    m = pups["file"].model()
    robot = m.geom_bodyid > 0
    assert not on[m.geom_group[robot]].all()
    assert on[common.drawn(m).geom_group[robot]].all()
    np.testing.assert_array_equal(common.drawn(m).geom_contype, m.geom_contype)
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    box = np.flatnonzero(m.geom_bodyid == trunk)[0]
    m.geom_group[box], m.geom_contype[box], m.geom_conaffinity[box] = 2, 0, 0
    d = common.drawn(m)
    trunk_geoms = (m.geom_bodyid == trunk) & (np.arange(m.ngeom) != box)
    assert not on[d.geom_group[trunk_geoms]].any()  # the trunk shows its visual
    thigh = m.geom_bodyid == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "FL_thigh")
    assert on[d.geom_group[thigh]].all()  # a bare link
    dog = Robot.from_mjcf(DOG_XML).model()
    assert common.drawn(dog) is dog


def test_the_command_offers_every_choice(tmp_path):
    """The core package's flag lists the choices itself (it imports no robot code)."""
    for c in CONTACTS:
        assert cli.parse_args(["--robot", str(PUP), "--contacts", c, "--out",
                               str(tmp_path)]).contacts == c
