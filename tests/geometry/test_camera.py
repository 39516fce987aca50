"""Camera maths: conventions pinned on analytic cases, and back-projection/projection round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tab_geometry.camera import (
    ShapeError,
    backproject_depth,
    project_points,
    registered_color_pixels,
    transform_points,
)

K = np.array([[577.87, 0.0, 319.5], [0.0, 577.87, 239.5], [0.0, 0.0, 1.0]])


def test_point_on_optical_axis_lands_on_principal_point() -> None:
    uv, z = project_points(np.array([[0.0, 0.0, 2.5]]), K)
    assert uv.tolist() == [[319.5, 239.5]]
    assert z.tolist() == [2.5]


def test_backprojection_is_depth_times_inverse_intrinsics() -> None:
    depth = np.zeros((480, 640), np.float32)
    depth[100, 400] = 2.0
    (p,) = backproject_depth(depth, K)
    np.testing.assert_allclose(p, 2.0 * np.linalg.inv(K) @ [400, 100, 1], rtol=1e-6)


def test_points_behind_the_camera_project_to_nan() -> None:
    uv, _ = project_points(np.array([[0.1, 0.1, -1.0]]), K)
    assert np.isnan(uv).all()


def test_bad_shapes_raise_shape_error() -> None:
    with pytest.raises(ShapeError, match=r"expected shape \('N', 3\)"):
        project_points(np.zeros((4, 2)), K)


def test_scannet_registration_matches_the_reference_mapping() -> None:
    """ScanNet colour = 2.025 x depth + (0.76, -1.24) px (docs/reference-code.md#geometry-chain)."""
    K_c = np.array([[1170.188, 0, 647.75], [0, 1170.188, 483.75], [0, 0, 1]])
    uv = registered_color_pixels(K, K_c, 640, 480)
    np.testing.assert_allclose(uv[0, 0], [0.0 * 2.025 + 0.76, -1.24], atol=0.02)
    np.testing.assert_allclose(uv[479, 639] - uv[0, 0], [639 * 2.025, 479 * 2.025], atol=0.05)


@settings(max_examples=60, deadline=None)
@given(
    u=st.integers(0, 639),
    v=st.integers(0, 479),
    d=st.floats(0.2, 9.0),
    yaw=st.floats(-np.pi, np.pi),
    t=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-2, 2)),
)
def test_backproject_transform_project_round_trip(u: int, v: int, d: float, yaw: float, t: tuple[float, ...]) -> None:
    """Pixel -> camera -> world -> camera -> pixel is the identity, for any rigid pose."""
    depth = np.zeros((480, 640), np.float32)
    depth[v, u] = d
    cam = backproject_depth(depth, K).astype(np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = t
    back = transform_points(np.linalg.inv(pose), transform_points(pose, cam))
    uv, z = project_points(back, K)
    np.testing.assert_allclose(uv[0], [u, v], atol=1e-4)  # float32 points
    assert z[0] == pytest.approx(np.float32(d), rel=1e-6)
