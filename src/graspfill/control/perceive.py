"""From a frame to base-frame holes and grasps: detection, placement and the plausibility filters."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from graspfill.control.chain import (
    BaseGrasp,
    BaseHole,
    extent_along_axis,
    grasps_to_base,
    hole_to_base,
    refine_on_cylinder,
)
from graspfill.control.matching import suppress_duplicate_grasps
from graspfill.control.rig import Rig
from graspfill.control.types import GripperGeometry
from graspfill.errors import LocalizationError
from graspfill.frames import Matrix4, invert, transform_points
from graspfill.interfaces import RGBDFrame


def holes_from_frame(rig: Rig, frame: RGBDFrame) -> list[BaseHole]:
    """Detect, localise and place every hole of a face frame in the base frame (unplaceable ones are left out)."""

    def work() -> list[BaseHole]:
        detections = rig.hole_detector.detect_holes(frame)
        if rig.hooks.on_detections:
            rig.hooks.on_detections("holes", frame, list(detections))
        # The wrist camera sees the hand's own fingers at the bottom of the face view, and the lab's detector
        # takes them for holes (two of eight "holes" in lab cells; their depth is the face's).
        fingers = finger_pixels(frame, rig.T_tool_camera, rig.geometry, rig.gripper.state().width)
        detections = [d for d in detections if not covers_any(d.box, fingers)]
        holes = []
        for det in detections:
            try:
                estimate = rig.localiser(det, frame)
                hole = hole_to_base(estimate, frame.T_base_tool, rig.T_tool_camera)
                diameter = rig.config.hole_diameter_for(hole.diameter)
                holes.append(replace(hole, diameter=diameter, cut_off=cut_off(det.box, frame)))
            except LocalizationError:
                continue
        return holes

    return rig.timed(work)


def grasps_from_frame(rig: Rig, frame: RGBDFrame) -> list[BaseGrasp]:
    """Detect grasps, place them in the base frame and keep one per cartridge."""
    config = rig.config

    def work() -> list[BaseGrasp]:
        detections = rig.grasp_detector.detect_grasps(frame)
        if rig.hooks.on_detections:
            rig.hooks.on_detections("grasps", frame, list(detections))
        placed, _ = grasps_to_base(list(detections), frame, rig.T_tool_camera, with_extent=False)
        # Nothing on the platform stands higher than the thickest cartridge: a grasp above that is on the
        # robot's own fingers, which the wrist camera sees at the edge of its view.
        thickest = max((s[0] for s in config.cartridge_sizes), default=0.05)
        highest = float(rig.cell.platform_center[2]) + 1.5 * thickest + 0.02
        # ...and a grasp whose surface is lower than half the thinnest cartridge is on the bare platform.
        thinnest = min((s[0] for s in config.cartridge_sizes), default=0.0)
        lowest = float(rig.cell.platform_center[2]) + 0.5 * thinnest
        placed = [b for b in placed if lowest <= float(b.position[2]) <= highest]
        # From here on a grasp's `opening` is the estimated cartridge diameter (from the height of its top
        # above the platform; the network's opening includes the labels' margin and is less precise), and
        # the cartridge's extent along its axis is measured, both ends in view (a pick is planned only then),
        # and checked against its kind's length.
        top = float(rig.cell.platform_center[2])
        placed = [replace(b, opening=config.diameter_for(b.opening, float(b.position[2]) - top)) for b in placed]
        placed = [refine_on_cylinder(b, frame, rig.T_tool_camera, b.opening, top) for b in placed]
        placed = [
            replace(
                b,
                extent=extent_along_axis(b, frame, rig.T_tool_camera, length=length_seen(rig, b), one_end_enough=False),
            )
            for b in placed
        ]
        # Both ends seen closer together than any kind is long: the grasp's axis runs across a cartridge (its
        # extent measured is about a diameter; seen: a 20 mm "cartridge" at a field cartridge's end, picked
        # three times on nothing) or over something else.
        placed = [b for b in placed if not shorter_than_any_kind(b.extent, config.cartridge_sizes)]
        return suppress_duplicate_grasps(placed, axis_reach=max(s[1] for s in kinds(rig)) / 2 + 0.02)

    return rig.timed(work)


def one_end_extent(rig: Rig, grasp: BaseGrasp, frame: RGBDFrame | None) -> tuple[float, float] | None:
    """The grasp's extent along the cartridge in a platform frame, one end seen being enough."""
    if frame is None:
        return None
    return extent_along_axis(grasp, frame, rig.T_tool_camera, length=length_seen(rig, grasp))


def length_seen(rig: Rig, grasp: BaseGrasp) -> float | None:
    """The length of the cartridge kind this grasp's diameter belongs to, when the cell's kinds are known."""
    return dict(rig.config.cartridge_sizes).get(grasp.opening)  # openings are snapped to a kind's diameter


def kinds(rig: Rig) -> tuple[tuple[float, float], ...]:
    """(diameter, length) of the cell's cartridge kinds, or one of unknown diameter and the default length."""
    return rig.config.cartridge_sizes or ((0.0, rig.config.default_length),)


def finger_pixels(
    frame: RGBDFrame, T_tool_camera: Matrix4, geometry: GripperGeometry, width: float
) -> NDArray[np.float64]:
    """Where the wrist camera sees the hand's own fingers opened to `width`: pixels (N, 2) of points along each
    finger from 4 cm above the TCP to its tip (those in front of the camera)."""
    T_camera_tcp = invert(np.asarray(T_tool_camera, dtype=float)) @ np.asarray(geometry.T_tool_tcp, dtype=float)
    side = width / 2.0 + geometry.finger_thickness / 2.0
    along = np.linspace(-0.04, geometry.fingertip_below_tcp, 9)
    cam = transform_points(T_camera_tcp, np.array([[x, 0.0, z] for x in (-side, side) for z in along]))
    cam = cam[cam[:, 2] > 1e-3]
    return frame.intrinsics.project(cam).reshape(-1, 2)


def covers_any(box: tuple[float, float, float, float], pixels: NDArray[np.float64], margin_px: float = 10.0) -> bool:
    """Whether an image box (x1, y1, x2, y2), `margin_px` larger all round, holds any of `pixels` (N, 2)."""
    x1, y1, x2, y2 = box
    inside = (pixels[:, 0] >= x1 - margin_px) & (pixels[:, 0] <= x2 + margin_px)
    inside &= (pixels[:, 1] >= y1 - margin_px) & (pixels[:, 1] <= y2 + margin_px)
    return bool(inside.any())


EDGE_PX = 3.0
"""A detection box within this of the frame's edge is taken for cut off by it."""


def cut_off(box: tuple[float, float, float, float], frame: RGBDFrame) -> bool:
    """Whether an image box (x1, y1, x2, y2) runs to the frame's edge (what it boxes may go on beyond it)."""
    x1, y1, x2, y2 = box
    h, w = frame.depth.shape
    return bool(x1 <= EDGE_PX or y1 <= EDGE_PX or x2 >= w - 1 - EDGE_PX or y2 >= h - 1 - EDGE_PX)


def in_view(frame: RGBDFrame, T_tool_camera: Matrix4, point: NDArray[np.float64], margin_px: float = 20.0) -> bool:
    """Whether a base-frame point projects into the frame, `margin_px` inside its edges, in front of the camera."""
    cam = transform_points(invert(np.asarray(frame.T_base_tool) @ np.asarray(T_tool_camera)), np.asarray(point)[None])
    if cam[0, 2] <= 0:
        return False
    u, v = frame.intrinsics.project(cam)[0]
    h, w = frame.depth.shape
    return bool(margin_px <= u <= w - 1 - margin_px and margin_px <= v <= h - 1 - margin_px)


def shorter_than_any_kind(
    extent: tuple[float, float] | None, sizes: Sequence[tuple[float, float]], fraction: float = 0.5
) -> bool:
    """Whether an object measured from end to end (`extent`: back and forward of the grasp, metres) is shorter
    than `fraction` of the shortest cartridge kind's length (`sizes`: (diameter, length)); False when either is
    unknown."""
    if extent is None or not sizes:
        return False
    return sum(extent) < fraction * min(length for _, length in sizes)
