"""The simulated UR3 arm, a Robotiq 2F-85-like parallel gripper and the wrist RGB-D camera, built into an MjSpec.

Kinematics: the UR3 from its published standard DH parameters (Denavit-Hartenberg, `T_i = Rz(q_i) Tz(d_i) Tx(a_i)
Rx(alpha_i)`), so that with the same joint angles the simulated flange pose equals the real controller's
`getActualTCPPose()` with a zero TCP offset. The world frame is the DH base frame {0}; the site `tool_flange` is
DH frame {6} (UR "tool0": z out of the flange).

Gripper: two fingers that slide along the tool y-axis, coupled by a joint equality and driven through a fixed
tendon (their summed travel, i.e. how far the gripper has closed) by one force-limited position servo. The
tendon coupling matters: independent finger servos let a held part drift sideways when the arm accelerates
(measured, see ENVIRONMENT.md). Pads use the contact settings measured to hold a cylinder without pivoting.
The site `tcp` lies between the pad centres; a cylinder grasped there has its axis along tool x.

Camera: `wrist_camera` on a bracket beside the gripper, offset along tool -x (perpendicular to the finger travel,
so the fingers stay at the image edge) and a little ahead of the flange, tilted toward the tool axis. Its nominal
OpenCV pose in the tool frame is `nominal_T_tool_camera()`; the built mount is perturbed by a few millimetres and
tenths of a degree from `rng`, and only the simulator and the judge know the true value (`ArmInfo`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.config import Scenario
from graspfill.frames import Matrix4, make_transform, rot_y, rot_z, rotation_about
from graspfill.sim.truth import body_pose
from graspfill.ur3 import (  # noqa: F401 (the arm's chain, re-exported)
    UR3_A,
    UR3_ALPHA,
    UR3_D,
    UR3_JOINT_RANGE,
    dh_link,
    ur3_forward_kinematics,
)

UR3_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
# UR3 maximum joint speeds: 180 deg/s for base, shoulder and elbow, 360 deg/s for the wrists.
UR3_MAX_JOINT_SPEED = np.deg2rad([180.0, 180.0, 180.0, 360.0, 360.0, 360.0])
# Ranges: UR3 joints turn +-360 deg; the elbow is limited to +-175 deg here because a real elbow folding
# further hits its own upper arm (the capsule model does not check self-collision).
# Link masses (kg) of UR's published dynamics model, links 1..6 (total arm 11 kg with the 2 kg base).
UR3_LINK_MASS = (2.0, 3.42, 1.26, 0.8, 0.8, 0.35)
# Tucked in, tool straight down, flange at (0.16, -0.15, 0.25) m: between the platform (-y) and the face (+x),
# clear of both, so that joint moves from here to either do not sweep the hand through the face (0.5 rad further
# round than before the face moved to x = 0.30 m: the wrist camera touched an upright face from (0.22, -0.06)).
UR3_HOME = np.array([3 * np.pi / 4 - 0.5, -2.0, 2.2, -2.2 + 2.0 - np.pi / 2, -np.pi / 2, 0.0])

GRIPPER_STROKE = 0.085
"""Robotiq 2F-85: 85 mm between the pads when fully open."""
GRIPPER_FORCE_RANGE = (20.0, 235.0)
"""N, the 2F-85's grip-force range."""
GRIPPER_SPEED_RANGE = (0.020, 0.150)
"""m/s of opening change, the 2F-85's speed range."""

# Contact settings measured to hold a parallel-jaw grasp on a cylinder (ENVIRONMENT.md).
PAD_FRICTION = (1.5, 0.05, 0.0001)
PAD_SOLREF = (0.004, 1.0)
PAD_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)

# Collision bits: robot geoms collide with the world (bit 0) but not with each other.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1

PALM_Z = 0.100
"""Distance from the flange to the palm (the face the fingers stick out of), like a 2F-85 with its coupling."""
FINGER_LENGTH = 0.060
COUPLING_RADIUS = 0.038
HOUSING_HALF_X = 0.030

_CAMERA_OFFSET = np.array([-0.070, 0.0, 0.035])
"""Nominal camera optical centre in the tool frame: 7 cm to the side, 3.5 cm ahead of the flange."""
_CAMERA_TILT_DEG = 10.0
"""Toe-in toward the tool axis, so the image centre meets the axis about 0.4 m ahead of the camera."""


def nominal_T_tool_camera() -> Matrix4:
    """The drawing-board camera mount: OpenCV camera frame (x right, y down, z forward) in the tool0 frame.

    Position (-0.070, 0, 0.035) m; rotation R = Ry(+10 deg) @ Rz(-90 deg): camera z is tool z tilted 10 deg
    toward the tool axis, image x (right) is tool -y and image y (down) is tool +x. The gripper therefore sits
    below the image centre and its fingers, which travel along tool y, move left and right in the image; a held
    cartridge (axis along tool x) runs up and down the image.
    """
    R = rot_y(np.deg2rad(_CAMERA_TILT_DEG)) @ rot_z(-np.pi / 2)
    return make_transform(R, _CAMERA_OFFSET)


@dataclass(frozen=True)
class GripperGeometry:
    """Finger dimensions, sized from the scenario so that closed fingertips fit into the smallest hole (they push
    cartridges to depth) and pads can reach a lying cartridge's equator without touching the platform."""

    finger_width: float
    """Along tool x (the held cartridge's axis)."""
    finger_thickness: float
    """Along tool y, finger body without pad."""
    pad_thickness: float
    pad_half_length: float
    """Half the pad's extent along tool z; the tcp is at the pad centre."""

    @property
    def tcp_z(self) -> float:
        """Distance of the tcp from the flange along tool z."""
        return PALM_Z + FINGER_LENGTH - self.pad_half_length - 0.001

    @property
    def tip_z(self) -> float:
        """Distance of the fingertips from the flange along tool z."""
        return PALM_Z + FINGER_LENGTH

    @property
    def half_extent_x(self) -> float:
        """Half the gripper's extent along tool x (its coupling is the widest part): when a held cartridge is
        inserted with tool x along the hole axis, this much of the hand is ahead of the tcp."""
        return max(COUPLING_RADIUS, HOUSING_HALF_X, self.finger_width / 2)

    @property
    def outline(self) -> tuple[tuple[float, float, float], ...]:
        """The hand (camera left out) as slabs along tool z: (from, to, half extent along tool x), flange first.
        Narrow fingers under a wide body: a grip that leans the hand back along a held cartridge lets more of
        the cartridge into a hole before the body meets the face."""
        return (
            (0.0, 0.024, COUPLING_RADIUS),
            (0.024, PALM_Z, HOUSING_HALF_X),
            (PALM_Z, self.tip_z, self.finger_width / 2),
        )

    @property
    def closed_tip_size(self) -> tuple[float, float]:
        """(x, y) extent of the two closed fingertips together."""
        return (self.finger_width, 2.0 * (self.finger_thickness + self.pad_thickness))

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> GripperGeometry:
        hole_d = min(d for d in scenario.face.holes.diameters_mm) / 1000.0
        cart_d = min(c.diameter for c in scenario.cartridges)
        width = float(np.clip(0.5 * hole_d, 0.006, 0.022))
        total = float(np.clip(0.25 * hole_d, 0.003, 0.010))
        return cls(
            finger_width=width,
            finger_thickness=0.65 * total,
            pad_thickness=0.35 * total,
            pad_half_length=float(np.clip(0.6 * cart_d, 0.004, 0.012)),
        )


@dataclass(frozen=True)
class ArmInfo:
    """Names and facts of the arm that `add_arm` built. `T_tool_camera_true` is ground truth: only the simulator
    (SimCamera) and the judge may read it; the controller uses its own calibration."""

    joint_names: tuple[str, ...]
    position_actuators: tuple[str, ...]
    velocity_actuators: tuple[str, ...]
    finger_joints: tuple[str, str]
    gripper_actuator: str
    gripper_tendon: str
    flange_site: str
    tcp_site: str
    camera_name: str
    camera_body: str
    robot_bodies: tuple[str, ...]
    pad_geoms: tuple[str, str]
    fingertip_geoms: tuple[str, str]
    T_tool_camera_true: Matrix4
    T_tool_camera_nominal: Matrix4
    T_tool_tcp: Matrix4
    gripper: GripperGeometry
    home_q: NDArray[np.float64] = field(default_factory=lambda: UR3_HOME.copy())
    joint_range: NDArray[np.float64] = field(default_factory=lambda: UR3_JOINT_RANGE.copy())
    max_joint_speed: NDArray[np.float64] = field(default_factory=lambda: UR3_MAX_JOINT_SPEED.copy())
    max_width: float = GRIPPER_STROKE
    camera_width: int = 640
    camera_height: int = 480
    camera_fovy_deg: float = 42.5


def _quat(R: NDArray[np.float64]) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(np.asarray(R, dtype=float)[:3, :3]).reshape(9))
    return q.tolist()


def _perturbation(rng: np.random.Generator) -> Matrix4:
    """A small random mount error: about 2 mm and 0.5 deg (1 sigma), clipped to 5 mm and 1.5 deg."""
    t = np.clip(rng.normal(0.0, 0.002, 3), -0.005, 0.005)
    axis = rng.normal(size=3)
    angle = float(np.clip(abs(rng.normal(0.0, np.deg2rad(0.5))), 0.0, np.deg2rad(1.5)))
    return make_transform(rotation_about(axis, angle), t)


def _robot_geom(body: mujoco.MjsBody, name: str, **kw: object) -> mujoco.MjsGeom:
    g = body.add_geom(name=name, **kw)
    g.contype = ROBOT_CONTYPE
    g.conaffinity = ROBOT_CONAFFINITY
    return g


_ARM_RGBA = [0.72, 0.74, 0.78, 1.0]
_JOINT_RGBA = [0.25, 0.42, 0.62, 1.0]
_GRIPPER_RGBA = [0.15, 0.15, 0.17, 1.0]
_PAD_RGBA = [0.08, 0.08, 0.08, 1.0]


def _add_ur3(spec: mujoco.MjSpec) -> mujoco.MjsBody:
    """The six links; returns the tool0 body (DH frame {6})."""
    # MjSpec reads hinge ranges in the compiler's angle unit (degrees unless the scene says otherwise).
    to_unit = np.rad2deg if spec.compiler.degree else (lambda x: x)
    cap = mujoco.mjtGeom.mjGEOM_CAPSULE
    cyl = mujoco.mjtGeom.mjGEOM_CYLINDER
    base = spec.worldbody.add_body(name="ur3_base")
    _robot_geom(base, "ur3_base_geom", type=cyl, size=[0.045, 0.04, 0], pos=[0, 0, 0.04], rgba=_ARM_RGBA)
    # Geometry per link in its own (joint) frame: the joint axis is z. Offsets follow the UR3's outline: the
    # upper arm sits ~12 cm out along the shoulder axis, the forearm ~3 cm (d4 is what is left of that offset).
    link_geoms: list[list[dict[str, object]]] = [
        [dict(type=cyl, size=[0.045, 0.045, 0], pos=[0, 0, 0.09], rgba=_JOINT_RGBA)],
        [
            dict(type=cyl, size=[0.045, 0.06, 0], pos=[0, 0, 0.06], rgba=_JOINT_RGBA),
            dict(type=cap, size=[0.038, 0, 0], fromto=[0, 0, 0.12, UR3_A[1], 0, 0.12], rgba=_ARM_RGBA),
        ],
        [
            dict(type=cyl, size=[0.038, 0.05, 0], pos=[0, 0, 0.07], rgba=_JOINT_RGBA),
            dict(type=cap, size=[0.032, 0, 0], fromto=[0, 0, 0.03, UR3_A[2] + 0.03, 0, 0.03], rgba=_ARM_RGBA),
        ],
        [dict(type=cyl, size=[0.032, 0.045, 0], pos=[0, 0, -0.0], rgba=_JOINT_RGBA)],
        [dict(type=cyl, size=[0.032, 0.045, 0], pos=[0, 0, 0.0], rgba=_JOINT_RGBA)],
        [dict(type=cyl, size=[0.032, 0.02, 0], pos=[0, 0, 0.062], rgba=_JOINT_RGBA)],
    ]
    parent = base
    T_parent_child = np.eye(4)
    for i in range(6):
        body = parent.add_body(name=f"ur3_link{i + 1}", pos=T_parent_child[:3, 3].tolist(), quat=_quat(T_parent_child))
        body.gravcomp = 1.0  # the UR controller compensates the arm's own weight; payloads still sag
        lo, hi = UR3_JOINT_RANGE[i]
        body.add_joint(
            name=UR3_JOINTS[i],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[float(to_unit(lo)), float(to_unit(hi))],
            armature=0.4 if i < 3 else 0.1,  # reflected rotor inertia of the harmonic drives
            damping=1.0,
        )
        geoms = link_geoms[i]
        for k, g in enumerate(geoms):
            _robot_geom(body, f"ur3_link{i + 1}_geom{k}", mass=UR3_LINK_MASS[i] / len(geoms), **g)
        parent = body
        T_parent_child = dh_link(i, 0.0) + 0.0  # + 0.0: the -0.0 that sin 0 gives made 0.0, as the model always had
    tool0 = parent.add_body(name="ur3_tool0", pos=T_parent_child[:3, 3].tolist(), quat=_quat(T_parent_child))
    tool0.gravcomp = 1.0
    tool0.add_site(name="tool_flange", size=[0.004, 0, 0], rgba=[1, 0, 0, 0.5])
    return tool0


def _add_gripper(spec: mujoco.MjSpec, tool0: mujoco.MjsBody, geo: GripperGeometry) -> None:
    box = mujoco.mjtGeom.mjGEOM_BOX
    cyl = mujoco.mjtGeom.mjGEOM_CYLINDER
    _robot_geom(tool0, "gripper_coupling", type=cyl, size=[COUPLING_RADIUS, 0.012, 0], pos=[0, 0, 0.012], mass=0.15,
                rgba=_GRIPPER_RGBA)  # fmt: skip
    _robot_geom(tool0, "gripper_housing", type=box, size=[HOUSING_HALF_X, 0.045, (PALM_Z - 0.024) / 2],
                pos=[0, 0, 0.024 + (PALM_Z - 0.024) / 2], mass=0.75, rgba=_GRIPPER_RGBA)  # fmt: skip
    half_travel = GRIPPER_STROKE / 2
    finger_names = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # The finger body's origin is its pad surface at the pad centre, placed at the fully open position.
        finger = tool0.add_body(name=f"gripper_{side}_finger", pos=[0, sign * half_travel, geo.tcp_z])
        finger.gravcomp = 1.0
        finger.add_joint(
            name=f"gripper_{side}_joint",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, -sign, 0],
            range=[0.0, half_travel],
            armature=0.2,
            damping=5.0,
        )
        finger_names.append(f"gripper_{side}_joint")
        t_pad, t_f = geo.pad_thickness, geo.finger_thickness
        z_top = PALM_Z - geo.tcp_z  # palm face, in finger coordinates (negative: towards the flange)
        z_tip = geo.tip_z - geo.tcp_z
        _robot_geom(finger, f"gripper_{side}_finger_geom", type=box,
                    size=[geo.finger_width / 2, t_f / 2, (z_tip - z_top) / 2],
                    pos=[0, sign * (t_pad + t_f / 2), (z_tip + z_top) / 2], mass=0.05, rgba=_GRIPPER_RGBA)  # fmt: skip
        pad = _robot_geom(finger, f"gripper_{side}_pad", type=box,
                          size=[geo.finger_width / 2, t_pad / 2, geo.pad_half_length],
                          pos=[0, sign * t_pad / 2, 0], mass=0.01, rgba=_PAD_RGBA)  # fmt: skip
        pad.friction = list(PAD_FRICTION)
        pad.condim = 4
        pad.solref = list(PAD_SOLREF)
        pad.solimp = list(PAD_SOLIMP)
        pad.priority = 1  # the pad's friction and solver settings win over the cartridge's
        # The fingertip (what pushes a cartridge to depth) is its own thin geom so the protective stop can tell
        # a push from a grip.
        _robot_geom(finger, f"gripper_{side}_tip", type=box,
                    size=[geo.finger_width / 2, (t_pad + t_f) / 2, 0.0005],
                    pos=[0, sign * (t_pad + t_f) / 2, z_tip - 0.0005], mass=0.001, rgba=_GRIPPER_RGBA)  # fmt: skip
    tendon = spec.add_tendon(name="gripper_closing")
    for j in finger_names:
        tendon.wrap_joint(j, 1.0)  # tendon length = summed finger travel = how far the gripper has closed
    eq = spec.add_equality(name="gripper_coupling", type=mujoco.mjtEq.mjEQ_JOINT, name1=finger_names[0],
                           name2=finger_names[1])  # fmt: skip
    eq.data[:5] = [0, 1, 0, 0, 0]
    eq.solref = [0.002, 1.0]
    act = spec.add_actuator(name="gripper_drive", target="gripper_closing",
                            trntype=mujoco.mjtTrn.mjTRN_TENDON)  # fmt: skip
    act.set_to_position(kp=10000.0, kv=150.0)
    act.ctrlrange = [0.0, GRIPPER_STROKE]
    act.ctrllimited = True
    act.forcelimited = True
    act.forcerange = [-GRIPPER_FORCE_RANGE[1], GRIPPER_FORCE_RANGE[1]]
    tool0.add_site(name="tcp", pos=[0, 0, geo.tcp_z], size=[0.003, 0, 0], rgba=[0, 1, 0, 0.5])


def _add_camera(tool0: mujoco.MjsBody, T_tool_camera: Matrix4, scenario: Scenario) -> None:
    box = mujoco.mjtGeom.mjGEOM_BOX
    nominal = nominal_T_tool_camera()
    # Bracket from the coupling to the camera body (nominal place; the perturbation is a mounting error).
    _robot_geom(tool0, "camera_bracket", type=box, size=[0.012, 0.010, 0.004],
                pos=[(-0.038 + nominal[0, 3]) / 2, 0, 0.008], mass=0.05, rgba=_GRIPPER_RGBA)  # fmt: skip
    cam_body = tool0.add_body(name="wrist_camera_body", pos=T_tool_camera[:3, 3].tolist(), quat=_quat(T_tool_camera))
    cam_body.gravcomp = 1.0
    # D435i housing (90 x 25 x 25 mm) behind the optical centre, so the camera does not see its own box.
    _robot_geom(cam_body, "wrist_camera_housing", type=box, size=[0.045, 0.0125, 0.0125],
                pos=[0, 0, -0.0135], mass=0.07, rgba=[0.1, 0.1, 0.12, 1.0])  # fmt: skip
    cam = cam_body.add_camera(name="wrist_camera")
    cam.quat = _quat(np.diag([1.0, -1.0, -1.0]))  # MuJoCo cameras look along -z with y up; OpenCV: +z, y down
    cam.fovy = float(scenario.camera.fovy_deg)
    cam.resolution = [int(scenario.camera.width), int(scenario.camera.height)]


def _add_actuators(spec: mujoco.MjSpec) -> tuple[list[str], list[str]]:
    """Per joint a stiff position servo plus a velocity servo fed with the trajectory's velocity (feed-forward),
    so the arm tracks a moving reference without the lag a pure PD servo has."""
    pos_names, vel_names = [], []
    for i, joint in enumerate(UR3_JOINTS):
        kp = 6000.0 if i < 3 else 1500.0
        kv = 2.0 * np.sqrt(kp * (0.9 if i < 3 else 0.15))  # near critical damping for the reflected inertia
        a = spec.add_actuator(name=f"{joint}_pos", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp)
        a.ctrlrange = UR3_JOINT_RANGE[i].tolist()
        a.ctrllimited = True
        v = spec.add_actuator(name=f"{joint}_vel", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        v.set_to_velocity(kv=float(kv))
        v.ctrlrange = [-float(UR3_MAX_JOINT_SPEED[i]) * 1.2, float(UR3_MAX_JOINT_SPEED[i]) * 1.2]
        v.ctrllimited = True
        pos_names.append(a.name)
        vel_names.append(v.name)
    return pos_names, vel_names


HELD_PROBE = "held_probe"
"""A mocap cylinder that never collides in the physics (contype 0) and is invisible: `SimRobot.collision_free`
sizes and places it where the controller believes a held cartridge is, and asks what it would strike. The
obstacle probes do the same for cartridges the controller has seen lying on the platform."""


OBSTACLE_PROBES = 8
"""How many seen obstacles (cylinders a controller found in its images) one collision query can hold."""


UPPER_ARM_BODIES = ("ur3_link1", "ur3_link2", "ur3_link3")
"""Shoulder, upper arm and forearm: the links that must stay high over the platform (the wrist and the hand
go down to pick)."""
SLAB_PROBE = "slab_probe"
"""A box probe for a space the arm's upper links must keep out of (over the platform, below its loads' top)."""


def obstacle_probe(k: int) -> str:
    return f"obstacle_probe_{k}"


def _add_held_probe(spec: mujoco.MjSpec) -> None:
    # At the base (inside the base link), not far away: a distant body would grow the model's extent, and the
    # renderer's near and far planes scale with it.
    for name in (HELD_PROBE, SLAB_PROBE, *(obstacle_probe(k) for k in range(OBSTACLE_PROBES))):
        body = spec.worldbody.add_body(name=name, mocap=True, pos=[0.0, 0.0, 0.05])
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX if name == SLAB_PROBE else mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.01, 0.01, 0.01],
            contype=0,
            conaffinity=0,
            group=5,
            rgba=[0.0, 0.0, 0.0, 0.0],
        )


def add_arm(spec: mujoco.MjSpec, *, scenario: Scenario, rng: np.random.Generator) -> ArmInfo:
    """Add the UR3 (base at the world origin), the gripper and the wrist camera to `spec`.

    `rng` draws the camera's mounting error (the only randomness here). The spec's options are left to the
    scene, which must use the contact settings in ENVIRONMENT.md (implicitfast, elliptic cones, impratio 100).
    """
    geo = GripperGeometry.for_scenario(scenario)
    tool0 = _add_ur3(spec)
    _add_gripper(spec, tool0, geo)
    nominal = nominal_T_tool_camera()
    true = nominal @ _perturbation(rng)
    _add_camera(tool0, true, scenario)
    pos_names, vel_names = _add_actuators(spec)
    _add_held_probe(spec)
    bodies = ("ur3_base", *(f"ur3_link{i + 1}" for i in range(6)), "ur3_tool0", "gripper_left_finger",
              "gripper_right_finger", "wrist_camera_body")  # fmt: skip
    return ArmInfo(
        joint_names=UR3_JOINTS,
        position_actuators=tuple(pos_names),
        velocity_actuators=tuple(vel_names),
        finger_joints=("gripper_left_joint", "gripper_right_joint"),
        gripper_actuator="gripper_drive",
        gripper_tendon="gripper_closing",
        flange_site="tool_flange",
        tcp_site="tcp",
        camera_name="wrist_camera",
        camera_body="wrist_camera_body",
        robot_bodies=bodies,
        pad_geoms=("gripper_left_pad", "gripper_right_pad"),
        fingertip_geoms=("gripper_left_tip", "gripper_right_tip"),
        T_tool_camera_true=true,
        T_tool_camera_nominal=nominal,
        T_tool_tcp=make_transform(translation=[0, 0, geo.tcp_z]),
        gripper=geo,
        camera_width=int(scenario.camera.width),
        camera_height=int(scenario.camera.height),
        camera_fovy_deg=float(scenario.camera.fovy_deg),
    )


def camera_pose_cv(model: mujoco.MjModel, data: mujoco.MjData, camera: str = "wrist_camera") -> Matrix4:
    """T_world_camera of a MuJoCo camera in the OpenCV convention (live, after mj_forward or a step)."""
    c = data.cam(camera)
    R = c.xmat.reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    return make_transform(R, c.xpos)


def flange_pose(model: mujoco.MjModel, data: mujoco.MjData) -> Matrix4:
    """T_world_tool0 of the built arm (live)."""
    s = data.site("tool_flange")
    return make_transform(s.xmat.reshape(3, 3), s.xpos)


__all__ = [
    "ArmInfo",
    "GripperGeometry",
    "add_arm",
    "body_pose",
    "camera_pose_cv",
    "flange_pose",
    "nominal_T_tool_camera",
    "ur3_forward_kinematics",
]
