"""RGB-D rendering of the simulated cell and the simulated wrist camera (`SimCamera`, a `Camera`).

MuJoCo's pinhole has square pixels, f = (h/2) / tan(fovy/2) and the principal point at ((w-1)/2, (h-1)/2), which
is `Intrinsics.from_fovy`. `mujoco.Renderer`'s depth mode already returns the linear depth along the optical
axis (what an RGB-D camera reports, and what `Intrinsics.deproject` takes); pixels that hit nothing come back
at the far plane and are marked invalid (0) here. Camera poses are OpenCV (x right, y down, z forward); MuJoCo's
camera axes are OpenCV's times diag(1, -1, -1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill._runtime import preload_triton
from graspfill.errors import SimulationError
from graspfill.frames import Intrinsics, Matrix4, check_transform, make_transform
from graspfill.interfaces import RGBDFrame
from graspfill.sim.noise import D435iNoise, make_noise
from graspfill.sim.scene import VIEWPOINT_CAMERA, Cell, opencv_to_mujoco_camera

FLANGE_SITE = "tool_flange"


def intrinsics_for(fovy_deg: float, width: int, height: int) -> Intrinsics:
    return Intrinsics.from_fovy(math.radians(fovy_deg), width, height)


@dataclass
class Render:
    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32] | None
    """Perfect depth, metres along the optical axis, 0 where nothing was hit."""
    segmentation: NDArray[np.int32] | None
    """Geom id per pixel, -1 for none."""
    intrinsics: Intrinsics
    T_world_camera: Matrix4


def camera_pose(model: mujoco.MjModel, data: mujoco.MjData, camera: str) -> Matrix4:
    """OpenCV-convention T_world_camera of a named MuJoCo camera (from `data.cam_xpos/xmat`)."""
    cam = data.camera(camera)
    R_mj = np.asarray(cam.xmat, dtype=float).reshape(3, 3)
    return make_transform(R_mj @ np.diag([1.0, -1.0, -1.0]), cam.xpos)


class CellRenderer:
    """Offscreen renderer of one model at one image size. Close it (or use `with`) to free the GL context."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        vis = model.vis.global_
        if width > vis.offwidth or height > vis.offheight:
            raise SimulationError(
                f"render size {width}x{height} exceeds the model's offscreen buffer {vis.offwidth}x{vis.offheight}"
            )
        self.model = model
        self.width = width
        self.height = height
        preload_triton()  # before Mesa's LLVM: see graspfill._runtime.preload_triton
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height, width)
        self._viewpoint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, VIEWPOINT_CAMERA)

    def __enter__(self) -> CellRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _camera_id(self, camera: str) -> int:
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise SimulationError(f"no camera named {camera!r} in the cell (cameras: {', '.join(names)})")
        return cid

    def render(
        self,
        data: mujoco.MjData,
        *,
        T_world_camera: Matrix4 | None = None,
        camera: str | None = None,
        fovy_deg: float | None = None,
        depth: bool = True,
        segmentation: bool = False,
    ) -> Render:
        """Render from a pose (OpenCV T_world_camera, moving the cell's viewpoint camera) or a named camera."""
        if self._renderer is None:
            raise SimulationError("the renderer is closed")
        model = self.model
        if T_world_camera is not None:
            if self._viewpoint < 0:
                raise SimulationError(f"the model has no {VIEWPOINT_CAMERA!r} camera to render arbitrary poses")
            T = check_transform(T_world_camera, "T_world_camera")
            cid = self._viewpoint
            model.cam_pos[cid] = T[:3, 3]
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, np.ascontiguousarray(opencv_to_mujoco_camera(T[:3, :3])).reshape(9))
            model.cam_quat[cid] = q
            if fovy_deg is not None:
                model.cam_fovy[cid] = fovy_deg
        else:
            cid = self._camera_id(camera or VIEWPOINT_CAMERA)
            if fovy_deg is not None:
                model.cam_fovy[cid] = fovy_deg
        # Camera poses follow the current state (a wrist camera moves with the arm).
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        r = self._renderer
        r.update_scene(data, camera=cid)
        rgb = r.render().copy()
        z = None
        if depth:
            r.enable_depth_rendering()
            z = r.render().astype(np.float32)
            r.disable_depth_rendering()
            far = model.vis.map.zfar * model.stat.extent
            z[z >= 0.999 * far] = 0.0
        seg = None
        if segmentation:
            r.enable_segmentation_rendering()
            ids = r.render()
            r.disable_segmentation_rendering()
            seg = np.where(ids[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[:, :, 0], -1).astype(np.int32)
        intr = intrinsics_for(float(model.cam_fovy[cid]), self.width, self.height)
        return Render(rgb=rgb, depth=z, segmentation=seg, intrinsics=intr, T_world_camera=self._pose(data, cid))

    def _pose(self, data: mujoco.MjData, cid: int) -> Matrix4:
        R_mj = np.asarray(data.cam_xmat[cid], dtype=float).reshape(3, 3)
        return make_transform(R_mj @ np.diag([1.0, -1.0, -1.0]), data.cam_xpos[cid])


def flange_pose(model: mujoco.MjModel, data: mujoco.MjData) -> Matrix4 | None:
    """T_base_tool from the arm's flange site, None when the cell has no arm."""
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, FLANGE_SITE) < 0:
        return None
    site = data.site(FLANGE_SITE)
    return make_transform(np.asarray(site.xmat).reshape(3, 3), site.xpos)


class SimCamera:
    """The simulated eye-in-hand RGB-D camera: renders the named MuJoCo camera at the cell's current state.

    `capture()` returns RGB uint8, depth in metres aligned to it (the scenario's noise model, or none), the
    intrinsics and T_base_tool at capture (from `robot.tool_pose()` when a robot is given, else from the
    `tool_flange` site; identity in a cell without an arm). Noise is seeded from the cell's seed and a capture
    counter, so a replayed run gives the same frames.
    """

    def __init__(
        self,
        cell: Cell,
        camera_name: str = "wrist_camera",
        robot: object | None = None,
        *,
        width: int | None = None,
        height: int | None = None,
        noise: str | None = None,
    ) -> None:
        self.cell = cell
        self.camera_name = camera_name
        self.robot = robot
        cam = cell.scenario.camera
        self._renderer = CellRenderer(cell.model, width or cam.width, height or cam.height)
        self._renderer._camera_id(camera_name)  # fail now, not at the first capture
        self._noise: D435iNoise | None = make_noise(noise or cam.depth_noise)
        self._captures = 0

    @property
    def intrinsics(self) -> Intrinsics:
        cid = self._renderer._camera_id(self.camera_name)
        return intrinsics_for(float(self.cell.model.cam_fovy[cid]), self._renderer.width, self._renderer.height)

    def capture(self) -> RGBDFrame:
        model, data = self.cell.model, self.cell.data
        out = self._renderer.render(data, camera=self.camera_name)
        assert out.depth is not None
        depth = out.depth
        if self._noise is not None:
            rng = np.random.default_rng([self.cell.seed, 0xCA11, self._captures])
            depth = self._noise.apply(depth, out.rgb, rng)
        self._captures += 1
        if self.robot is not None and hasattr(self.robot, "tool_pose"):
            T_base_tool = np.asarray(self.robot.tool_pose(), dtype=float)
        else:
            T_base_tool = flange_pose(model, data)
            if T_base_tool is None:
                T_base_tool = np.eye(4)
        stamp = float(self.robot.elapsed()) if self.robot is not None and hasattr(self.robot, "elapsed") else data.time
        return RGBDFrame(rgb=out.rgb, depth=depth, intrinsics=out.intrinsics, T_base_tool=T_base_tool, timestamp=stamp)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> SimCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
