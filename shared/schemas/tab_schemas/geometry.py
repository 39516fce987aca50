"""Contract of the geometry service: the Build (reconstruct, centroid-complete, bbox, project).

All 3D quantities are in the scene's aligned frame, metres. Boxes are `[cx, cy, cz, dx, dy, dz]`.
A result that cannot be computed (no mask pixel, all depth invalid, a cloud emptied by cleaning) has
status 'empty' and a reason, never NaN numbers.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from tab_schemas.common import ArtifactRef, Pixel, SceneId, StrictModel, Vec3

FrameIndex = Annotated[int, Field(ge=0)]
BuildStatus = Literal["ok", "empty"]
#: Why a frame does or does not see an object (`FrameVisibility.reason`).
VisibilityReason = Literal["visible", "out_of_view", "behind_camera", "no_depth", "occluded", "depth_mismatch"]


class MaskedFrame(StrictModel):
    frame: FrameIndex
    mask: ArtifactRef = Field(description="PNG mask at colour resolution; non-zero = target.")


class ReconstructOptions(StrictModel):
    """Reference-code parameters by default, plus our robustness options (on where the benchmark shows gains)."""

    erode_px: int = Field(
        default=0, ge=0, le=30, description="Mask erosion before lookup (colour pixels); 0: the consistency vote "
        "removes spill instead, without cutting thin parts."
    )
    contact_erode_px: int = Field(
        default=1, ge=0, le=15, description="Erode the mask by this many depth pixels only along contours without a "
        "depth jump, where a segmenter's spill runs onto a touching surface (bed under a pillow, floor under a box); "
        "0: off. Contours at depth jumps (thin legs before a far background) keep their pixels. Registered cameras."
    )
    drop_depth_edges: bool = Field(default=True, description="Drop pixels at depth discontinuities.")
    depth_edge_m: float = Field(default=0.05, gt=0, le=1, description="Neighbour depth jump that marks an edge.")
    depth_edge_side: Literal["both", "far"] = Field(
        default="far", description="Drop both sides of a depth edge, or only the far side (spill lands behind)."
    )
    depth_edge_rel: float = Field(
        default=0.03, ge=0, le=1, description="Extra edge threshold per metre of depth (jump > m + rel * depth)."
    )
    edge_band_px: int = Field(default=3, ge=1, le=15, description="Width of the dropped band at an edge (depth px).")
    max_depth_m: float | None = Field(
        default=None, gt=0, le=50, description="Ignore depth beyond this (None: no cap)."
    )
    max_points: int = Field(
        default=100_000, ge=1000, le=2_000_000, description="Seeded random subsample before cleaning."
    )
    sor_neighbors: int = Field(default=35, ge=1, le=200)
    sor_std_ratio: float = Field(
        default=3.0, gt=0, le=20, description="Reference: 1.5 on raw points; 3.0 on 1 cm voxels keeps thin panels and "
        "sparse backs (2.5 thinned a tv to IoU 0.84)."
    )
    sor_voxel_m: float | None = Field(
        default=0.01,
        gt=0,
        le=0.1,
        description="Run SOR on voxel centroids of this size (even density, so thin parts survive); None: on points.",
    )
    consistency_min_fraction: float | None = Field(
        default=0.6,
        gt=0,
        le=1,
        description="Multi-view mask vote: keep a point if at least this fraction of the other masked frames "
        "observing it agree (in the mask, not in front of the surface); None: off.",
    )
    sor_confirm_views: int | None = Field(
        default=3,
        ge=1,
        description="Spare from SOR the points every observing masked frame agrees with and at least this many see on "
        "their surface (within consistency_free_space_m); None: off. Keeps sparse but real surfaces (a tv's back) "
        "that SOR would drop (docs/geometry.md).",
    )
    consistency_voxel_m: float = Field(default=0.01, gt=0, le=0.1, description="Vote on voxel centroids of this size.")
    consistency_occlusion_m: float = Field(
        default=0.05, gt=0, le=2, description="A point this far behind a view's surface is occluded there (no vote)."
    )
    consistency_free_space_m: float = Field(
        default=0.02, gt=0, le=1,
        description="A point this far in front of a view's surface is seen through (disagrees).",
    )
    dbscan_eps_m: float = Field(
        default=0.075, gt=0, le=0.5, description="DBSCAN radius on voxel centroids (larger radii cost quadratic time)."
    )
    dbscan_min_points: int = Field(default=15, ge=1, le=10_000)
    dbscan_keep_fraction: float | None = Field(
        default=0.02,
        gt=0,
        le=1,
        description="Also keep every DBSCAN cluster with at least this fraction of the largest one's points (a "
        "plant's pot and foliage split at the stem); None: the largest only (reference).",
    )
    smooth_thickness_factor: float | None = Field(
        default=8.0, gt=0, le=20, description="Noise-adaptive surface smoothing: average the cleaned cloud's 1 cm "
        "voxel centroids over a radius of this many times its measured surface thickness (clean sensors: no change; "
        "noisy ones: faces move to the middle of their noise slab instead of its tails); None: off."
    )
    smooth_max_radius_m: float = Field(default=0.05, gt=0, le=0.1, description="Cap on the smoothing radius.")
    voxel_m: float | None = Field(
        default=0.02,
        gt=0,
        le=0.1,
        description="Cluster voxel centroids of this size and label each point by its voxel (None: every point; "
        "~60x slower on 100k points). The fused cloud keeps all points.",
    )
    seed: int = Field(default=0, ge=0, le=2**32 - 1)


class ReconstructRequest(StrictModel):
    scene_id: SceneId
    frames: list[MaskedFrame] = Field(max_length=2000)
    options: ReconstructOptions = Field(default_factory=ReconstructOptions)
    out: ArtifactRef = Field(description="Where to write the fused PLY, e.g. jobs/<id>/target.ply.")


class ReconstructStats(StrictModel):
    points_per_frame: dict[int, int]
    raw_points: int
    after_consistency: int | None = Field(default=None, description="Points kept by the multi-view mask vote.")
    confirmed: int | None = Field(default=None, description="Of those, points confirmed by the vote (spared by SOR).")
    after_subsample: int
    after_sor: int
    after_dbscan: int
    smooth_radius_mm: float | None = Field(default=None, description="Radius the noise-adaptive smoothing used.")
    extent: Vec3 | None
    centroid: Vec3 | None
    timings_ms: dict[str, float] = Field(default_factory=dict, description="Wall time per stage.")


class ReconstructResponse(StrictModel):
    status: BuildStatus
    reason: str | None = None
    cloud: ArtifactRef | None
    stats: ReconstructStats


class VisibilityOptions(StrictModel):
    """Multi-View Geometric Expansion visibility test; epsilon 0.4 m as the paper."""

    epsilon_m: float = Field(default=0.4, gt=0, le=5)
    num_anchors: int = Field(default=8, ge=1, le=64, description="Anchor points sampled from the cloud.")
    patch_px: int = Field(default=3, ge=0, le=15, description="Half-size of the depth patch read per anchor.")
    min_visible_anchors: float = Field(default=0.5, ge=0, le=1, description="Fraction of anchors that must pass.")
    min_depth_m: float = Field(default=0.1, ge=0, le=20)
    border_px: int = Field(default=4, ge=0, le=500, description="Anchors closer than this to the border count as out.")
    min_patch_valid: float = Field(
        default=0.25, gt=0, le=1, description="Fraction of the depth patch that must hold a reading."
    )
    front_radius_px: int = Field(
        default=8, ge=0, le=64, description="Object points projecting this close (depth px) set the anchor's front."
    )
    surface_m: float | None = Field(
        default=0.15, gt=0, le=5,
        description="Point prompts and mask support use only the visible anchors where the sensor reads the object's "
        "own surface: observed depth within this of the object's front along the ray. None: every visible anchor "
        "(the reference). epsilon_m still decides visibility.",
    )
    max_frames: int = Field(default=32, ge=1, le=2000, description="Cap on selected frames (the paper: 32).")
    seed: int = Field(default=0, ge=0, le=2**32 - 1)


class CentroidCompleteRequest(StrictModel):
    scene_id: SceneId
    cloud: ArtifactRef = Field(description="Preliminary target cloud (PLY) from reconstruct.")
    frames: list[FrameIndex] | None = Field(default=None, description="Candidate frames; None = every valid frame.")
    prefer_new: list[FrameIndex] = Field(
        default_factory=list, description="Frames already collected: count as covered when ranking diversity."
    )
    options: VisibilityOptions = Field(default_factory=VisibilityOptions)
    masks: list[MaskedFrame] = Field(
        default_factory=list, max_length=2000,
        description="Masks of candidate frames to score against the cloud: each tested frame with a mask gets "
        "`mask_support` (did a tracked or prompted mask land on this object, not a neighbour?).",
    )


class FrameVisibility(StrictModel):
    frame: FrameIndex
    visible: bool
    score: float = Field(ge=0, le=1, description="Fraction of anchors that passed.")
    prompts: list[Pixel] = Field(default_factory=list, description="Point prompts, colour-image pixels.")
    mask_support: float | None = Field(
        default=None, ge=0, le=1,
        description="Fraction of the passed anchors that fall on the frame's given mask (within "
        "`MASK_SUPPORT_RADIUS_PX`); None when no mask was given for the frame or no anchor passed.",
    )
    reason: VisibilityReason = Field(
        description="'occluded': the sensor sees a surface > epsilon before the object's front; 'depth_mismatch': it "
        "sees > epsilon beyond the anchor (the object is not where the cloud says)."
    )


class CentroidCompleteResponse(StrictModel):
    status: BuildStatus
    reason: str | None = None
    centroid: Vec3 | None
    frames: list[FrameVisibility] = Field(description="Every tested frame, in frame order.")
    selected: list[FrameIndex] = Field(description="Visible frames ranked by view diversity, capped.")


class AABB(StrictModel):
    center: Vec3
    size: Vec3
    corners: list[Vec3] = Field(min_length=8, max_length=8)

    def as_list(self) -> list[float]:
        """The benchmarks' `[cx, cy, cz, dx, dy, dz]`."""
        return [*self.center, *self.size]


class OBB(StrictModel):
    """Gravity-aligned oriented box: rotation about the aligned z axis only."""

    center: Vec3
    size: Vec3
    yaw: float = Field(description="Radians, about +z.")
    corners: list[Vec3] = Field(min_length=8, max_length=8)


class BBoxRequest(StrictModel):
    cloud: ArtifactRef


class BBoxResponse(StrictModel):
    status: BuildStatus
    reason: str | None = None
    num_points: int
    aabb: AABB | None
    obb: OBB | None


class ProjectRequest(StrictModel):
    scene_id: SceneId
    points: list[Vec3] = Field(min_length=1, max_length=10000, description="Aligned-frame points, metres.")
    frames: list[FrameIndex] = Field(min_length=1, max_length=2000)
    epsilon_m: float = Field(default=0.4, gt=0, le=5)


class FrameProjection(StrictModel):
    frame: FrameIndex
    pixels: list[Pixel] = Field(description="Colour-image pixels, one per point.")
    depths: list[float] = Field(description="Depth-camera z of each point, metres.")
    in_view: list[bool]
    visible: list[bool] = Field(description="In view, valid depth, and not behind the observed surface.")


class ProjectResponse(StrictModel):
    results: list[FrameProjection]


__all__ = [
    "AABB",
    "OBB",
    "BBoxRequest",
    "BBoxResponse",
    "BuildStatus",
    "CentroidCompleteRequest",
    "CentroidCompleteResponse",
    "FrameProjection",
    "FrameVisibility",
    "MaskedFrame",
    "ProjectRequest",
    "ProjectResponse",
    "ReconstructOptions",
    "ReconstructRequest",
    "ReconstructResponse",
    "ReconstructStats",
    "VisibilityOptions",
    "VisibilityReason",
]
