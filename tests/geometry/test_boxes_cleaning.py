"""Boxes of analytic clouds, the cleaning chain on clouds with known outliers and clusters, and the mask vote."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tab_geometry.boxes import aabb, gravity_obb
from tab_geometry.cleaning import (
    main_clusters,
    seeded_subsample,
    smooth_surface,
    statistical_inliers,
    surface_thickness,
)
from tab_geometry.consistency import ConsistencyParams, MaskView, consistent_points
from tab_geometry.service import GeometryService, clean_cloud
from tab_schemas.geometry import ReconstructOptions
from tests.geometry.scenes import BOX_Z, WALL_Z


def _cube_surface(center: np.ndarray, size: np.ndarray, n: int = 6000, yaw: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.5, 0.5, (n, 3))
    face = rng.integers(0, 6, n)
    p[np.arange(n), face % 3] = np.where(face < 3, -0.5, 0.5)
    p *= size
    c, s = np.cos(yaw), np.sin(yaw)
    return p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + center


def test_aabb_of_a_cube_is_the_cube() -> None:
    center, size = np.array([1.0, -2.0, 0.5]), np.array([0.4, 0.6, 1.0])
    box = aabb(_cube_surface(center, size))
    np.testing.assert_allclose(box.center, center, atol=1e-9)
    np.testing.assert_allclose(box.size, size, atol=1e-9)
    corners = box.corners()
    np.testing.assert_allclose(corners.min(axis=0), center - size / 2)
    np.testing.assert_allclose(corners[7], center + size / 2)


def test_gravity_obb_recovers_yaw_and_size_of_a_rotated_box() -> None:
    center, size = np.array([0.0, 0.0, 1.0]), np.array([1.2, 0.5, 0.8])
    box = gravity_obb(_cube_surface(center, size, yaw=0.3))
    assert box.yaw == pytest.approx(0.3, abs=1e-3)
    np.testing.assert_allclose(box.size, size, atol=1e-3)
    np.testing.assert_allclose(box.center, center, atol=1e-3)


def test_gravity_obb_of_an_axis_aligned_box_equals_its_aabb() -> None:
    pts = _cube_surface(np.array([2.0, 1.0, 0.3]), np.array([0.5, 0.3, 0.6]))
    obb, box = gravity_obb(pts), aabb(pts)
    assert abs(obb.yaw) < 1e-6 or abs(abs(obb.yaw) - np.pi / 2) < 1e-6
    np.testing.assert_allclose(np.sort(obb.size[:2]), np.sort(box.size[:2]), atol=1e-4)


def test_sor_removes_flying_pixels_so_the_box_is_not_destroyed() -> None:
    """The reference's lesson: without SOR a handful of flying pixels wreck the min/max box."""
    plane = np.random.default_rng(0).uniform([0, 0, 0], [1, 1, 0.01], (20000, 3))
    flying = np.array([[0.5, 0.5, 3.0], [4.0, 0.2, 0.0], [-2.0, 0.5, 1.0]])
    pts = np.vstack([plane, flying])
    kept = pts[statistical_inliers(pts, 35, 1.5)]
    assert aabb(kept).size[2] < 0.02
    assert len(kept) > 0.9 * len(plane)


@pytest.mark.parametrize("voxel", [None, 0.02])
def test_largest_cluster_keeps_the_bigger_of_two_separated_objects(voxel: float | None) -> None:
    rng = np.random.default_rng(0)
    big = rng.uniform([0, 0, 0], [0.5, 0.5, 0.5], (8000, 3))
    small = rng.uniform([1.0, 0, 0], [1.2, 0.2, 0.2], (2000, 3))
    pts = np.vstack([big, small])
    kept = main_clusters(pts, 0.075, 15, voxel)
    assert set(kept.tolist()) == set(range(8000))


def test_subsample_is_seeded_and_deterministic() -> None:
    a, b = seeded_subsample(10**6, 1000, 7), seeded_subsample(10**6, 1000, 7)
    assert np.array_equal(a, b) and len(np.unique(a)) == 1000
    assert not np.array_equal(a, seeded_subsample(10**6, 1000, 8))
    assert np.array_equal(seeded_subsample(50, 1000, 0), np.arange(50))


def test_main_clusters_keep_a_comparable_second_part_but_not_a_small_fragment() -> None:
    """A plant's foliage split from its pot stays with keep_fraction; a stray fragment of 1% does not."""
    rng = np.random.default_rng(0)
    pot = rng.uniform([0, 0, 0], [0.3, 0.3, 0.3], (8000, 3))
    foliage = rng.uniform([0, 0, 0.5], [0.4, 0.4, 0.8], (2000, 3))
    fragment = rng.uniform([1.0, 0, 0], [1.05, 0.05, 0.05], (80, 3))
    pts = np.vstack([pot, foliage, fragment])
    kept = main_clusters(pts, 0.075, 15, 0.02, keep_fraction=0.02)
    assert set(kept.tolist()) == set(range(10000))
    assert set(main_clusters(pts, 0.075, 15, 0.02).tolist()) == set(range(8000))


def test_vote_confirms_the_surface_every_view_sees_and_drops_free_space_and_background(analytic_root: Path) -> None:
    svc = GeometryService(analytic_root)
    scene, geom = svc.scene("analytic")
    views = [
        MaskView(
            svc.read_mask(f"scenes/analytic/masks/{i:05d}.png", geom.camera(i)),
            svc.depth_m(scene, svc.frame(scene, i)),
            geom.camera(i),
            geom.aligned_w2c(i),
        )
        for i in range(3)
    ]
    front = [0.0, 0.1, BOX_Z[0]]  # on the box's front face: in every mask, on every observed surface
    free = [0.0, 0.0, 1.0]  # in front of the face: inside every mask, but every view sees through it
    wall = [1.0, 0.0, WALL_Z]  # the wall beside the box: observed, outside the masks
    keep, confirmed = consistent_points(np.array([front, free, wall]), views, ConsistencyParams(confirm_views=3))
    assert keep.tolist() == [True, False, False]
    assert confirmed.tolist() == [True, False, False]
    for params in (ConsistencyParams(confirm_views=4), ConsistencyParams()):
        assert not consistent_points(np.array([front]), views, params)[1].any()


def _noisy_cube(sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 40 x 60 x 30 cm cube surface with Gaussian noise of `sigma` m on every point, its centre and size."""
    center, size = np.array([1.0, 0.5, 0.4]), np.array([0.4, 0.6, 0.3])
    pts = _cube_surface(center, size, n=60_000)
    return pts + np.random.default_rng(3).normal(0.0, sigma, pts.shape), center, size


def test_surface_thickness_separates_a_clean_from_a_noisy_surface() -> None:
    clean, _, _ = _noisy_cube(0.0)
    noisy, _, _ = _noisy_cube(0.01)
    assert surface_thickness(clean) < 0.002
    assert 0.005 < surface_thickness(noisy) < 0.015


def test_smoothing_pulls_a_noisy_box_back_to_its_faces() -> None:
    noisy, center, size = _noisy_cube(0.01)
    before = aabb(noisy).size - size
    after = aabb(smooth_surface(noisy, 0.05)).size - size
    assert np.all(before > 0.03)  # the tails of 1 cm noise: several cm too big on every axis
    assert np.all(np.abs(after) < 0.015), after
    np.testing.assert_allclose(aabb(smooth_surface(noisy, 0.05)).center, center, atol=0.005)


def test_the_adaptive_smoothing_leaves_a_clean_cloud_unchanged_and_shrinks_a_noisy_box() -> None:
    opts = ReconstructOptions(sor_confirm_views=None)
    clean, _, size = _noisy_cube(0.0)
    final, counts = clean_cloud(clean.astype(np.float32), opts)
    assert counts["smooth_radius_mm"] < 10  # below the voxel: no smoothing
    np.testing.assert_allclose(aabb(final).size, size, atol=1e-6)
    noisy, _, _ = _noisy_cube(0.01)
    final, counts = clean_cloud(noisy.astype(np.float32), opts)
    assert counts["smooth_radius_mm"] >= 40
    assert np.all(np.abs(aabb(final).size - size) < 0.02), aabb(final).size
    off, _ = clean_cloud(noisy.astype(np.float32), opts.model_copy(update={"smooth_thickness_factor": None}))
    assert np.all(aabb(off).size - size > 0.02)
