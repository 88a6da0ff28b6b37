"""Small deterministic detectors for the service tests: their output depends on the frame's content, so a
round trip that garbles the bytes gives different answers."""

from __future__ import annotations

import numpy as np

from graspfill.errors import LocalizationError
from graspfill.interfaces import HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame


class BrightestGraspDetector:
    """Grasps at the three brightest pixels; angle from the depth gradient, width from the red channel."""

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        gray = frame.rgb.astype(np.float64).sum(axis=2)
        gy, gx = np.gradient(frame.depth.astype(np.float64))
        order = np.argsort(gray.reshape(-1), kind="stable")[::-1][:3]
        grasps = []
        for rank, idx in enumerate(order):
            v, u = divmod(int(idx), frame.rgb.shape[1])
            angle = float(np.arctan(gy[v, u] / gx[v, u])) if gx[v, u] != 0 else np.pi / 2
            grasps.append(
                ImageGrasp(
                    x=float(u),
                    y=float(v),
                    angle=angle,
                    width=5.0 + frame.rgb[v, u, 0] / 10.0,
                    quality=float(gray[v, u] / 765.0) - 0.01 * rank,
                )
            )
        return grasps


class DarkBlobHoleDetector:
    """One hole box around the pixels darker than 40 (a drilled hole looks dark)."""

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]:
        rows, cols = np.nonzero(frame.rgb.max(axis=2) < 40)
        if rows.size == 0:
            return []
        return [
            HoleDetection(
                box=(float(cols.min()), float(rows.min()), float(cols.max()), float(rows.max())),
                confidence=min(1.0, rows.size / 50.0),
            )
        ]


def centre_depth_localizer(det: HoleDetection, frame: RGBDFrame) -> HoleEstimate:
    """Deproject the box centre at the depth there; no depth -> LocalizationError."""
    u, v = det.center
    z = float(frame.depth[round(v), round(u)])
    if z <= 0:
        raise LocalizationError(f"no valid depth at hole centre ({u:.0f}, {v:.0f})")
    return HoleEstimate(
        point=frame.intrinsics.deproject([u, v], z),
        axis=np.array([0.0, 0.0, 1.0]),
        detection=det,
        method="centre",
        diameter=0.04,
    )


def make_frame(seed: int = 0, width: int = 64, height: int = 48) -> RGBDFrame:
    from graspfill.frames import Intrinsics

    rng = np.random.default_rng(seed)
    rgb = rng.integers(60, 200, size=(height, width, 3), dtype=np.uint8)
    rgb[20:26, 30:38] = 10  # the "hole"
    depth = (0.3 + 0.001 * rng.standard_normal((height, width))).astype(np.float32)
    depth[0:4, 0:4] = 0.0  # some invalid pixels
    K = Intrinsics.from_fovy(np.deg2rad(42.5), width, height)
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.4]
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=K, T_base_tool=T, timestamp=12.5)
