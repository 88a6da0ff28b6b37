"""Procedural textures for the cell (rock face, platform mat) and the ChArUco board image.

Textures are generated from the run's random generator, so the same seed gives the same pixels; they are
periodic (built in the Fourier domain) because MuJoCo tiles them across the face.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CharucoSpec


def periodic_noise(rng: np.random.Generator, size: int, beta: float = 2.0, low_cut: float = 1.5) -> NDArray[np.float64]:
    """A tileable (size, size) noise field in [0, 1] with a 1/f^beta power spectrum (rock-like for beta ~ 2)."""
    white = rng.standard_normal((size, size))
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.rfftfreq(size)[None, :] * size
    f = np.sqrt(fx**2 + fy**2)
    amplitude = np.where(f < low_cut, 0.0, 1.0 / np.maximum(f, 1.0) ** (beta / 2.0))
    field = np.fft.irfft2(np.fft.rfft2(white) * amplitude, s=(size, size))
    field -= field.min()
    return field / max(field.max(), 1e-12)


def rock_texture(rng: np.random.Generator, size: int = 512, contrast: float = 0.6) -> NDArray[np.uint8]:
    """A grey (size, size, 3) rock texture; the material's colour multiplies it (so one texture serves every
    face colour). Mean brightness ~0.8 so a '#rrggbb' face looks close to its nominal colour."""
    base = periodic_noise(rng, size, beta=2.2)
    grain = periodic_noise(rng, size, beta=0.6, low_cut=0.0)
    # Sparse dark pits, like the voids of a blasted rock surface.
    pits = periodic_noise(rng, size, beta=1.2) > 0.82
    value = 1.0 - contrast * (0.65 * (1.0 - base) + 0.35 * grain) - 0.18 * pits
    grey = np.clip(value * 255.0, 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def mat_texture(rng: np.random.Generator, size: int = 256) -> NDArray[np.uint8]:
    """A faint grey rubber-mat texture for the charging platform (colour comes from the material)."""
    grain = periodic_noise(rng, size, beta=1.0, low_cut=0.0)
    grey = np.clip((0.85 + 0.15 * grain) * 255.0, 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def charuco_board(spec: CharucoSpec):  # -> cv2.aruco.CharucoBoard (cv2 imported lazily)
    """The OpenCV board object of a `CharucoSpec`."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard(spec.squares, spec.square_mm / 1000.0, spec.marker_mm / 1000.0, dictionary)


def charuco_image(spec: CharucoSpec, pixels_per_square: int = 80) -> NDArray[np.uint8]:
    """The board as an RGB image with no margin: (rows * pps, cols * pps, 3), top-left = board origin."""
    import cv2

    cols, rows = spec.squares
    board = charuco_board(spec)
    grey = board.generateImage((cols * pixels_per_square, rows * pixels_per_square), marginSize=0, borderBits=1)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)
