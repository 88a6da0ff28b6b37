"""Detection images: the hole boxes and grasp rectangles a run found, drawn on the frames they were found in."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from graspfill.interfaces import RGBDFrame


class DetectionImages:
    """A `Hooks.on_detections` that writes each frame's detections to `folder` as holes_NN.png / grasps_NN.png."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.written: list[Path] = []

    def __call__(self, kind: str, frame: RGBDFrame, detections: list[Any]) -> None:
        n = sum(1 for p in self.written if p.name.startswith(f"{kind}_"))
        path = self.folder / f"{kind}_{n:02d}.png"
        draw_detections(kind, frame, detections, path)
        self.written.append(path)


def grasp_corners(det: Any) -> np.ndarray:
    """The four corners (4, 2) of an image grasp's rectangle in pixels: `width` across the opening, the jaw's
    `length` (at least 0.4 of the width) along it."""
    c, s = math.cos(det.angle), math.sin(det.angle)
    half_w = det.width / 2.0
    half_h = max(det.length, det.width * 0.4) / 2.0
    corners = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
    R = np.array([[c, -s], [s, c]])
    return np.asarray(corners @ R.T + [det.x, det.y], dtype=float)


def draw_detections(kind: str, frame: RGBDFrame, detections: list[Any], path: Path) -> None:
    """Draw hole boxes (`kind` "holes") or grasp rectangles (the best in red) on the frame; write a PNG."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), drawn(kind, frame, detections))


def drawn(kind: str, frame: RGBDFrame, detections: list[Any]) -> np.ndarray:
    """The frame as a BGR image with its hole boxes (`kind` "holes") or grasp rectangles (the best in red)."""
    import cv2

    image = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
    for rank, det in enumerate(detections):
        if kind == "holes":
            x1, y1, x2, y2 = (round(v) for v in det.box)
            cv2.rectangle(image, (x1, y1), (x2, y2), (0, 255, 0), 2)
            cv2.putText(
                image,
                f"{det.confidence:.2f}",
                (x1, max(0, y1 - 4)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (0, 255, 0),
                1,
                cv2.LINE_AA,
            )
        else:
            pts = grasp_corners(det).astype(np.int32)
            colour = (0, 0, 255) if rank == 0 else (255, 160, 0)
            cv2.polylines(image, [pts], True, colour, 2 if rank == 0 else 1, cv2.LINE_AA)
            if rank < 5:
                cv2.putText(
                    image,
                    f"{det.quality:.2f}",
                    (int(det.x) + 4, int(det.y) - 4),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.4,
                    colour,
                    1,
                    cv2.LINE_AA,
                )
    return image
