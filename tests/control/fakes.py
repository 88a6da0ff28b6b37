"""A kinematic cell for testing the controller: robot, gripper, RGB-D camera, detectors and a localiser.

The world holds cartridges (cylinders) lying on a platform and holes in a vertical face. The camera ray-casts
the cylinders and the platform plane for depth, the detectors project what is in view into the image, and the
gripper grasps a cartridge only when the TCP closes on its axis, so the controller's frame chain, planning and
checks all have to be right for a cycle to succeed. Only these fakes know the world; the controller does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspfill.config import Box, CellSpec
from graspfill.control.types import GripperGeometry
from graspfill.errors import HardwareError, LocalizationError
from graspfill.frames import Intrinsics, Matrix4, invert, look_at, make_transform, rot_x
from graspfill.interfaces import GripperState, HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame

GEOMETRY = GripperGeometry()
# Camera beside the flange, looking at the TCP, image columns along the jaws (tool y), as a D435i on a bracket.
T_TOOL_CAMERA = look_at((-0.06, 0.0, 0.03), (0.0, 0.0, 0.15), up=(-1.0, 0.0, 0.0))
INTRINSICS = Intrinsics.from_fovy(np.deg2rad(42.5), 160, 120)
FACE_X = 0.42
CELL = CellSpec(face_center=(FACE_X, 0.0, 0.20), platform_center=(0.0, -0.30, 0.0), keep_out=[])


@dataclass
class Cartridge:
    center: np.ndarray
    """Axis midpoint in the base frame when lying on the platform."""
    yaw: float
    """Direction of the axis about base z."""
    diameter: float = 0.032
    length: float = 0.12
    state: str = "platform"  # platform | held | inserted | fallen
    T_tcp_cartridge: Matrix4 | None = None
    tip_error: float | None = None
    """At the release in a hole: distance of the leading tip from the hole axis, metres."""

    @property
    def axis(self) -> np.ndarray:
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])


@dataclass
class Hole:
    point: np.ndarray
    diameter: float = 0.045


@dataclass
class World:
    cartridges: list[Cartridge]
    holes: list[Hole]
    grip_offset: Matrix4 = field(default_factory=lambda: np.eye(4))
    """How a grasped cartridge ends up in the hand relative to the TCP (tilt, offsets)."""
    falls_out: bool = False
    """A cartridge let go of in a hole falls out of it (as one with too little of it inside does)."""
    drops_in_transfer: bool = False
    """A held cartridge has left the hand by the time the controller asks the gripper near the face."""
    rear_found_within: float | None = None
    """The rear end of a cartridge let go of in a hole lies deeper than the controller believes: a close finds
    it only with the TCP within this distance of the face."""
    turns_in_transfer_deg: float = 0.0
    """A held cartridge has turned this far in the grip (about the TCP's x) by the time it nears the face."""


class FakeRobot:
    """Moves instantly; time advances by distance / speed. Can raise a protective stop after N moves."""

    def __init__(self, stop_after_moves: int | None = None, blocked_at_face: int = 0) -> None:
        self.pose = make_transform(np.diag([1.0, -1.0, -1.0]), (0.15, -0.15, 0.40))
        self.moves: list[tuple[str, Matrix4, float, float]] = []
        self.clock = 0.0
        self.stop_after_moves = stop_after_moves
        self.stopped = False
        self.blocked_at_face = blocked_at_face
        """The first this many moves towards the face that end within 0.1 m of it stop 1 cm short (a cartridge
        against the hole's rim)."""

    def tool_pose(self) -> Matrix4:
        return self.pose.copy()

    def joint_positions(self) -> np.ndarray:
        return np.zeros(6)

    def move_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> None:
        if self.stopped:
            raise HardwareError("robot is in a protective stop: motion refused")
        if not self.is_reachable(T_base_tool):
            raise AssertionError("the controller sent an unreachable pose without checking it")
        target = np.asarray(T_base_tool, dtype=float).copy()
        towards_face = target[0, 3] > self.pose[0, 3] + 1e-6
        if self.blocked_at_face > 0 and towards_face and (target @ GEOMETRY.T_tool_tcp)[0, 3] > FACE_X - 0.1:
            self.blocked_at_face -= 1
            way = target[:3, 3] - self.pose[:3, 3]
            target[:3, 3] -= 0.01 * way / np.linalg.norm(way)
        distance = float(np.linalg.norm(target[:3, 3] - self.pose[:3, 3]))
        self.clock += distance / speed + 0.05
        self.pose = target
        self.moves.append(("linear", self.pose.copy(), speed, acceleration))
        if self.stop_after_moves is not None and len(self.moves) >= self.stop_after_moves:
            self.stopped = True

    def move_joints(self, q: np.ndarray, speed: float, acceleration: float) -> None:
        raise NotImplementedError

    def is_reachable(self, T_base_tool: Matrix4) -> bool:
        p = np.asarray(T_base_tool)[:3, 3]
        return bool(np.linalg.norm(p - np.array([0.0, 0.0, 0.15])) < 0.62 and p[2] > -0.02)

    def is_protective_stopped(self) -> bool:
        return self.stopped

    def reset_protective_stop(self) -> None:
        self.stopped = False

    def stop(self) -> None:
        pass

    def elapsed(self) -> float:
        return self.clock


class FakeGripper:
    """Grasps a cartridge when the TCP closes on its axis; `fail_closes` first closes miss on purpose."""

    max_width = 0.085

    def __init__(self, world: World, robot: FakeRobot, fail_closes: int = 0) -> None:
        self.world, self.robot = world, robot
        self.width = self.max_width
        self.fail_closes = fail_closes
        self.actions: list[str] = []
        self.closes_at_face: list[float] = []
        """The TCP's distance from the face at each close near it (on the rear of a cartridge let go of in a hole)."""

    def _tcp(self) -> Matrix4:
        return self.robot.tool_pose() @ GEOMETRY.T_tool_tcp

    def held(self) -> Cartridge | None:
        return next((c for c in self.world.cartridges if c.state == "held"), None)

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        self.actions.append("open")
        self.robot.clock += 0.4
        c = self.held()
        if c is not None:
            tcp = self._tcp()
            if tcp[0, 3] > FACE_X - 0.1 and self.world.falls_out:
                c.state = "fallen"
            elif tcp[0, 3] > FACE_X - 0.1:
                c.state = "inserted"
                T = tcp @ c.T_tcp_cartridge
                direction = T[:3, 1] if T[0, 1] > 0 else -T[:3, 1]
                tip = T[:3, 3] + direction * c.length / 2
                hole = min(self.world.holes, key=lambda h: float(np.linalg.norm(h.point[1:] - tip[1:])))
                c.tip_error = float(np.linalg.norm(hole.point[1:] - tip[1:]))
            else:
                c.state = "platform"
        self.width = self.max_width if width is None else width
        return self.width

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        self.actions.append("close")
        self.robot.clock += 0.4
        if self.fail_closes > 0:
            self.fail_closes -= 1
            self.width = 0.0
            return self.width
        tcp = self._tcp()
        if tcp[0, 3] > FACE_X - 0.2:
            self.closes_at_face.append(float(FACE_X - tcp[0, 3]))
        if tcp[0, 3] > FACE_X - 0.2 and any(c.state == "inserted" for c in self.world.cartridges):
            if self.world.rear_found_within is not None and FACE_X - tcp[0, 3] > self.world.rear_found_within:
                self.width = 0.0
                return self.width
            self.width = min(c.diameter for c in self.world.cartridges if c.state == "inserted")
            return self.width  # on the rear end of the one let go of in the hole (taking it, not moving it)
        for c in self.world.cartridges:
            if c.state != "platform":
                continue
            rel = tcp[:3, 3] - c.center
            along = float(np.dot(rel, c.axis))
            across = rel - along * c.axis
            if abs(along) < c.length / 2 - 0.01 and np.linalg.norm(across[:2]) < 0.006 and abs(across[2]) < 0.006:
                c.state = "held"
                # Held where the TCP closed on it, axis along the TCP y, then the world's grip offset.
                c.T_tcp_cartridge = make_transform(translation=(0.0, -along * np.sign(tcp[:3, 1] @ c.axis), 0.0))
                c.T_tcp_cartridge = self.world.grip_offset @ c.T_tcp_cartridge
                self.width = c.diameter
                return self.width
        self.width = 0.0
        return self.width

    def state(self) -> GripperState:
        c = self.held()
        if c is not None and self.world.drops_in_transfer and self._tcp()[0, 3] > FACE_X - 0.3:
            c.state, self.width = "fallen", 0.0
        if c is not None and self.world.turns_in_transfer_deg and self._tcp()[0, 3] > FACE_X - 0.3:
            turn = make_transform(rot_x(np.deg2rad(self.world.turns_in_transfer_deg)))
            c.T_tcp_cartridge = turn @ c.T_tcp_cartridge
            self.world.turns_in_transfer_deg = 0.0
        return GripperState(width=self.width, object_detected=self.held() is not None)


def raycast_cylinders(
    intrinsics: Intrinsics, cylinders: list[tuple[np.ndarray, np.ndarray, float, float]], plane_z_cam=None
) -> np.ndarray:
    """Depth image of finite cylinders (centre, unit axis, radius, half-length, in the camera frame) and an
    optional plane given as (point, normal) in the camera frame. 0 where nothing is hit."""
    us, vs = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays = np.stack([(us - intrinsics.cx) / intrinsics.fx, (vs - intrinsics.cy) / intrinsics.fy, np.ones_like(us)], -1)
    rays = rays.reshape(-1, 3).astype(float)
    best = np.full(len(rays), np.inf)
    for c, a, r, h in cylinders:
        m = rays - np.outer(rays @ a, a)
        w = -c
        n = w - np.dot(w, a) * a
        A = np.sum(m * m, axis=1)
        B = 2 * (m @ n)
        C = np.dot(n, n) - r * r
        disc = B * B - 4 * A * C
        ok = (disc >= 0) & (A > 1e-12)
        t = np.where(ok, (-B - np.sqrt(np.where(ok, disc, 0))) / (2 * np.where(ok, A, 1)), np.inf)
        axial = (rays * np.where(ok, t, 0.0)[:, None] - c) @ a
        t = np.where(ok & (t > 0) & (np.abs(axial) <= h), t, np.inf)
        best = np.minimum(best, t)
    if plane_z_cam is not None:
        p0, normal = plane_z_cam
        denom = rays @ normal
        t = np.where(np.abs(denom) > 1e-9, (p0 @ normal) / np.where(np.abs(denom) > 1e-9, denom, 1), np.inf)
        best = np.minimum(best, np.where(t > 0, t, np.inf))
    depth = np.where(np.isfinite(best), best, 0.0)  # rays have z = 1, so t is the depth
    return depth.reshape(intrinsics.height, intrinsics.width).astype(np.float32)


class FakeCamera:
    """Renders depth (and a flat grey image) of the platform, the cartridges on it and the one in the hand."""

    def __init__(self, world: World, robot: FakeRobot) -> None:
        self.world, self.robot = world, robot
        self.captures = 0

    @property
    def intrinsics(self) -> Intrinsics:
        return INTRINSICS

    def T_base_camera(self) -> Matrix4:
        return self.robot.tool_pose() @ T_TOOL_CAMERA

    def capture(self) -> RGBDFrame:
        self.captures += 1
        T_cam_base = invert(self.T_base_camera())
        T_base_tcp = self.robot.tool_pose() @ GEOMETRY.T_tool_tcp
        cylinders = []
        for c in self.world.cartridges:
            if c.state == "platform":
                T_base_c = make_transform(np.column_stack([c.axis, np.cross([0, 0, 1], c.axis), [0, 0, 1]]), c.center)
                T = T_cam_base @ T_base_c
                cylinders.append((T[:3, 3], T[:3, 0], c.diameter / 2, c.length / 2))
            elif c.state == "held":
                T = T_cam_base @ T_base_tcp @ c.T_tcp_cartridge
                cylinders.append((T[:3, 3], T[:3, 1], c.diameter / 2, c.length / 2))
        plane = (T_cam_base[:3, :3] @ np.zeros(3) + T_cam_base[:3, 3], T_cam_base[:3, :3] @ np.array([0.0, 0, 1]))
        depth = raycast_cylinders(INTRINSICS, cylinders, plane)
        depth[depth > 1.5] = 0.0
        rgb = np.full((INTRINSICS.height, INTRINSICS.width, 3), 128, np.uint8)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=INTRINSICS, T_base_tool=self.robot.tool_pose())


class FakeGraspDetector:
    """Projects the top of each cartridge lying on the platform into the image: one grasp per cartridge, plus a
    second, weaker one further along the first cartridge (which the controller must suppress)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.calls = 0

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        self.calls += 1
        T_cam_base = invert(frame.T_base_tool @ T_TOOL_CAMERA)
        out = []
        on_platform = [c for c in self.world.cartridges if c.state == "platform"]
        for i, c in enumerate(on_platform):
            opening = np.cross([0.0, 0.0, 1.0], c.axis)
            for k, shift in enumerate((0.0, 0.03) if i == 0 else (0.0,)):
                top = c.center + shift * c.axis + np.array([0, 0, c.diameter / 2])
                pts = np.stack([top, top - opening * c.diameter / 2, top + opening * c.diameter / 2])
                cam = (T_cam_base[:3, :3] @ pts.T).T + T_cam_base[:3, 3]
                uv = frame.intrinsics.project(cam)
                d = uv[2] - uv[1]
                angle = float(np.arctan2(d[1], d[0]))
                angle = (angle + np.pi / 2) % np.pi - np.pi / 2
                quality = 0.9 - 0.1 * i - 0.3 * k
                out.append(ImageGrasp(uv[0][0], uv[0][1], angle, float(np.linalg.norm(d)), quality))
        return sorted(out, key=lambda g: -g.quality)


class FakeHoleDetector:
    """Projects each hole (not yet filled) into the image as a box."""

    def __init__(self, world: World) -> None:
        self.world = world

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]:
        T_cam_base = invert(frame.T_base_tool @ T_TOOL_CAMERA)
        out = []
        for h in self.world.holes:
            cam = T_cam_base[:3, :3] @ h.point + T_cam_base[:3, 3]
            if cam[2] <= 0:
                continue
            u, v = frame.intrinsics.project(cam)
            half = h.diameter / 2 * frame.intrinsics.fx / cam[2]
            out.append(HoleDetection((u - half, v - half, u + half, v + half), 0.9))
        return out


def face_localiser(detection: HoleDetection, frame: RGBDFrame) -> HoleEstimate:
    """The ray through the box centre meets the face plane x = FACE_X (what a depth-based localiser finds)."""
    T_base_cam = frame.T_base_tool @ T_TOOL_CAMERA
    ray_cam = frame.intrinsics.ray(detection.center)
    ray_base = T_base_cam[:3, :3] @ ray_cam
    if ray_base[0] <= 1e-6:
        raise LocalizationError("ray does not reach the face")
    t = (FACE_X - T_base_cam[0, 3]) / ray_base[0]
    point_cam = ray_cam * t
    axis_cam = T_base_cam[:3, :3].T @ np.array([1.0, 0.0, 0.0])
    diameter = detection.size[0] * point_cam[2] / frame.intrinsics.fx
    return HoleEstimate(point=point_cam, axis=axis_cam, detection=detection, diameter=float(diameter))


def make_world(n: int = 2, grip_tilt_deg: float = 0.0) -> World:
    cartridges = [Cartridge(center=np.array([-0.06 + 0.08 * i, -0.30, 0.016]), yaw=np.pi / 2) for i in range(n)]
    holes = [Hole(point=np.array([FACE_X, -0.05 + 0.1 * i, 0.20])) for i in range(n)]
    offset = make_transform(rot_x(np.deg2rad(grip_tilt_deg)), (0.0, 0.0, 0.002))
    return World(cartridges=cartridges, holes=holes, grip_offset=offset)


def outside_box(cell: CellSpec, box: Box) -> CellSpec:
    return cell.model_copy(update={"workspace": box})
