"""Matching grasps to holes, and what is round a pick: duplicate grasps, fits, other cartridges, finger room."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from graspfill.control.chain import BaseGrasp, BaseHole, window_points
from graspfill.control.types import CycleParams, GripperGeometry, Match
from graspfill.frames import Matrix4, invert, make_transform, transform_points
from graspfill.interfaces import RGBDFrame


def suppress_duplicate_grasps(grasps: Sequence[BaseGrasp], axis_reach: float = 0.15) -> list[BaseGrasp]:
    """Non-maximum suppression on cartridges: keep grasps by descending quality and drop any grasp whose centre
    lies on an already kept cartridge, i.e. within the kept grasp's half-opening of its axis line and within
    `axis_reach` along it. Two grasps on one long cartridge are then never both used."""
    kept: list[BaseGrasp] = []
    for g in sorted(grasps, key=lambda g: -g.quality):
        duplicate = False
        for k in kept:
            offset = g.position - k.position
            along = abs(float(np.dot(offset[:2], k.axis_direction[:2])))
            across = abs(float(np.dot(offset[:2], k.opening_direction[:2])))
            if along <= axis_reach and across <= max(k.opening, g.opening) / 2.0:
                duplicate = True
                break
        if not duplicate:
            kept.append(g)
    return kept


def fits(cartridge_diameter: float, hole: BaseHole, params: CycleParams) -> bool:
    """A cartridge fits a hole with at least the minimum clearance (and at most the maximum, if one is set).
    A hole whose diameter the localiser could not estimate is accepted."""
    if hole.diameter is None:
        return True
    slack = hole.diameter - cartridge_diameter
    if slack < params.min_clearance:
        return False
    return params.max_clearance is None or slack <= params.max_clearance


def match_grasps_to_holes(
    grasps: Sequence[BaseGrasp],
    holes: Sequence[BaseHole],
    params: CycleParams = CycleParams(),
    geometry: GripperGeometry = GripperGeometry(),
    skip_holes: Sequence[int] = (),
) -> list[Match]:
    """One-to-one matching as the paper does: grasps in descending quality each take the nearest free hole that
    the cartridge (diameter estimated from the grasp opening) fits. Grasps wider than the gripper are left out."""
    free = [i for i in range(len(holes)) if i not in set(skip_holes)]
    order = sorted(range(len(grasps)), key=lambda i: -grasps[i].quality)
    matches = []
    for gi in order:
        g = grasps[gi]
        if g.opening + 1e-6 >= geometry.max_opening:
            continue
        feasible = [hi for hi in free if fits(g.opening, holes[hi], params)]
        if not feasible:
            continue
        hi = min(feasible, key=lambda i: float(np.linalg.norm(holes[i].point - g.position)))
        free.remove(hi)
        matches.append(Match(grasp=g, hole=holes[hi], grasp_index=gi, hole_index=hi))
    return matches


def with_other_holes(
    matches: Sequence[Match],
    holes: Sequence[BaseHole],
    params: CycleParams,
    skip_holes: Sequence[int] = (),
    per_grasp: int = 3,
) -> list[Match]:
    """Each match, followed by its grasp matched to the other free holes the cartridge fits, nearest first, up to
    `per_grasp` holes a grasp in all: the ways to try, in order, when the matched hole cannot be reached from this
    cartridge's pick."""
    skip = set(skip_holes)
    out: list[Match] = []
    for match in matches:
        g = match.grasp
        free = [i for i in range(len(holes)) if i not in skip and i != match.hole_index]
        others = sorted(
            (i for i in free if fits(g.opening, holes[i], params)),
            key=lambda i: float(np.linalg.norm(holes[i].point - g.position)),
        )
        out.append(match)
        out += [Match(g, holes[i], match.grasp_index, i) for i in others[: per_grasp - 1]]
    return out


def seen_cartridges(
    grasps: Sequence[BaseGrasp],
    target: BaseGrasp,
    length_for: Callable[[float], float],
    platform_z: float,
    limit: int = 8,
) -> list[tuple[float, float, Matrix4]]:
    """The other cartridges seen on the platform as cylinders (radius, half length, T_base_cylinder with z along
    the axis) for a robot's collision check, nearest the target first: from each grasp's diameter, its measured
    extent along the axis (else its kind's length about the grasp) and the platform height. A grasp on the
    target cartridge itself (its centre within a radius of the target's axis line) is left out."""
    out = []
    for g in grasps:
        offset = np.asarray(g.position, dtype=float) - np.asarray(target.position, dtype=float)
        along = float(np.dot(offset[:2], target.axis_direction[:2]))
        across = abs(float(np.dot(offset[:2], target.opening_direction[:2])))
        if g is target or (across < target.opening / 2.0 and abs(along) < length_for(target.opening) / 2.0):
            continue
        r = g.opening / 2.0
        if g.extent is not None:
            back, forward = g.extent
            centre = np.asarray(g.position, dtype=float) + g.axis_direction * (forward - back) / 2.0
            half = (back + forward) / 2.0
        else:
            centre, half = np.asarray(g.position, dtype=float).copy(), length_for(g.opening) / 2.0
        centre[2] = platform_z + r
        r, half = max(r, 0.002), max(half, 0.01)  # a sliver of a detection still marks something there
        z = g.axis_direction
        x = np.array([0.0, 0.0, 1.0])
        out.append((r, half, make_transform(np.column_stack([x, np.cross(z, x), z]), centre)))
    out.sort(key=lambda c: float(np.linalg.norm(c[2][:2, 3] - np.asarray(target.position)[:2])))
    return out[:limit]


def fingers_have_room(
    T_pick_tcp: Matrix4,
    opening: float,
    width: float,
    frame: RGBDFrame,
    T_tool_camera: Matrix4,
    geometry: GripperGeometry,
    min_seen: int = 20,
    max_hits: int = 3,
) -> bool:
    """Whether both open fingers can go down beside the cartridge at a planned pick: no point of the depth image
    (seen from above at P2) lies where a finger will be, i.e. in the box beside the cartridge that the finger
    sweeps (from `width / 2` to `width / 2 + finger_thickness` across the axis, the pad's length along it) higher
    than a third of the cartridge's height above the platform. A neighbouring cartridge there would be struck
    by the fingertip, not grasped.

    Points, not the landing spots' pixels: the wrist camera looks at a pick obliquely, and the ray to the
    platform beside a cartridge often meets the cartridge's own flank first, which is no obstacle. More than
    `max_hits` points in a finger's box (depth noise makes single ones) refuse it; fewer than `min_seen` valid
    points where its box projects (off the image, no depth) refuse it too: do not go down blind."""
    T_pick_tcp = np.asarray(T_pick_tcp, dtype=float)
    T_base_camera = np.asarray(frame.T_base_tool) @ np.asarray(T_tool_camera)
    T_camera_base = invert(T_base_camera)
    T_tcp_camera = invert(T_pick_tcp) @ T_base_camera
    axis_z = float(T_pick_tcp[2, 3])
    platform_z = axis_z - opening / 2.0  # a lying cylinder's axis is a radius above the platform
    low = platform_z + opening / 3.0
    high = axis_z + opening  # the fingers come down from above: anything up to this height is in their way
    for side in (-1.0, 1.0):
        x0, x1 = sorted((side * width / 2.0, side * (width / 2.0 + geometry.finger_thickness)))
        y0, y1 = -geometry.pad_half_length, geometry.pad_half_length
        corners_tcp = np.array([[x, y, 0.0, 1.0] for x in (x0, x1) for y in (y0, y1)])
        corners = (T_pick_tcp @ corners_tcp.T).T[:, :3]
        up = np.array([0.0, 0.0, 1.0])
        corners = np.vstack([corners + (low - axis_z) * up, corners + (high - axis_z) * up])
        cam = transform_points(T_camera_base, corners)
        if np.any(cam[:, 2] <= 0):
            return False
        uv = frame.intrinsics.project(cam)
        pts_cam = window_points(frame, (*uv.min(axis=0), *uv.max(axis=0)))
        if pts_cam is None or len(pts_cam) < min_seen:
            return False  # the finger's place is off the image or not seen: do not go down blind
        pts = transform_points(T_tcp_camera, pts_cam)
        height = transform_points(T_base_camera, pts_cam)[:, 2]
        inside = (
            (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
            & (height > low) & (height < high)
        )  # fmt: skip
        if int(inside.sum()) > max_hits:
            return False
    return True
