"""The geometry service's operations on registered scenes and artifact references, with no web framework.

Routers call one method each; every bad input raises a `tab_common.errors.ServiceError` with a stable code, and
results that cannot be computed come back with status 'empty' and a reason instead of NaNs.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from tab_common.artifacts import resolve_ref
from tab_common.errors import InvalidInput
from tab_geometry.boxes import Box, aabb, gravity_obb
from tab_geometry.camera import round_pixels_in_image
from tab_geometry.cleaning import (
    main_clusters,
    seeded_subsample,
    smooth_surface,
    statistical_inliers,
    surface_thickness,
    voxel_groups,
)
from tab_geometry.consistency import ConsistencyParams, MaskView, consistent_points
from tab_geometry.depth_cache import DepthCache
from tab_geometry.errors import (
    FrameNotFoundError,
    InvalidCloudError,
    InvalidFrameError,
    InvalidMaskError,
    MaskSizeMismatchError,
    SceneNotFoundError,
)
from tab_geometry.fusion import FrameFilter, fuse, masked_frame_points
from tab_geometry.ply import CloudReadError, read_ply, write_ply
from tab_geometry.scene_geometry import CameraPair, SceneGeometry, build_scene_geometry
from tab_geometry.visibility import (
    REASONS,
    VisibilityParams,
    box_centre,
    camera_features,
    check_anchors,
    color_pixels,
    mask_support,
    ordered_prompts,
    rank_by_diversity,
    sample_anchors,
    summarise,
)
from tab_scenes.io import FrameReadError
from tab_scenes.store import SceneNotFound, load_scene, scene_record_path
from tab_schemas.errors import scene_not_found_message
from tab_schemas.geometry import (
    AABB,
    OBB,
    BBoxRequest,
    BBoxResponse,
    CentroidCompleteRequest,
    CentroidCompleteResponse,
    FrameProjection,
    FrameVisibility,
    ProjectRequest,
    ProjectResponse,
    ReconstructOptions,
    ReconstructRequest,
    ReconstructResponse,
    ReconstructStats,
)
from tab_schemas.scene import FrameRecord, SceneModel

SMOOTH_VOXEL_M = 0.01
"""Voxel of the surface smoothing; a radius below it leaves the cloud as it is."""

PROFILE_POINTS = 512
"""Cloud points projected per frame to find the object's front along each anchor's line of sight."""


def _vec(a: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in a]


def frame_filter(options: ReconstructOptions) -> FrameFilter:
    """The per-frame part of `options`."""
    return FrameFilter(
        erode_px=options.erode_px,
        drop_depth_edges=options.drop_depth_edges,
        depth_edge_m=options.depth_edge_m,
        depth_edge_rel=options.depth_edge_rel,
        edge_band_px=options.edge_band_px,
        edge_side=options.depth_edge_side,
        max_depth_m=options.max_depth_m,
        contact_erode_px=options.contact_erode_px,
    )


def consistent(
    raw: np.ndarray, views: list[MaskView], options: ReconstructOptions
) -> tuple[np.ndarray, np.ndarray]:
    """The points of (N, 3) `raw` that pass the multi-view mask vote, decided per voxel (all of them when it is off),
    and (M,) bool: which of them the vote confirmed (none when it is off)."""
    if options.consistency_min_fraction is None or len(views) < 2 or len(raw) == 0:
        return raw, np.zeros(len(raw), dtype=bool)
    params = ConsistencyParams(
        min_fraction=options.consistency_min_fraction,
        occlusion_m=options.consistency_occlusion_m,
        free_space_m=options.consistency_free_space_m,
        confirm_views=options.sor_confirm_views,
    )
    centres, inverse = voxel_groups(np.asarray(raw, dtype=np.float64), options.consistency_voxel_m)
    keep, confirmed = consistent_points(centres, views, params)
    kept = keep[inverse]
    return raw[kept], confirmed[inverse][kept]


def clean_cloud(
    raw: np.ndarray, options: ReconstructOptions, confirmed: np.ndarray | None = None
) -> tuple[np.ndarray, dict[str, float]]:
    """Seeded subsample, SOR (sparing the `confirmed` points), main DBSCAN clusters of (N, 3) `raw`, then the
    noise-adaptive smoothing; the kept points, the count after each stage and the smoothing radius."""
    idx = seeded_subsample(len(raw), options.max_points, options.seed)
    sub = raw[idx]
    keep = np.zeros(len(sub), dtype=bool)
    keep[statistical_inliers(sub, options.sor_neighbors, options.sor_std_ratio, options.sor_voxel_m)] = True
    if confirmed is not None:
        keep |= confirmed[idx]
    sor = sub[keep]
    final = sor[
        main_clusters(
            sor, options.dbscan_eps_m, options.dbscan_min_points, options.voxel_m, options.dbscan_keep_fraction
        )
    ]
    counts = {"after_subsample": len(sub), "after_sor": len(sor), "after_dbscan": len(final)}
    if options.smooth_thickness_factor is not None and len(final):
        radius = min(options.smooth_thickness_factor * surface_thickness(final), options.smooth_max_radius_m)
        if radius > SMOOTH_VOXEL_M:
            final = smooth_surface(final, radius, SMOOTH_VOXEL_M)
        counts["smooth_radius_mm"] = round(radius * 1e3, 2)
    return final, counts


class GeometryService:
    """Serving object of the geometry service: the data root, the depth cache and per-scene camera constants.

    Frames of one reconstruct are decoded and back-projected on a small thread pool (OpenCV and numpy release the
    GIL), since PNG decoding dominates a request.
    """

    def __init__(
        self, data_root: Path, depth_cache_frames: int = 320, camera_cache_scenes: int = 8, io_threads: int = 2
    ) -> None:
        self.data_root = data_root
        self._pool = ThreadPoolExecutor(max_workers=io_threads, thread_name_prefix="geometry-io")
        self.depth = DepthCache(depth_cache_frames)
        self._geometries: OrderedDict[tuple[str, int], SceneGeometry] = OrderedDict()
        self._camera_cache_scenes = camera_cache_scenes
        self._lock = threading.Lock()

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    # -- lookups -------------------------------------------------------------------------------------------------

    def scene(self, scene_id: str) -> tuple[SceneModel, SceneGeometry]:
        """The registered scene and its camera constants (built once per registration)."""
        try:
            scene = load_scene(self.data_root, scene_id)
            key = (scene_id, scene_record_path(self.data_root, scene_id).stat().st_mtime_ns)
        except (SceneNotFound, FileNotFoundError) as exc:
            raise SceneNotFoundError(scene_not_found_message(scene_id), details={"scene_id": scene_id}) from exc
        with self._lock:
            geom = self._geometries.get(key)
        if geom is None:
            geom = build_scene_geometry(scene)
            with self._lock:
                self._geometries[key] = geom
                while len(self._geometries) > self._camera_cache_scenes:
                    self._geometries.popitem(last=False)
        return scene, geom

    @staticmethod
    def frame(scene: SceneModel, index: int) -> FrameRecord:
        """The frame record `index`; 404 frame_not_found if absent, 422 invalid_frame if it has no usable pose."""
        record = scene.frames[index] if index < len(scene.frames) else None
        if record is None or record.index != index:
            record = next((f for f in scene.frames if f.index == index), None)
        if record is None:
            raise FrameNotFoundError(
                f"frame {index} not in scene {scene.scene_id}",
                details={"frame": index, "num_frames": len(scene.frames)},
            )
        if not record.valid or record.pose_c2w is None:
            raise InvalidFrameError(
                f"frame {index} is invalid: {record.invalid_reason or 'no pose'}",
                details={"frame": index, "reason": record.invalid_reason},
            )
        return record

    def depth_m(self, scene: SceneModel, record: FrameRecord) -> np.ndarray:
        try:
            return self.depth.get(self.data_root, scene, record)
        except FrameReadError as exc:
            raise InvalidFrameError(str(exc), details={"frame": record.index}) from exc

    def read_mask(self, ref: str, camera: CameraPair) -> np.ndarray:
        """(H_c, W_c) bool mask from a PNG reference (non-zero = target, any channel)."""
        path = resolve_ref(self.data_root, ref)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InvalidMaskError(f"cannot decode mask image {ref}", details={"ref": ref})
        mask = (img > 0) if img.ndim == 2 else (img[..., :3] > 0).any(axis=2)
        w_c, h_c = camera.color_size
        if mask.shape != (h_c, w_c):
            raise MaskSizeMismatchError(
                f"mask {ref} is {mask.shape[1]}x{mask.shape[0]}, colour images are {w_c}x{h_c}",
                details={"ref": ref, "expected": [w_c, h_c], "got": [mask.shape[1], mask.shape[0]]},
            )
        return mask

    def read_cloud(self, ref: str) -> np.ndarray:
        path = resolve_ref(self.data_root, ref)
        try:
            return read_ply(path)
        except CloudReadError as exc:
            raise InvalidCloudError(str(exc), details={"ref": ref}) from exc

    # -- operations ------------------------------------------------------------------------------------------------

    def reconstruct(self, req: ReconstructRequest) -> ReconstructResponse:
        """Fuse the masked frames into the target cloud, clean it and write it as a PLY artifact."""
        t0 = time.perf_counter()
        scene, geom = self.scene(req.scene_id)
        out = resolve_ref(self.data_root, req.out, must_exist=False)
        if out.suffix.lower() != ".ply":
            raise InvalidInput("out must name a .ply file", code="invalid_artifact_ref", details={"ref": req.out})
        records = [(self.frame(scene, mf.frame), mf.mask) for mf in req.frames]
        filt = frame_filter(req.options)

        def one(item: tuple[FrameRecord, str]) -> tuple[int, np.ndarray, MaskView]:
            record, mask_ref = item
            camera = geom.camera(record.index)
            mask = self.read_mask(mask_ref, camera)
            depth = self.depth_m(scene, record)
            pts = masked_frame_points(depth, mask, camera, geom.aligned_c2w(record.index), filt)
            if not camera.registered:
                unregistered.append(record.index)
            return int(np.count_nonzero(mask)), pts, MaskView(mask, depth, camera, geom.aligned_w2c(record.index))

        unregistered: list[int] = []
        outputs = list(self._pool.map(one, records)) if len(records) > 1 else [one(r) for r in records]
        per_frame: dict[int, int] = {}
        for (record, _), (_, pts, _) in zip(records, outputs, strict=True):
            per_frame[record.index] = per_frame.get(record.index, 0) + len(pts)
        mask_pixels = sum(n for n, _, _ in outputs)
        raw = fuse([pts for _, pts, _ in outputs])
        t1 = time.perf_counter()
        timings = {"fuse": (t1 - t0) * 1e3}
        counts = {"after_subsample": 0, "after_sor": 0, "after_dbscan": 0}
        final = raw[:0]
        voted, confirmed = raw, np.zeros(len(raw), dtype=bool)
        if len(raw):
            if not unregistered:
                voted, confirmed = consistent(raw, [v for _, _, v in outputs], req.options)
            t2 = time.perf_counter()
            timings["consistency"] = (t2 - t1) * 1e3
            final, counts = clean_cloud(voted, req.options, confirmed) if len(voted) else (voted, counts)
            timings["clean"] = (time.perf_counter() - t2) * 1e3
        reason = None
        if not req.frames:
            reason = "no_frames"
        elif mask_pixels == 0:
            reason = "empty_masks"
        elif len(raw) == 0:
            reason = "no_valid_depth_in_masks"
        elif len(final) == 0:
            reason = "emptied_by_cleaning"
        cloud_ref = None
        if reason is None:
            t2 = time.perf_counter()
            write_ply(out, final)
            timings["write"] = (time.perf_counter() - t2) * 1e3
            cloud_ref = req.out
        box = aabb(final) if len(final) else None
        stats = ReconstructStats(
            points_per_frame=per_frame,
            raw_points=len(raw),
            after_consistency=len(voted),
            confirmed=int(np.count_nonzero(confirmed)),
            extent=_vec(box.size) if box else None,
            centroid=_vec(final.mean(axis=0)) if len(final) else None,
            timings_ms={k: round(v, 2) for k, v in timings.items()},
            **counts,
        )
        status = "ok" if reason is None else "empty"
        return ReconstructResponse(status=status, reason=reason, cloud=cloud_ref, stats=stats)

    def centroid_complete(self, req: CentroidCompleteRequest) -> CentroidCompleteResponse:
        """Test every candidate frame for the target's visibility; rank the visible ones by view diversity."""
        scene, geom = self.scene(req.scene_id)
        cloud = self.read_cloud(req.cloud)
        if req.frames is None:
            candidates = [f.index for f in scene.frames if f.valid and f.pose_c2w is not None]
        else:
            candidates = sorted({self.frame(scene, i).index for i in req.frames})
        covered = sorted({self.frame(scene, i).index for i in req.prefer_new})
        if len(cloud) == 0:
            return CentroidCompleteResponse(status="empty", reason="empty_cloud", centroid=None, frames=[], selected=[])
        opts = req.options
        params = VisibilityParams(
            epsilon_m=opts.epsilon_m,
            patch_px=opts.patch_px,
            min_depth_m=opts.min_depth_m,
            border_px=opts.border_px,
            min_patch_valid=opts.min_patch_valid,
            front_radius_px=opts.front_radius_px,
            surface_m=opts.surface_m,
        )
        centre = box_centre(cloud)
        anchors = sample_anchors(cloud, opts.num_anchors, opts.seed, centre=centre)
        profile = cloud[seeded_subsample(len(cloud), PROFILE_POINTS, opts.seed)]
        masks = {self.frame(scene, m.frame).index: m.mask for m in req.masks}
        results: list[FrameVisibility] = []
        for index in candidates:
            record = self.frame(scene, index)
            w2c = geom.aligned_w2c(index)
            camera = geom.camera(index)
            test = check_anchors(anchors, profile, w2c, self.depth_m(scene, record), camera, params)
            support = mask_support(test, self.read_mask(masks[index], camera)) if index in masks else None
            centre_px = color_pixels(centre[None], w2c, camera)
            _, centre_in = round_pixels_in_image(centre_px, *camera.color_size, border=opts.border_px)
            visible, score, reason = summarise(test, opts.min_visible_anchors, bool(centre_in[0]))
            prompts = ordered_prompts(test, centre_px[0]) if visible else []
            results.append(
                FrameVisibility(
                    frame=index, visible=visible, score=round(score, 4), prompts=[_vec(p) for p in prompts],
                    mask_support=None if support is None else round(support, 4),
                    reason=reason,
                )
            )
        selected = self._rank(geom, results, covered, opts.max_frames)
        status, reason = ("ok", None) if results else ("empty", "no_frames")
        return CentroidCompleteResponse(
            status=status, reason=reason, centroid=_vec(cloud.mean(axis=0)), frames=results, selected=selected
        )

    @staticmethod
    def _rank(geom: SceneGeometry, results: list[FrameVisibility], covered: list[int], cap: int) -> list[int]:
        """New visible views in diversity order, then the already-collected visible ones, at most `cap` in all."""
        covered_set = set(covered)
        fresh = [r for r in results if r.visible and r.frame not in covered_set]
        old = sorted((r for r in results if r.visible and r.frame in covered_set), key=lambda r: (-r.score, r.frame))
        order = rank_by_diversity(
            camera_features(geom, [r.frame for r in fresh]),
            np.array([r.score for r in fresh]),
            camera_features(geom, covered),
            cap,
        )
        return ([fresh[i].frame for i in order] + [r.frame for r in old])[:cap]

    def bbox(self, req: BBoxRequest) -> BBoxResponse:
        """AABB (the benchmarks' box) and gravity-aligned OBB of a cloud artifact."""
        cloud = self.read_cloud(req.cloud)
        if len(cloud) == 0:
            return BBoxResponse(status="empty", reason="empty_cloud", num_points=0, aabb=None, obb=None)
        box, obb = aabb(cloud), gravity_obb(cloud)
        return BBoxResponse(
            status="ok",
            num_points=len(cloud),
            aabb=AABB(center=_vec(box.center), size=_vec(box.size), corners=_corners(box)),
            obb=OBB(center=_vec(obb.center), size=_vec(obb.size), yaw=round(obb.yaw, 6), corners=_corners(obb)),
        )

    def project(self, req: ProjectRequest) -> ProjectResponse:
        """Colour pixels, depths and visibility of aligned points in each requested frame."""
        scene, geom = self.scene(req.scene_id)
        points = np.asarray(req.points, dtype=np.float64)
        params = VisibilityParams(epsilon_m=req.epsilon_m, patch_px=1, border_px=0)
        results = []
        for index in req.frames:
            record = self.frame(scene, index)
            depth = self.depth_m(scene, record)
            test = check_anchors(points, points[:0], geom.aligned_w2c(index), depth, geom.camera(index), params)
            in_view = ~np.isin(test.reason, [REASONS.index("behind_camera"), REASONS.index("out_of_view")])
            visible = test.passed | (test.reason == REASONS.index("depth_mismatch"))
            pixels = np.where(np.isfinite(test.color_px), test.color_px, -1.0)
            results.append(
                FrameProjection(
                    frame=index,
                    pixels=[_vec(p) for p in pixels],
                    depths=_vec(test.anchor_z),
                    in_view=in_view.tolist(),
                    visible=visible.tolist(),
                )
            )
        return ProjectResponse(results=results)


def _corners(box: Box) -> list[list[float]]:
    return [_vec(c) for c in box.corners()]


__all__ = ["GeometryService", "clean_cloud", "consistent", "frame_filter"]
