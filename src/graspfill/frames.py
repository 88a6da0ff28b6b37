"""SE(3) transforms, UR axis-angle poses and the pinhole camera model.

Conventions (see docs/architecture.md):
- `T_a_b` is a 4x4 homogeneous matrix that takes points expressed in frame b to frame a, so
  `T_a_c = T_a_b @ T_b_c`.
- Camera frames follow OpenCV: x right, y down, z forward along the optical axis. Pixel (u, v) has u along
  image columns and v along rows; (0, 0) is the centre of the top-left pixel.
- SI units throughout: metres and radians.

This module imports nothing else of the project.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Matrix4 = NDArray[np.float64]
_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def make_transform(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> Matrix4:
    """A 4x4 transform from a 3x3 rotation matrix and a translation (either may be omitted)."""
    T = np.eye(4)
    if rotation is not None:
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f"rotation must be 3x3, got shape {R.shape}")
        T[:3, :3] = R
    if translation is not None:
        t = np.asarray(translation, dtype=float).reshape(-1)
        if t.shape != (3,):
            raise ValueError(f"translation must have 3 elements, got {t.shape[0]}")
        T[:3, 3] = t
    return T


def check_transform(T: ArrayLike, name: str = "transform", tol: float = 1e-6) -> Matrix4:
    """Return T as a float 4x4 array after checking it is a rigid transform."""
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4):
        raise ValueError(f"{name} must be 4x4, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} contains NaN or infinite values")
    R = M[:3, :3]
    # `np.allclose` written out (|a - b| <= atol + rtol |b|, b finite): the IK's every call comes through here.
    if not (np.abs(R @ R.T - _EYE3) <= tol * 100 + 1e-5 * _EYE3).all() or abs(np.linalg.det(R) - 1.0) > tol * 100:
        raise ValueError(f"{name} has a rotation part that is not orthonormal with det +1")
    if not (np.abs(M[3] - _LAST_ROW) <= 1e-8 + 1e-5 * _LAST_ROW).all():
        raise ValueError(f"{name} has a last row other than [0, 0, 0, 1]")
    return M


def invert(T: ArrayLike) -> Matrix4:
    """Inverse of a rigid transform, computed exactly from R^T (no general matrix inverse)."""
    M = np.asarray(T, dtype=float)
    R = M[:3, :3]
    t = M[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def compose(*transforms: ArrayLike) -> Matrix4:
    """Chain transforms left to right: compose(T_a_b, T_b_c, T_c_d) == T_a_d."""
    out = np.eye(4)
    for T in transforms:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply T to one point (3,) or many (N, 3)."""
    M = np.asarray(T, dtype=float)
    P = np.asarray(points, dtype=float)
    flat = P.reshape(-1, 3)
    out = flat @ M[:3, :3].T + M[:3, 3]
    return out.reshape(P.shape)


def transform_vectors(T: ArrayLike, vectors: ArrayLike) -> NDArray[np.float64]:
    """Rotate directions by T (no translation)."""
    M = np.asarray(T, dtype=float)
    V = np.asarray(vectors, dtype=float)
    return (V.reshape(-1, 3) @ M[:3, :3].T).reshape(V.shape)


def rotation_from_rotvec(rotvec: ArrayLike) -> NDArray[np.float64]:
    """3x3 rotation from an axis-angle vector (axis times angle in radians)."""
    return Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()


def rotvec_from_rotation(R: ArrayLike) -> NDArray[np.float64]:
    """Axis-angle vector of a rotation matrix; stable near 0 and near pi (angle in [0, pi])."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def rotation_about(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation of `angle` radians about `axis` (any length > 0)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0:
        raise ValueError("rotation axis has zero length")
    return rotation_from_rotvec(a / n * angle)


def rot_x(angle: float) -> NDArray[np.float64]:
    return rotation_about([1, 0, 0], angle)


def rot_y(angle: float) -> NDArray[np.float64]:
    return rotation_about([0, 1, 0], angle)


def rot_z(angle: float) -> NDArray[np.float64]:
    return rotation_about([0, 0, 1], angle)


def pose_to_transform(pose: Sequence[float] | ArrayLike) -> Matrix4:
    """A UR pose [x, y, z, rx, ry, rz] (metres, axis-angle radians) to a 4x4 transform."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (6,):
        raise ValueError(f"a UR pose has 6 values [x, y, z, rx, ry, rz], got {p.shape[0]}")
    return make_transform(rotation_from_rotvec(p[3:]), p[:3])


def transform_to_pose(T: ArrayLike) -> NDArray[np.float64]:
    """A 4x4 transform to a UR pose [x, y, z, rx, ry, rz]."""
    M = np.asarray(T, dtype=float)
    return np.concatenate([M[:3, 3], rotvec_from_rotation(M[:3, :3])])


def rotation_angle_between(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle in radians of the rotation that takes R_a to R_b."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    return float(np.linalg.norm(rotvec_from_rotation(R)))


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Matrix4:
    """T_world_cam of an OpenCV-convention camera at `eye` whose optical axis (+z) points at `target`.

    Image "up" (-y) is as close to `up` as the viewing direction allows.
    """
    eye_ = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye_
    z /= np.linalg.norm(z)
    up_ = np.asarray(up, dtype=float)
    if abs(np.dot(z, up_) / np.linalg.norm(up_)) > 0.999:
        up_ = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up_)  # camera x is right; y = z cross x points down
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye_)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics in pixels, for an image of `width` x `height` pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not np.all(np.isfinite([self.fx, self.fy, self.cx, self.cy])):
            raise ValueError(f"intrinsics must be finite, got fx={self.fx}, fy={self.fy}, cx={self.cx}, cy={self.cy}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @classmethod
    def from_fovy(cls, fovy_rad: float, width: int, height: int) -> Intrinsics:
        """Square pixels from a vertical field of view; principal point at the image centre ((w-1)/2)."""
        f = (height / 2.0) / np.tan(fovy_rad / 2.0)
        return cls(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0, width=width, height=height)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> Intrinsics:
        """Intrinsics of the same camera with the image resized by `factor`."""
        return Intrinsics(
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            width=round(self.width * factor),
            height=round(self.height * factor),
        )

    def project(self, points_cam: ArrayLike) -> NDArray[np.float64]:
        """Camera-frame points (3,) or (N, 3) to pixels (2,) or (N, 2). Points must have z > 0."""
        P = np.asarray(points_cam, dtype=float)
        flat = P.reshape(-1, 3)
        z = flat[:, 2]
        if np.any(z <= 0):
            raise ValueError("cannot project a point at or behind the camera (z <= 0)")
        uv = np.column_stack([self.fx * flat[:, 0] / z + self.cx, self.fy * flat[:, 1] / z + self.cy])
        return uv.reshape((*P.shape[:-1], 2))

    def deproject(self, pixels: ArrayLike, depth: ArrayLike) -> NDArray[np.float64]:
        """Pixels (2,) or (N, 2) with depth along the optical axis (metres) to camera-frame points."""
        uv = np.asarray(pixels, dtype=float)
        flat = uv.reshape(-1, 2)
        d = np.broadcast_to(np.asarray(depth, dtype=float).reshape(-1), (flat.shape[0],))
        x = (flat[:, 0] - self.cx) / self.fx * d
        y = (flat[:, 1] - self.cy) / self.fy * d
        out = np.column_stack([x, y, d])
        return out.reshape((*uv.shape[:-1], 3))

    def ray(self, pixel: ArrayLike) -> NDArray[np.float64]:
        """Unit direction, in the camera frame, of the ray through a pixel."""
        d = self.deproject(pixel, 1.0).reshape(3)
        return d / np.linalg.norm(d)

    def to_dict(self) -> dict[str, float | int]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}
