"""Per-frame masked back-projection: the cropped fast path equals the plain definition; far-side edge trimming."""

from __future__ import annotations

import numpy as np

from tab_geometry.camera import backproject_depth, transform_points
from tab_geometry.fusion import FrameFilter, contact_band, depth_edges, erode_mask, masked_frame_points
from tab_geometry.scene_geometry import build_camera_pair
from tab_schemas.scene import Intrinsics

DEPTH = Intrinsics(fx=577.87, fy=577.87, cx=319.5, cy=239.5, width=640, height=480)
COLOR = Intrinsics(fx=1170.19, fy=1170.19, cx=647.75, cy=483.75, width=1296, height=968)


def test_depth_edges_mark_both_sides_of_a_jump_and_widen_with_the_band() -> None:
    depth = np.full((20, 20), 2.0, np.float32)
    depth[:, :10] = 1.0
    depth[3, 3] = 0.0
    edges = depth_edges(depth, 0.05, band_px=1)
    assert edges[:, 9:11].all() and edges.sum() == 40
    wide = depth_edges(depth, 0.05, band_px=2)
    assert wide[:, 8:12].all() and wide.sum() == 80
    assert not depth_edges(depth + np.linspace(0, 0.04, 20, dtype=np.float32), 0.05)[:, 11:].any()


def test_masked_points_equal_the_definition() -> None:
    """p = d K_depth^-1 [u,v,1] for depth pixels whose rounded colour pixel K_c K_d^-1 [u,v,1] is in the mask."""
    rng = np.random.default_rng(0)
    camera = build_camera_pair(DEPTH, COLOR, None)
    depth = rng.uniform(0.5, 4.0, (480, 640)).astype(np.float32)
    depth[rng.random((480, 640)) < 0.1] = 0
    mask = np.zeros((968, 1296), bool)
    mask[300:600, 400:900] = True
    pose = np.eye(4)
    pose[:3, 3] = [1.0, -2.0, 0.5]
    got = masked_frame_points(depth, mask, camera, pose, FrameFilter())
    M = camera.K_color @ np.linalg.inv(camera.K_depth)
    u, v = np.meshgrid(np.arange(640), np.arange(480))
    uc, vc = np.rint(M[0, 0] * u + M[0, 2]).astype(int), np.rint(M[1, 1] * v + M[1, 2]).astype(int)
    inside = (uc >= 0) & (uc < 1296) & (vc >= 0) & (vc < 968)
    sel = inside & mask[np.clip(vc, 0, 967), np.clip(uc, 0, 1295)]
    want = transform_points(pose, backproject_depth(depth, camera.K_depth, sel))
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_erosion_and_edges_use_the_same_result_on_the_crop_as_on_the_full_frame() -> None:
    rng = np.random.default_rng(1)
    camera = build_camera_pair(DEPTH, COLOR, None)
    depth = np.where(rng.random((480, 640)) < 0.5, 1.0, 2.5).astype(np.float32)
    mask = np.zeros((968, 1296), bool)
    mask[200:500, 300:700] = True
    filt = FrameFilter(erode_px=3, drop_depth_edges=True, edge_band_px=2)
    got = masked_frame_points(depth, mask, camera, np.eye(4), filt)
    full = erode_mask(mask, 3)
    sel_full = masked_frame_points(
        np.where(depth_edges(depth, 0.05, 0.0, 2), 0, depth).astype(np.float32), full, camera, np.eye(4), FrameFilter()
    )
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(sel_full, axis=0), atol=1e-6)


def test_contact_band_erodes_only_contours_that_continue_onto_a_touching_surface() -> None:
    depth = np.full((120, 160), 3.0, np.float32)  # far background
    depth[40:80, 20:100] = 1.5  # the object, and at columns 20-59 the surface it rests on, at the same depth
    mask = np.zeros(depth.shape, bool)
    mask[40:80, 60:100] = True  # the object's mask; its left contour runs onto the touching surface
    band = contact_band(depth, mask, 0.05, 0.0, 2)
    assert band[40:80, 60:62].all() and not band[40:80, 62:].any()  # two columns on the left, nothing elsewhere
    leg = np.full((120, 160), 3.0, np.float32)
    leg[20:100, 96:100] = 1.5  # a thin leg in front of the background: every contour is a depth jump
    assert not contact_band(leg, leg < 2, 0.05, 0.0, 2).any()


def test_contact_erosion_removes_points_on_the_touching_surface_only() -> None:
    camera = build_camera_pair(DEPTH, COLOR, None)
    mask = np.zeros((968, 1296), bool)
    mask[300:700, 400:1000] = True
    footprint = mask[np.clip(camera.color_v, 0, None)[:, None], np.clip(camera.color_u, 0, None)[None, :]]
    rows, cols = np.nonzero(footprint)
    depth = np.full((480, 640), 3.0, np.float32)
    depth[footprint] = 1.5
    depth[rows.min() : rows.max() + 1, cols.min() - 20 : cols.min()] = 1.5  # the touching surface on the left
    base = masked_frame_points(depth, mask, camera, np.eye(4), FrameFilter())
    eroded = masked_frame_points(depth, mask, camera, np.eye(4), FrameFilter(contact_erode_px=3))
    height = rows.max() - rows.min() + 1
    assert len(base) - len(eroded) == 3 * height  # three columns along the left contour, nothing elsewhere
    assert eroded[:, 0].min() > base[:, 0].min()
    assert eroded[:, 0].max() == base[:, 0].max()
