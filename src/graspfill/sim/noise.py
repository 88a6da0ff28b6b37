"""Depth-noise models of the simulated RGB-D camera.

`D435iNoise` follows the Intel RealSense D435i's active stereo: the depth error comes from a disparity error of
a fraction of a pixel, so it grows with the square of the distance (sigma_z = z^2 * subpixel / (f * baseline));
pixels are invalid (0) where the depth jumps (stereo edges and occlusion), on very dark surfaces (no texture for
the matcher) and outside the working range; valid depth is quantised to 1 mm (the depth unit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class D435iNoise:
    baseline: float = 0.050
    """Stereo baseline, metres."""
    focal_px: float = 430.0
    """Focal length of the depth imager in its own pixels (848x480 mode)."""
    subpixel: float = 0.08
    """RMS disparity error, pixels (Intel's figure for a well-textured target)."""
    min_range: float = 0.105
    max_range: float = 6.0
    edge_jump: float = 0.03
    """A pixel is invalid where its 3x3 neighbourhood spans more than this fraction of its depth."""
    dark_level: float = 18.0
    """Luminance (0-255) below which the matcher fails on most pixels."""
    dark_dropout: float = 0.85
    quantum: float = 0.001

    def sigma(self, z: NDArray[np.floating] | float) -> NDArray[np.floating] | float:
        """Standard deviation of the depth error at distance z (metres)."""
        return np.asarray(z) ** 2 * self.subpixel / (self.focal_px * self.baseline)

    def apply(
        self, depth: NDArray[np.floating], rgb: NDArray[np.uint8], rng: np.random.Generator
    ) -> NDArray[np.float32]:
        """A noisy copy of a perfect depth map (metres, 0 = no return) seen with the aligned colour image."""
        import cv2

        z = depth.astype(np.float32)
        valid = z > 0
        h, w = z.shape
        # Disparity noise: part white, part spatially correlated (the matcher's window smooths it).
        white = rng.standard_normal((h, w)).astype(np.float32)
        coarse = rng.standard_normal((max(2, h // 8), max(2, w // 8))).astype(np.float32)
        smooth = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        noise = 0.6 * white + 0.8 * smooth
        fb = self.focal_px * self.baseline
        disparity = np.where(valid, fb / np.maximum(z, 1e-6), 0.0) + self.subpixel * noise
        noisy = np.where(valid & (disparity > 0), fb / np.maximum(disparity, 1e-6), 0.0).astype(np.float32)
        # Invalid at depth discontinuities (and one pixel around them, as the stereo window straddles them).
        zmax = cv2.dilate(np.where(valid, z, 0).astype(np.float32), np.ones((3, 3), np.uint8))
        zmin = cv2.erode(np.where(valid, z, np.float32(1e6)).astype(np.float32), np.ones((3, 3), np.uint8))
        edge = (zmax - zmin) > self.edge_jump * np.maximum(z, 1e-3)
        edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        edge &= rng.random((h, w)) < 0.9
        # Dark surfaces (blast-hole interiors, black parts) return little.
        luminance = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
        dark = (luminance < self.dark_level) & (rng.random((h, w)) < self.dark_dropout)
        out_of_range = (noisy < self.min_range) | (noisy > self.max_range)
        noisy[~valid | edge | dark | out_of_range] = 0.0
        return (np.round(noisy / self.quantum) * self.quantum).astype(np.float32)


def make_noise(kind: str) -> D435iNoise | None:
    """The noise model named in `camera.depth_noise` (None for 'none')."""
    if kind == "none":
        return None
    if kind == "d435i":
        return D435iNoise()
    raise ValueError(f"unknown depth-noise model {kind!r}: use 'none' or 'd435i'")
