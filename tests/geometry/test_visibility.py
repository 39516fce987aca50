"""Multi-view visibility on the analytic scene: occlusion, deep objects, reasons, prompts and view ranking."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tab_geometry.ply import write_ply
from tab_geometry.service import GeometryService
from tab_geometry.visibility import (
    REASONS,
    AnchorTest,
    VisibilityParams,
    check_anchors,
    mask_support,
    rank_by_diversity,
)
from tab_schemas.geometry import CentroidCompleteRequest, ProjectRequest, VisibilityOptions
from tests.geometry.scenes import BOX_HALF, BOX_Z, COLOR_K, WALL_Z


@pytest.fixture(scope="module")
def service(analytic_root: Path) -> GeometryService:
    return GeometryService(analytic_root)


def _grid(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], n: int = 15) -> np.ndarray:
    axes = [np.linspace(*r, n) for r in (x, y, z)]
    return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 3)


def _cloud(service: GeometryService, name: str, points: np.ndarray) -> str:
    ref = f"jobs/vis/{name}.ply"
    write_ply(service.data_root / ref, points)
    return ref


def test_point_behind_a_surface_is_occluded_and_points_on_or_before_it_are_visible(service: GeometryService) -> None:
    points = [[0.0, 0.0, WALL_Z], [0.8, 0.0, WALL_Z], [0.0, 0.0, 1.0], [0.0, 0.0, BOX_Z[0]]]
    (res,) = service.project(ProjectRequest(scene_id="analytic", points=points, frames=[1])).results
    assert res.in_view == [True, True, True, True]
    assert res.visible == [False, True, True, True]
    assert res.depths == pytest.approx([WALL_Z, WALL_Z, 1.0, BOX_Z[0]])
    assert res.pixels[0] == pytest.approx([COLOR_K.cx, COLOR_K.cy])


def test_front_face_is_visible_in_every_frame_with_prompts_on_the_object(service: GeometryService) -> None:
    ref = _cloud(service, "front", _grid((-BOX_HALF, BOX_HALF), (-BOX_HALF, BOX_HALF), (BOX_Z[0], BOX_Z[0])))
    resp = service.centroid_complete(CentroidCompleteRequest(scene_id="analytic", cloud=ref))
    assert resp.status == "ok"
    assert [(f.frame, f.visible, f.reason) for f in resp.frames] == [(i, True, "visible") for i in range(3)]
    half_px = BOX_HALF * COLOR_K.fx / BOX_Z[0]
    for f, cam_x in zip(resp.frames, (-0.3, 0.0, 0.3), strict=True):
        centre_u = COLOR_K.fx * (0.0 - cam_x) / BOX_Z[0] + COLOR_K.cx
        assert f.score == 1.0 and len(f.prompts) >= 4
        for u, v in f.prompts:
            assert abs(u - centre_u) <= half_px + 1 and abs(v - COLOR_K.cy) <= half_px + 1
        first = np.linalg.norm(np.array(f.prompts[0]) - [centre_u, COLOR_K.cy])
        assert first == min(np.linalg.norm(np.array(p) - [centre_u, COLOR_K.cy]) for p in f.prompts)
    assert sorted(resp.selected) == [0, 1, 2]


def test_deep_object_is_not_rejected_as_occluded_by_its_own_front(service: GeometryService) -> None:
    """The reference's single centroid 0.5 m behind the front face fails the 0.4 m test; our anchors pass."""
    solid = _grid((-BOX_HALF, BOX_HALF), (-BOX_HALF, BOX_HALF), (BOX_Z[0], BOX_Z[0] + 1.0))
    ref = _cloud(service, "deep", solid)
    ours = service.centroid_complete(CentroidCompleteRequest(scene_id="analytic", cloud=ref, frames=[1]))
    assert ours.frames[0].visible
    scene, geom = service.scene("analytic")
    centroid_only = check_anchors(
        solid.mean(axis=0)[None], solid[:0], geom.aligned_w2c(1), service.depth_m(scene, scene.frames[1]),
        geom.camera(1), VisibilityParams(patch_px=0),
    )
    assert REASONS[centroid_only.reason[0]] == "occluded"


def test_anchors_behind_a_near_occluder_pass_but_give_no_prompt(service: GeometryService) -> None:
    """A touching occluder 0.3 m before part of the object passes the paper's 0.4 m test; prompts and mask support
    keep only anchors where the sensor reads the object's own surface (`surface_m`), so none lands on the occluder."""
    inner = 0.8 * BOX_HALF  # off the face's border, where the patch reads the wall
    face = _grid((-inner, inner), (-inner, inner), (BOX_Z[0], BOX_Z[0]), n=7)[:49]
    scene, geom = service.scene("analytic")
    depth = service.depth_m(scene, scene.frames[1]).copy()
    w = depth.shape[1]
    depth[:, : w // 2] -= 0.3  # an occluder before the left half of the image
    camera = geom.camera(1)
    test = check_anchors(face, face, geom.aligned_w2c(1), depth, camera, VisibilityParams(patch_px=0))
    left = test.color_px[:, 0] < camera.color_size[0] / 2 - 2
    right = test.color_px[:, 0] > camera.color_size[0] / 2 + 2
    assert test.passed.all()
    assert not test.on_surface[left].any() and test.on_surface[right].all()
    reference = check_anchors(face, face, geom.aligned_w2c(1), depth, camera, VisibilityParams(patch_px=0,
                                                                                                   surface_m=None))
    assert (reference.on_surface == reference.passed).all()


@pytest.mark.parametrize(
    ("offset", "reason"), [((5.0, 0.0, 0.0), "out_of_view"), ((0.0, 0.0, -2.5), "behind_camera")]
)
def test_invisible_clouds_say_why(service: GeometryService, offset: tuple[float, ...], reason: str) -> None:
    cloud = _grid((-0.1, 0.1), (-0.1, 0.1), (0.0, 0.1)) + np.array(offset) + [0, 0, BOX_Z[0]]
    resp = service.centroid_complete(CentroidCompleteRequest(scene_id="analytic", cloud=_cloud(service, reason, cloud)))
    assert {(f.visible, f.reason) for f in resp.frames} == {(False, reason)}
    assert resp.selected == [] and all(f.prompts == [] for f in resp.frames)


def test_already_collected_frames_rank_last(service: GeometryService) -> None:
    ref = _cloud(service, "front2", _grid((-BOX_HALF, BOX_HALF), (-BOX_HALF, BOX_HALF), (BOX_Z[0], BOX_Z[0])))
    resp = service.centroid_complete(CentroidCompleteRequest(scene_id="analytic", cloud=ref, prefer_new=[0]))
    assert resp.selected[0] == 2 and resp.selected[-1] == 0
    capped = service.centroid_complete(
        CentroidCompleteRequest(scene_id="analytic", cloud=ref, options=VisibilityOptions(max_frames=2))
    )
    assert len(capped.selected) == 2


def test_diversity_ranking_is_greedy_farthest_point() -> None:
    feats = np.array([[0.0, 0, 0], [0.1, 0, 0], [5.0, 0, 0], [2.5, 0, 0]])
    order = rank_by_diversity(feats, np.ones(4), np.zeros((0, 3)), cap=4)
    assert order[:3] == [0, 2, 3]
    assert rank_by_diversity(feats, np.ones(4), feats[:1], cap=1) == [2]


def test_mask_support_counts_the_on_surface_anchors_on_the_mask() -> None:
    """The share of visible anchors on a mask tells the target's mask from a touching neighbour's; an anchor that
    passed only within the occlusion tolerance (anchor 4: another surface read there) does not count."""
    px = np.array([[10.0, 10.0], [12.0, 10.0], [30.0, 10.0], [50.0, 50.0], [11.0, 30.0], [25.0, 10.0]])
    passed = np.array([True, True, True, True, False, True])
    test = AnchorTest(passed=passed, on_surface=passed & (np.arange(6) != 5), reason=np.full(6, -1), color_px=px,
                      observed_m=np.ones(6), anchor_z=np.ones(6))
    target = np.zeros((64, 64), dtype=bool)
    target[5:16, 5:16] = True
    neighbour = np.zeros((64, 64), dtype=bool)
    neighbour[5:16, 22:40] = True
    assert mask_support(test, target) == 0.5  # anchors 0 and 1 of the 4 that passed
    assert mask_support(test, neighbour) == 0.25  # anchor 2
    assert mask_support(test, target, radius_px=0) == 0.5
    none_passed = AnchorTest(passed=np.zeros(6, bool), on_surface=np.zeros(6, bool), reason=np.zeros(6), color_px=px,
                             observed_m=np.ones(6), anchor_z=np.ones(6))
    assert mask_support(none_passed, target) is None
