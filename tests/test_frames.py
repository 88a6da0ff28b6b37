import numpy as np
import pytest

from graspfill import frames as F


def random_transform(rng: np.random.Generator) -> np.ndarray:
    rotvec = rng.normal(size=3)
    return F.make_transform(F.rotation_from_rotvec(rotvec), rng.normal(size=3))


def test_compose_and_invert_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        T_a_b, T_b_c = random_transform(rng), random_transform(rng)
        T_a_c = F.compose(T_a_b, T_b_c)
        np.testing.assert_allclose(F.compose(F.invert(T_a_b), T_a_c), T_b_c, atol=1e-12)
        np.testing.assert_allclose(F.compose(T_a_c, F.invert(T_a_c)), np.eye(4), atol=1e-12)


def test_known_rotation_and_point() -> None:
    T = F.make_transform(F.rot_z(np.pi / 2), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(F.transform_points(T, [1.0, 0.0, 0.0]), [1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(F.transform_vectors(T, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "rotvec",
    [
        [0.0, 0.0, 0.0],
        [1e-9, -2e-9, 0.0],
        [0.0, 0.0, np.pi],
        [np.pi / np.sqrt(2), np.pi / np.sqrt(2), 0.0],
        [0.0, np.pi - 1e-7, 0.0],
        [0.3, -1.2, 2.0],
    ],
)
def test_ur_pose_round_trip_including_near_zero_and_pi(rotvec: list[float]) -> None:
    pose = np.array([0.1, -0.2, 0.3, *rotvec])
    T = F.pose_to_transform(pose)
    back = F.pose_to_transform(F.transform_to_pose(T))
    np.testing.assert_allclose(back, T, atol=1e-9)
    angle = np.linalg.norm(F.transform_to_pose(T)[3:])
    assert 0.0 <= angle <= np.pi + 1e-9


def test_ur_pose_known_value() -> None:
    # A UR tool pointing straight down: 180 degrees about base x.
    T = F.pose_to_transform([0.3, 0.0, 0.2, np.pi, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.3, 0.0, 0.2])


def test_pose_wrong_length_is_clear() -> None:
    with pytest.raises(ValueError, match="6 values"):
        F.pose_to_transform([0, 0, 0])


def test_check_transform_rejects_non_rigid() -> None:
    with pytest.raises(ValueError, match="orthonormal"):
        F.check_transform(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="NaN"):
        F.check_transform(np.full((4, 4), np.nan))


def test_intrinsics_project_deproject_round_trip() -> None:
    K = F.Intrinsics.from_fovy(np.deg2rad(45.0), 640, 480)
    assert K.cx == pytest.approx(319.5) and K.cy == pytest.approx(239.5)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, 50), rng.uniform(-0.1, 0.1, 50), rng.uniform(0.2, 1.0, 50)])
    uv = K.project(pts)
    np.testing.assert_allclose(K.deproject(uv, pts[:, 2]), pts, atol=1e-12)


def test_intrinsics_known_values() -> None:
    K = F.Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    np.testing.assert_allclose(K.project([0.1, -0.05, 0.5]), [420.0, 190.0])
    np.testing.assert_allclose(K.deproject([420.0, 190.0], 0.5), [0.1, -0.05, 0.5])
    np.testing.assert_allclose(K.ray([320.0, 240.0]), [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="behind"):
        K.project([0.0, 0.0, -1.0])


def test_scaled_intrinsics_keep_the_same_rays() -> None:
    K = F.Intrinsics.from_fovy(np.deg2rad(50.0), 640, 480)
    half = K.scaled(0.5)
    p = np.array([0.05, 0.02, 0.4])
    np.testing.assert_allclose((K.project(p) + 0.5) * 0.5 - 0.5, half.project(p), atol=1e-9)


def test_look_at_points_optical_axis_at_target() -> None:
    T = F.look_at([0.0, 0.0, 1.0], [0.2, 0.1, 0.0])
    F.check_transform(T)
    direction = np.array([0.2, 0.1, -1.0]) / np.linalg.norm([0.2, 0.1, -1.0])
    np.testing.assert_allclose(T[:3, 2], direction, atol=1e-12)
