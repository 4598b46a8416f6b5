"""A legged robot as data: :class:`Robot`, read from a plain MJCF by
:meth:`Robot.from_mjcf`.

The file is the kind that public robot models ship (MuJoCo Menagerie's, for
example): a free-joint root (or a planar slide-slide-hinge root), position servos
written as ``<position>`` or as ``<general>`` with an affine bias, a ``home``
keyframe, meshes for looks only or none, sensors of its own or none, and collision
geoms on any link. The user's file is never edited: :meth:`Robot.model` compiles it
through :class:`mujoco.MjSpec` and adds what the gait metrics read (foot, trunk and
centre-of-mass sensors), a floor where the file has none, a light and a side camera
that follows the robot, and leaves out the collisions that :attr:`Robot.contacts` does
not keep.

Loading checks the file and says in one line what is wrong: :class:`RobotFileError`
(a :class:`jaxdmp.tasks.TaskFilesError`, exit 3 in ``jaxdmp-train``) for a file that
lacks what a legged robot needs, ``ValueError`` (exit 2) for options that do not fit
the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
from jaxdmp_envs import common
from jaxdmp_envs.robustness import RobotSuite

from jaxdmp.tasks import TaskFilesError

SENSOR_PREFIX = "jaxdmp/"  # the sensors that Robot.model adds are named after it
STAND_TEST_S = 2.0  # s: the robot must stand this long, servos at the stand pose
MIN_HEIGHT_FRACTION = 0.5  # fallen below this fraction of the trunk's standing height
MAX_TILT = 0.8  # rad: fallen when the trunk's up axis tilts further from vertical
GROUND_TOLERANCE = 0.005  # m: a foot this close to the floor in the stand pose touches it
FROUDE_PERIOD = 2.5  # a gait cycle of FROUDE_PERIOD * sqrt(leg length / g) s
GRAVITY = 9.81  # m/s^2
# what of the robot collides (Robot.contacts): the file's collisions; each of its
# geoms with the world (the floor, terrain) but none with another of its bodies; or
# only its feet, with the world
CONTACTS = ("file", "floor", "feet")

# The phase of each leg in each gait, in cycles, by the leg's place: F(ore)/H(ind),
# L(eft)/R(ight); a biped's legs are L and R.
GAITS = {
    4: {"trot": {"FL": 0.0, "FR": 0.5, "HL": 0.5, "HR": 0.0},
        "pace": {"FL": 0.0, "FR": 0.5, "HL": 0.0, "HR": 0.5},
        "bound": {"FL": 0.0, "FR": 0.0, "HL": 0.5, "HR": 0.5},
        "walk": {"FL": 0.0, "FR": 0.5, "HL": 0.75, "HR": 0.25}},
    2: {"alternate": {"L": 0.0, "R": 0.5}},
}
DEFAULT_GAIT = {4: "trot", 2: "alternate"}


class RobotFileError(TaskFilesError):
    """The MJCF file lacks what a legged robot needs (exit 3); the message says what."""


@dataclasses.dataclass(frozen=True)
class Robot:
    """A legged robot: its model and the facts about it that the gait task reads.

    Attributes
    ----------
    name : a short name (the file's stem by default)
    path : the MJCF file
    digest : SHA-256 of the file's bytes (hex)
    root : "free" (a free joint) or "planar" (slide x, slide z, hinge y)
    joints : names of the actuated joints, in actuator order (nu,)
    feet : names of the foot geoms, one per leg
    legs : each leg's place ("FL", "FR", "HL", "HR"; "L", "R"), in the order of ``feet``
    leg_joints : for each leg, the indices into ``joints`` of its joints, root to foot
    trunk : the trunk body's name
    keyframe : the stand pose's keyframe
    stand : (nu,) rad (or m for a slide), each actuated joint in the stand pose
    foot_radius : (n_feet,) m, each foot geom's centre above its lowest point, standing
    foot_shapes : per foot, (geom type, size (3,)): what the lowest point of a foot that
        is not a sphere is computed from as it turns
    stand_height : m, the trunk's height standing on the floor
    min_trunk_height : m, the fall test's least trunk height
    max_tilt : rad, the fall test's largest tilt of the trunk's up axis
    body_length : m, front hips to rear hips (a biped: its leg length)
    leg_length : m, the hips' height standing (the mean over legs)
    gait : the gait's name (a key of :data:`GAITS` for this number of legs)
    period : s, one gait cycle
    suite : the robustness suite's sizes (:func:`suite_for`)
    push : m/s, the largest forward or backward speed of the criterion's pushed starts
        (0: the criterion starts at rest only)
    planner : ``planner(robot, gait=, init=, t_max=, tuned=) ->``
        :class:`jaxdmp_envs.task.GaitPlan`, how the robot's gait task is made; None for
        the generic one (:func:`jaxdmp_envs.legged.plan`)
    prepared : the file already carries the sensors, floor and camera that the robot's
        environment reads (the project's walker and quadruped): :meth:`model` compiles
        it as it is
    contacts : what collides in :meth:`model` (:data:`CONTACTS`): "file", the file's
        collisions; "floor", each of the robot's collision geoms with the world's (the
        floor, terrain) but none between two of its bodies; "feet", only the feet, with
        the world's geoms. MJX checks every candidate pair at every step, so a file
        with collision geoms on every link runs much faster with "floor"
        (docs/robots.md)
    """

    name: str
    path: Path
    digest: str
    root: str
    joints: tuple[str, ...]
    feet: tuple[str, ...]
    legs: tuple[str, ...]
    leg_joints: tuple[tuple[int, ...], ...]
    trunk: str
    keyframe: str
    stand: tuple[float, ...]
    foot_radius: tuple[float, ...]
    foot_shapes: tuple[tuple[int, tuple[float, float, float]], ...]
    stand_height: float
    min_trunk_height: float
    max_tilt: float
    body_length: float
    leg_length: float
    gait: str
    period: float
    suite: RobotSuite
    push: float = 0.0
    planner: Callable | None = None
    prepared: bool = False
    contacts: str = "file"

    @property
    def phase(self) -> np.ndarray:
        """(n_feet,) cycles: each leg's phase lag in :attr:`gait`."""
        pattern = GAITS[len(self.feet)][self.gait]
        return np.array([pattern[leg] for leg in self.legs])

    @property
    def cache_key(self) -> tuple:
        """What makes this robot's programs differ from another's."""
        key = (self.name, self.digest, self.feet, self.trunk, self.keyframe, self.gait,
               self.period)
        return key if self.contacts == "file" else key + (self.contacts,)

    def spec(self) -> mujoco.MjSpec:
        """The file's :class:`mujoco.MjSpec` with what the metrics read added: a framepos
        sensor per foot geom (and its axes, for a foot that is not a sphere), the trunk's
        position and axes, the root subtree's centre
        of mass; a floor, a light and a ``side`` camera where the file has none; and
        each foot's contact with the floor as an explicit pair (:func:`_foot_pairs`), so
        that a condition can set its friction; and, for :attr:`contacts` other than
        "file", the collisions it leaves out (:func:`_limit_contacts`). A ``prepared``
        robot's file as it is."""
        spec = _read_spec(self.path)
        if self.prepared:
            return spec
        floor = _add_scene(spec, self.trunk, self.leg_length)
        _foot_pairs(spec, self.feet, floor)
        _limit_contacts(spec, self.contacts, self.feet)
        axes = (("x", mujoco.mjtSensor.mjSENS_FRAMEXAXIS),
                ("y", mujoco.mjtSensor.mjSENS_FRAMEYAXIS),
                ("z", mujoco.mjtSensor.mjSENS_FRAMEZAXIS))
        for foot, (kind, _) in zip(self.feet, self.foot_shapes, strict=True):
            spec.add_sensor(name=SENSOR_PREFIX + foot, type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=foot)
            if kind != int(mujoco.mjtGeom.mjGEOM_SPHERE):  # its axes: the lowest point
                for a, sensor in axes:
                    spec.add_sensor(name=f"{SENSOR_PREFIX}{foot}/{a}", type=sensor,
                                    objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=foot)
        for what, kind in (("trunk_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
                           ("trunk_up", mujoco.mjtSensor.mjSENS_FRAMEZAXIS),
                           ("trunk_forward", mujoco.mjtSensor.mjSENS_FRAMEXAXIS)):
            spec.add_sensor(name=SENSOR_PREFIX + what, type=kind,  # the body's own frame
                            objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=self.trunk)
        spec.add_sensor(name=SENSOR_PREFIX + "com", type=mujoco.mjtSensor.mjSENS_SUBTREECOM,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=self.trunk)
        return spec

    def model(self, tuned: bool = False) -> mujoco.MjModel:
        """The compiled model (:meth:`spec`; a ``prepared`` robot's file, loaded as it is);
        ``tuned``: with the fast solver options (:func:`jaxdmp_envs.common.tune`) instead
        of the file's."""
        if self.prepared:
            m = mujoco.MjModel.from_xml_path(str(self.path))
        else:
            m = _compile(self.spec(), self.path)
        return common.tune(m) if tuned else m

    def replace(self, **changes) -> Robot:
        """A copy with ``changes`` (for example another ``gait`` or ``period``)."""
        if "gait" in changes:
            check_gait(changes["gait"], len(self.feet))
        if "contacts" in changes:
            check_contacts(changes["contacts"], self.prepared)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mjcf(cls, path: str | Path, *, feet: tuple[str, ...] | str | None = None,
                  trunk: str | None = None, keyframe: str = "home", gait: str | None = None,
                  period: float | None = None, name: str | None = None,
                  contacts: str = "file") -> Robot:
        """Read a legged robot from an MJCF file in the public conventions (see the
        module's docstring) and check that it can stand.

        Parameters
        ----------
        path : the MJCF file
        feet : the foot geoms' names (a tuple, or one comma-separated string); default:
            the lowest collision geom of each leaf body, in the stand pose
        trunk : the trunk body; default: the root's body
        keyframe : the stand pose's keyframe
        gait : the phase pattern (:data:`GAITS`); default trot for four legs,
            alternate for two
        period : s, one gait cycle; default by Froude similarity from the leg length,
            ``FROUDE_PERIOD * sqrt(L / g)``
        name : default: the file's stem
        contacts : what collides (:attr:`contacts`, one of :data:`CONTACTS`)

        Raises
        ------
        RobotFileError : the file does not load, has no free or planar root, no
            actuators or torque motors instead of servos, no such keyframe, feet that do
            not touch the ground standing, or the robot falls standing still (with
            ``contacts``' collisions)
        ValueError : named feet or trunk that are not in the file, a gait the robot's
            number of legs does not have, a period that is not positive, an unknown
            ``contacts``
        """
        check_contacts(contacts, prepared=False)
        path = Path(path)
        m = _compile(_read_spec(path), path)
        _root(m, path)
        _servo_joints(m, path)
        key = _keyframe(m, keyframe, path)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, key)
        mujoco.mj_kinematics(m, d)
        robot = cls._from_pose(path, m, d, feet=feet, trunk=trunk, keyframe=keyframe,
                               gait=gait, period=period, name=name)
        robot = dataclasses.replace(robot, contacts=contacts)
        _check_stands(robot)
        return robot

    @classmethod
    def from_record(cls, record: dict, path: str | Path | None = None,
                    contacts: str | None = None) -> Robot:
        """The robot that a ``jaxdmp-train --robot`` run learned on, from its
        ``result.json`` (``record``): the recorded file read with the run's feet, gait,
        period and contacts. ``path``: read this file instead (it must hold the same
        bytes); ``contacts``: another choice than the run's. ValueError for a record of
        no robot file, or a file whose bytes are not those the run learned on."""
        if not record.get("robot"):
            raise ValueError(f"the run is of --env {record.get('env')!r}, not of a robot "
                             "from its file (--robot)")
        path = Path(record["robot"] if path is None else path)
        if path.is_file() and record.get("robot_sha256") not in (None, _digest(path)):
            raise ValueError(f"{path} is not the file the run learned on (its SHA-256 "
                             f"differs from the run's {record['robot_sha256'][:12]}...)")
        return cls.from_mjcf(path, feet=record.get("feet"), gait=record.get("gait"),
                             period=record.get("period"),
                             contacts=contacts or record.get("contacts", "file"))

    @classmethod
    def _from_pose(cls, path: Path, m: mujoco.MjModel, d: mujoco.MjData, *, feet, trunk,
                   keyframe: str, gait: str | None, period: float | None, name: str | None
                   ) -> Robot:
        """The description of the model ``m`` (from ``path``) in the stand pose that ``d``
        holds after its kinematics (see :meth:`from_mjcf` for the arguments)."""
        root = _root(m, path)
        joints = _servo_joints(m, path)
        root_body = int(m.jnt_bodyid[0])
        trunk_id = root_body if trunk is None else _body(m, trunk)
        if isinstance(feet, str):
            feet = tuple(f.strip() for f in feet.split(",") if f.strip())
        foot_ids = _find_feet(m, d, root_body) if feet is None else _named_feet(m, feet)
        if len(foot_ids) not in GAITS:
            raise RobotFileError(f"{path}: found {len(foot_ids)} feet "
                                 f"({', '.join(_geom_names(m, foot_ids))}); jaxdmp learns gaits "
                                 "for two or four legs: name them with feet=")
        qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
        stand = np.asarray(d.qpos[qadr], float)
        legs_joints = [_leg_joints(m, int(m.geom_bodyid[g]), root_body) for g in foot_ids]
        for g, lj in zip(foot_ids, legs_joints, strict=True):
            if not lj:
                raise RobotFileError(f"{path}: foot {_geom_names(m, [g])[0]} has no actuated "
                                     "joint between it and the root")
        hips = np.array([d.xanchor[m.actuator_trnid[lj[0], 0]] for lj in legs_joints])
        trunk_frame = (d.xpos[trunk_id], d.xmat[trunk_id].reshape(3, 3))
        legs = _leg_places(hips, trunk_frame)
        order = _leg_order(legs)
        foot_ids = [foot_ids[i] for i in order]
        legs = tuple(legs[i] for i in order)
        legs_joints = [legs_joints[i] for i in order]
        radius = np.array([_lowest_offset(m, d, g) for g in foot_ids])
        low = np.array([d.geom_xpos[g, 2] for g in foot_ids]) - radius
        # the stand pose on the floor: the root's height so that the lowest foot touches
        shift = -float(np.min(low))
        off = low + shift
        if np.any(off > GROUND_TOLERANCE):
            far = [f"{n} ({o * 1e3:.0f} mm up)" for n, o in
                   zip(_geom_names(m, foot_ids), off, strict=True) if o > GROUND_TOLERANCE]
            raise RobotFileError(f"{path}: in keyframe {keyframe!r} the feet "
                                 f"{', '.join(far)} do not touch the ground with the lowest "
                                 "one on it; give a stand pose with every foot down")
        stand_height = float(d.xpos[trunk_id, 2] + shift)
        hip_height = float(np.mean(hips[:, 2] + shift))
        leg_length = hip_height
        if len(foot_ids) == 4:
            fore = [i for i, leg in enumerate(legs) if leg[0] == "F"]
            hind = [i for i, leg in enumerate(legs) if leg[0] == "H"]
            fwd = trunk_frame[1][:, 0]
            body_length = float(np.mean(hips[fore] @ fwd) - np.mean(hips[hind] @ fwd))
        else:
            body_length = leg_length
        gait = DEFAULT_GAIT[len(foot_ids)] if gait is None else gait
        check_gait(gait, len(foot_ids))
        if period is None:
            period = round(FROUDE_PERIOD * math.sqrt(leg_length / GRAVITY), 3)
        elif not period > 0:
            raise ValueError(f"the gait period must be > 0 s; got {period}")
        return cls(
            name=name or path.stem, path=path.resolve(), digest=_digest(path), root=root,
            joints=joints, feet=tuple(_geom_names(m, foot_ids)), legs=legs,
            leg_joints=tuple(tuple(lj) for lj in legs_joints),
            trunk=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, trunk_id), keyframe=keyframe,
            stand=tuple(float(s) for s in stand), foot_radius=tuple(float(r) for r in radius),
            foot_shapes=tuple((int(m.geom_type[g]), tuple(float(x) for x in m.geom_size[g]))
                              for g in foot_ids),
            stand_height=stand_height, min_trunk_height=MIN_HEIGHT_FRACTION * stand_height,
            max_tilt=MAX_TILT, body_length=body_length, leg_length=leg_length, gait=gait,
            period=float(period),
            suite=suite_for(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, trunk_id), root,
                            leg_length, float(period)))


    @classmethod
    def prepared_file(cls, path: str | Path, *, stand, feet: tuple[str, ...], trunk: str,
                      gait: str, period: float, suite: RobotSuite, min_trunk_height: float,
                      max_tilt: float, planner: Callable, push: float = 0.0,
                      name: str | None = None) -> Robot:
        """The description of one of the project's own robots, whose file carries its
        environment's sensors (``prepared``): read as :meth:`from_mjcf` reads a file,
        in the stand pose ``stand`` (nu,) rad instead of a keyframe, with the robot's own
        fall test, suite, pushed starts and ``planner``."""
        path = Path(path)
        m = mujoco.MjModel.from_xml_path(str(path))
        d = mujoco.MjData(m)
        d.qpos[m.jnt_qposadr[m.actuator_trnid[:, 0]]] = stand
        mujoco.mj_kinematics(m, d)
        robot = cls._from_pose(path, m, d, feet=feet, trunk=trunk, keyframe="", gait=gait,
                               period=period, name=name)
        return dataclasses.replace(robot, suite=suite, min_trunk_height=min_trunk_height,
                                   max_tilt=max_tilt, push=push, planner=planner,
                                   prepared=True)


@dataclasses.dataclass(frozen=True, eq=False)
class GaitPlan:
    """What the task builder reads of one robot's gait (a planner's answer).

    Attributes
    ----------
    env : the robot's Brax environment (:class:`jaxdmp_envs.common.GaitEnv`)
    cfg : the episode's length and control step
    name : the task's name
    describe : one line on the task, for the run's log, with ``{physics}`` where the
        backend's name goes
    x0 : the start weights (the shape that ``targets`` takes)
    sigma : the initial step size
    final : the parameters a run reports without a champion, "best" or "mean"
    targets : ``targets(w) -> (n + 1, nu)`` rad, the open-loop servo targets
    score : ``score(rec, q) -> (cost, metrics)`` of one episode's
        :class:`jaxdmp_envs.common.EpisodeRecord` and targets
    ok : ``ok(metrics) -> bool``: the episode is the gait the criterion asks for
    ok_name : the metric that holds ``ok`` of the nominal start
    reported : the episode metrics that the task's metrics report
    plot : ``plot(fig, t, qpos, q) -> fig``, the joint plot of the outputs
    loop : ``loop(kind) -> Loop``, the closed-loop gait (:mod:`jaxdmp_envs.feedback`)
    cache_key : what makes this task's programs differ from another's
    speed : m/s, the least forward speed that the criterion asks for
    speed_credit : what one m/s of mean forward speed over a whole episode takes off
        ``score``'s cost (its distance term), per m/s
    push : m/s; above 0 the criterion also asks for ``ok`` from four pushed starts,
        -push .. +push, and each generation's cost starts at one drawn speed
    """

    env: common.GaitEnv
    cfg: common.GaitConfig
    name: str
    describe: str
    x0: np.ndarray
    sigma: float
    final: str
    targets: Callable
    score: Callable
    ok: Callable
    ok_name: str
    reported: tuple[str, ...]
    plot: Callable
    loop: Callable
    cache_key: tuple
    speed: float
    speed_credit: float
    push: float = 0.0


def suite_for(trunk: str, root: str, leg_length: float, period: float) -> RobotSuite:
    """The robustness suite of a robot from its file, scaled to its size as the
    walker's is to its 0.8 m legs: pushes of 0.15 and 0.3 m/s on the trunk at four
    times over one cycle from 3 s; rough ground of 1.25% and 2.5% of the leg length RMS,
    correlated over 0.375 leg lengths, on a grid of 0.125 leg lengths (0.02-0.05 m),
    20 m long and 5 leg lengths either side (at least 1 m; the ``side`` camera, at about
    4 leg lengths, then looks at it from above it); slopes, masses and frictions as
    every robot's."""
    return RobotSuite(
        trunk=trunk, pushes=(0.15, 0.3),
        push_times=tuple(round(3.0 + k * period / 4, 4) for k in range(4)),
        roughness=(round(0.0125 * leg_length, 4), round(0.025 * leg_length, 4)),
        correlation=round(0.375 * leg_length, 4),
        extent=(-1.0, 20.0, max(1.0, round(5.0 * leg_length, 2))),
        cell=round(min(0.05, max(0.02, 0.125 * leg_length)), 3), planar=root == "planar")


def check_contacts(contacts: str, prepared: bool) -> None:
    if contacts not in CONTACTS:
        raise ValueError(f"contacts must be one of {', '.join(CONTACTS)}; got {contacts!r}")
    if prepared and contacts != "file":
        raise ValueError("the project's walker and quadruped run their files' contacts")


def check_gait(gait: str, n_legs: int) -> None:
    if gait not in GAITS[n_legs]:
        raise ValueError(f"a robot with {n_legs} legs has the gaits "
                         f"{', '.join(GAITS[n_legs])}; got {gait!r}")


# --- reading the file -----------------------------------------------------------------

def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_spec(path: Path) -> mujoco.MjSpec:
    if not path.is_file():
        raise RobotFileError(f"no MJCF file at {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except (ValueError, OSError) as exc:
        reason = " ".join(str(exc).split())
        raise RobotFileError(f"cannot load the MJCF model {path}: {reason}") from None


def _compile(spec: mujoco.MjSpec, path: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        reason = " ".join(str(exc).split())
        raise RobotFileError(f"cannot compile the MJCF model {path}: {reason}") from None


def _root(m: mujoco.MjModel, path: Path) -> str:
    """"free" or "planar" (slide x, slide z, hinge y on one body, x first)."""
    if m.njnt and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.jnt_bodyid[0] != 0:
        if m.body_parentid[m.jnt_bodyid[0]] == 0:
            return "free"
    if m.njnt >= 3:
        body = m.jnt_bodyid[0]
        t = m.jnt_type[:3]
        axes = np.abs(m.jnt_axis[:3])
        slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
        if (np.all(m.jnt_bodyid[:3] == body) and m.body_parentid[body] == 0
                and t[0] == slide and t[1] == slide and t[2] == hinge
                and axes[0, 0] > 0.99 and axes[1, 2] > 0.99 and axes[2, 1] > 0.99):
            return "planar"
    raise RobotFileError(f"{path}: the robot needs a free joint (<freejoint/>) or a planar "
                         "root (slide x, slide z, hinge y) as the first joints of a body "
                         "in the worldbody")


def _servo_joints(m: mujoco.MjModel, path: Path) -> tuple[str, ...]:
    """The actuated joints, in actuator order; every actuator must be a position servo on
    a hinge or slide joint with a control range."""
    if m.nu == 0:
        raise RobotFileError(f"{path}: the model has no actuators; jaxdmp drives joints "
                             "through position servos (<position joint=... kp=...>)")
    names = []
    for i in range(m.nu):
        act = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"#{i}"
        kp = m.actuator_gainprm[i, 0]
        servo = (m.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED
                 and m.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE and kp > 0
                 and abs(m.actuator_biasprm[i, 1] + kp) <= 1e-9 * kp
                 and m.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_NONE)
        if not servo:
            raise RobotFileError(
                f"{path}: actuator {act} is not a position servo (a torque <motor> or another "
                "kind); jaxdmp sends joint targets: write it as <position kp=...> or <general> "
                "with gainprm=\"kp\" biastype=\"affine\" biasprm=\"0 -kp -kv\"")
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise RobotFileError(f"{path}: actuator {act} drives no joint (a tendon or a "
                                 "site); jaxdmp's servos act on joints")
        j = m.actuator_trnid[i, 0]
        kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        if int(m.jnt_type[j]) not in kinds:
            raise RobotFileError(f"{path}: actuator {act} drives a ball or free joint")
        if not m.actuator_ctrllimited[i]:
            raise RobotFileError(f"{path}: actuator {act} has no control range; give it "
                                 "ctrlrange (or inheritrange=\"1\" from a limited joint)")
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j))
    return tuple(names)


def _keyframe(m: mujoco.MjModel, name: str, path: Path) -> int:
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, name)
    if k < 0:
        have = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, i) for i in range(m.nkey)]
        have = ", ".join(h or f"#{i}" for i, h in enumerate(have)) or "none"
        raise RobotFileError(f"{path}: no keyframe {name!r} for the stand pose (the file "
                             f"has: {have}); add <key name=\"{name}\" qpos=...> or name one")
    return k


def _body(m: mujoco.MjModel, name: str) -> int:
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if b < 0:
        raise ValueError(f"the model has no body {name!r} (trunk=)")
    return b


def _geom_names(m: mujoco.MjModel, ids) -> list[str]:
    return [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"#{int(g)}" for g in ids]


def _named_feet(m: mujoco.MjModel, feet) -> list[int]:
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in feet]
    missing = [f for f, i in zip(feet, ids, strict=True) if i < 0]
    if missing:
        raise ValueError(f"the model has no geom {', '.join(map(repr, missing))} (feet=); "
                         "name the foot geoms")
    return ids


def _collides(m: mujoco.MjModel, g: int) -> bool:
    return bool(m.geom_contype[g] or m.geom_conaffinity[g])


def _find_feet(m: mujoco.MjModel, d: mujoco.MjData, root: int) -> list[int]:
    """The lowest collision geom of each leaf body below the root, in the stand pose."""
    children = set(int(p) for p in m.body_parentid[1:])
    feet = []
    for b in range(1, m.nbody):
        if b in children or not _below(m, b, root) or b == root:
            continue
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and _collides(m, g)]
        if geoms:
            feet.append(min(geoms, key=lambda g: d.geom_xpos[g, 2] - _lowest_offset(m, d, g)))
    return feet


def _below(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return False


def _leg_joints(m: mujoco.MjModel, body: int, root: int) -> list[int]:
    """Indices of the actuators whose joints are on the chain root -> ``body``, root
    first."""
    chain = []
    while body not in (0, root):
        chain.append(body)
        body = int(m.body_parentid[body])
    chain = chain[::-1]
    joint_act = {int(m.actuator_trnid[i, 0]): i for i in range(m.nu)}
    out = []
    for b in chain:
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if j in joint_act:
                out.append(joint_act[j])
    return out


def _leg_places(hips: np.ndarray, trunk_frame) -> tuple[str, ...]:
    """Each leg's place from its first joint's position in the trunk's frame."""
    pos, rot = trunk_frame
    local = (hips - pos) @ rot  # rows: hips in the trunk's frame
    n = len(hips)
    side = ["L" if y > 0 else "R" for y in local[:, 1]]
    if n == 2:
        if side[0] == side[1]:  # the legs sit in one plane: the file's order
            side = ["L", "R"]
        return tuple(side)
    fore = ["F" if x > np.mean(local[:, 0]) else "H" for x in local[:, 0]]
    places = tuple(f + s for f, s in zip(fore, side, strict=True))
    if sorted(places) != ["FL", "FR", "HL", "HR"]:
        raise RobotFileError("the four legs are not two fore and two hind, one of each "
                             f"on each side (their places: {', '.join(places)})")
    return places


def _leg_order(legs) -> list[int]:
    rank = {p: i for i, p in enumerate(("FL", "FR", "HL", "HR", "L", "R"))}
    return sorted(range(len(legs)), key=lambda i: rank[legs[i]])


def _lowest_offset(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    """m: how far the geom's lowest point lies below its centre, in its current pose."""
    if int(m.geom_type[g]) not in SHAPES:
        return float(m.geom_rbound[g])
    return float(lowest_offset(int(m.geom_type[g]), m.geom_size[g],
                               d.geom_xmat[g].reshape(3, 3)[2], np))


SHAPES = tuple(int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX,
                                mujoco.mjtGeom.mjGEOM_ELLIPSOID))


def lowest_offset(kind: int, size, z_row, xp=np):
    """How far a geom's lowest point lies below its centre (m), from its type, its size
    (3,) and ``z_row`` (..., 3), the world z components of its x, y and z axes (the third
    row of its rotation matrix); ``xp``: numpy or jax.numpy."""
    z = xp.abs(z_row)
    if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return size[0] + 0.0 * z[..., 2]
    if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
        return size[0] + size[1] * z[..., 2]
    if kind == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
        return size[1] * z[..., 2] + size[0] * xp.sqrt(xp.maximum(0.0, 1 - z[..., 2] ** 2))
    if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
        return size[0] * z[..., 0] + size[1] * z[..., 1] + size[2] * z[..., 2]
    return xp.sqrt((size[0] * z_row[..., 0]) ** 2 + (size[1] * z_row[..., 1]) ** 2
                   + (size[2] * z_row[..., 2]) ** 2)  # ellipsoid


# --- what the model gets added ------------------------------------------------------------

def _add_scene(spec: mujoco.MjSpec, trunk: str, leg_length: float) -> str:
    """A checkered floor (where no plane is in the worldbody), a light (where there is
    none) and a ``side`` camera that tracks the trunk from about four leg lengths
    (where there is none). Returns the floor's name (an unnamed plane is named
    ``floor``)."""
    world = spec.worldbody
    planes = [g for g in world.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    if planes and not planes[0].name:
        planes[0].name = "floor"
    if not planes:
        spec.add_texture(name=SENSOR_PREFIX + "grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[.2, .3, .4],
                         rgb2=[.1, .15, .2], width=512, height=512)
        mat = spec.add_material(name=SENSOR_PREFIX + "grid", texrepeat=[60, 60])
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = SENSOR_PREFIX + "grid"
        world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                       material=SENSOR_PREFIX + "grid", contype=1, conaffinity=1, condim=3)
    if not [light for light in spec.lights]:
        world.add_light(pos=[0, -2, 3], dir=[0, 1, -1.5],
                        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    if not any(c.name == "side" for c in spec.cameras):
        body = spec.body(trunk)
        body.add_camera(name="side", pos=[0, -(0.1 + 4 * leg_length), 0.1 * leg_length / 0.31],
                        xyaxes=[1, 0, 0, 0, 0.15, 1],
                        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)
    return planes[0].name if planes else "floor"


def _foot_pairs(spec: mujoco.MjSpec, feet, floor: str) -> None:
    """Each foot's contact with the floor as an explicit ``<pair>`` with the parameters
    MuJoCo gives the two geoms' contact (the larger friction, margin, gap and condim;
    solref and solimp averaged; the higher ``priority``'s where they differ),
    and an ``<exclude>`` of the world and the foot's body, so that the contact is not made
    twice. The foot's body then touches the floor through the foot only; other bodies
    keep the file's collisions. A foot that the file already pairs is left as it is."""
    paired = {n for p in spec.pairs for n in (p.geomname1, p.geomname2)}
    m = spec.compile()  # the geoms' parameters, defaults resolved
    f = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, floor)
    for name in feet:
        if name in paired:
            continue
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if m.geom_priority[g] != m.geom_priority[f]:
            top = g if m.geom_priority[g] > m.geom_priority[f] else f
            friction, solref, solimp = (m.geom_friction[top], m.geom_solref[top],
                                        m.geom_solimp[top])
            condim = m.geom_condim[top]
        else:
            w = 0.5  # MuJoCo 4 mixes the two geoms' solref and solimp equally
            friction = np.maximum(m.geom_friction[g], m.geom_friction[f])
            solref = w * m.geom_solref[g] + (1 - w) * m.geom_solref[f]
            solimp = w * m.geom_solimp[g] + (1 - w) * m.geom_solimp[f]
            condim = max(m.geom_condim[g], m.geom_condim[f])
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
        spec.add_exclude(bodyname1="world", bodyname2=body)
        spec.add_pair(geomname1=name, geomname2=floor, condim=int(condim),
                      friction=[friction[0], friction[0], friction[1], friction[2],
                                friction[2]],
                      solref=[float(x) for x in solref], solimp=[float(x) for x in solimp],
                      margin=float(max(m.geom_margin[g], m.geom_margin[f])),
                      gap=float(max(m.geom_gap[g], m.geom_gap[f])))


def _limit_contacts(spec: mujoco.MjSpec, contacts: str, feet) -> None:
    """Leave out the collisions that ``contacts`` does not keep (:data:`CONTACTS`):
    for "floor" and "feet", an ``<exclude>`` of every two of the robot's bodies (the root
    joint's body and those below it) and no explicit pair between two of its geoms; for
    "feet", also no contype or conaffinity on its other geoms, nor explicit pairs of
    theirs. The world's geoms (the floor, terrain) keep theirs."""
    if contacts == "file":
        return
    m = spec.compile()
    root = int(m.jnt_bodyid[0])
    robot = [b for b in range(1, m.nbody) if _below(m, b, root)]
    bodies = spec.bodies  # in the compiled model's order
    for b in robot:
        if not bodies[b].name:  # an exclude names its bodies
            bodies[b].name = f"{SENSOR_PREFIX}body{b}"
    names = [bodies[b].name for b in robot]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            spec.add_exclude(bodyname1=a, bodyname2=b)
    own = set(np.flatnonzero(np.isin(m.geom_bodyid, robot)).tolist())
    keep = own if contacts == "floor" else {
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in feet}
    geoms = spec.geoms  # in the compiled model's order
    for g in own - keep:
        geoms[g].contype = geoms[g].conaffinity = 0
    for p in list(spec.pairs):
        ids = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
               for n in (p.geomname1, p.geomname2)}
        if ids <= own or ids & (own - keep):
            spec.delete(p)


def _check_stands(robot: Robot) -> None:
    """The robot stands :data:`STAND_TEST_S` s in C MuJoCo, servos holding the stand
    pose, from the pose on the floor; every foot on the ground at the end."""
    m = robot.model()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY,
                                                         robot.keyframe))
    qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    d.qpos[qadr] = robot.stand
    d.qvel[:] = 0.0
    mujoco.mj_kinematics(m, d)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in robot.feet]
    low = min(d.geom_xpos[g, 2] - r for g, r in zip(feet, robot.foot_radius, strict=True))
    d.qpos[2 if robot.root == "free" else 1] -= low
    d.ctrl[:] = robot.stand
    mujoco.mj_forward(m, d)
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.trunk)
    for _ in range(round(STAND_TEST_S / m.opt.timestep)):
        mujoco.mj_step(m, d)
    up = d.xmat[trunk].reshape(3, 3)[:, 2]
    height, tilt = d.xpos[trunk, 2], math.acos(min(1.0, max(-1.0, up[2])))
    if not (np.all(np.isfinite(d.qpos)) and height >= robot.min_trunk_height
            and tilt <= robot.max_tilt):
        raise RobotFileError(
            f"{robot.path}: the robot falls standing still in keyframe {robot.keyframe!r} "
            f"(after {STAND_TEST_S:g} s the trunk is at {height:.3f} m, tilted "
            f"{tilt:.2f} rad); check the servo gains and the stand pose")
    on = {int(g) for c in d.contact[:d.ncon] for g in (c.geom1, c.geom2)}
    off = [f for f, g in zip(robot.feet, feet, strict=True) if g not in on]
    if off:
        raise RobotFileError(f"{robot.path}: standing in keyframe {robot.keyframe!r}, the "
                             f"feet {', '.join(off)} do not touch the ground")
