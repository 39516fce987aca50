"""Multi-View Geometric Expansion: is the target visible in a frame, where, and which frames add new views.

The reference (`centroid_complete`) projected only the cloud's mean, read one depth pixel, counted missing depth as
visible and rejected deep objects whose front lies > 0.4 m before their centroid. Here several anchors sampled from the
cloud are tested, each against the median of a depth patch, and the occlusion test is measured from the object's own
front surface along the anchor's line of sight, so a sofa is not "occluded" by itself.

Convention: anchors and clouds are aligned-frame points (metres); `w2c` maps aligned points to the depth camera;
returned pixels are colour-image (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tab_geometry.camera import check_shape, project_points, round_pixels_in_image, transform_points
from tab_geometry.scene_geometry import CameraPair, SceneGeometry
from tab_schemas.geometry import VisibilityReason

REASONS: tuple[VisibilityReason, ...] = ("behind_camera", "out_of_view", "no_depth", "occluded", "depth_mismatch")
"""Anchor failure reasons, in the order that breaks ties when summarising a frame."""


@dataclass(frozen=True)
class VisibilityParams:
    """Per-anchor test parameters (see `VisibilityOptions` in the contract)."""

    epsilon_m: float = 0.4
    patch_px: int = 3
    min_depth_m: float = 0.1
    border_px: int = 4
    min_patch_valid: float = 0.25
    front_radius_px: int = 8
    surface_m: float | None = 0.15


@dataclass(frozen=True)
class AnchorTest:
    """Result of testing K anchors in one frame.

    Attributes:
        passed: (K,) bool.
        on_surface: (K,) bool, passed anchors where the sensor reads the object's own surface: observed depth within
            `surface_m` of the object's front along the line of sight (and not past the anchor). All passed anchors
            when `surface_m` is None (the reference's behaviour).
        reason: (K,) int index into REASONS for failed anchors, -1 for passed ones.
        color_px: (K, 2) float64 colour pixels (nan where behind the camera).
        observed_m: (K,) median patch depth, nan where there was none.
        anchor_z: (K,) anchor depth along the depth camera's z.
    """

    passed: np.ndarray
    on_surface: np.ndarray
    reason: np.ndarray
    color_px: np.ndarray
    observed_m: np.ndarray
    anchor_z: np.ndarray


def box_centre(points: np.ndarray) -> np.ndarray:
    """(3,) centre of the min/max box of (N, 3) points: the point the final answer is about.

    Clouds seen mostly from above (a bed, an ottoman) have their mean near the top face, 10-15 cm above the box centre;
    views are judged on the box centre instead.
    """
    return (points.min(axis=0) + points.max(axis=0)) / 2


def sample_anchors(
    points: np.ndarray, num: int, seed: int, centre: np.ndarray | None = None, max_sample: int = 4000
) -> np.ndarray:
    """(K <= num, 3) cloud points to test: first the one nearest `centre` (default the mean), then k-means centres
    snapped to points.

    Snapping keeps every anchor on the observed surface (the mean of a chair or a ring can lie in empty space); the
    k-means centres spread the rest over the object's parts. Deterministic for a given `seed`.
    """
    check_shape(points, ("N", 3), "points")
    rng = np.random.default_rng(seed)
    pts = points if len(points) <= max_sample else points[rng.choice(len(points), max_sample, replace=False)]
    pts = np.asarray(pts, dtype=np.float64)
    centre = points.mean(axis=0) if centre is None else centre
    first = pts[np.argmin(((pts - centre) ** 2).sum(axis=1))]
    k = min(num - 1, len(pts) - 1)
    if k <= 0:
        return first[None]
    centres = pts[rng.choice(len(pts), k, replace=False)]
    for _ in range(8):
        assign = ((pts[:, None, :] - centres[None]) ** 2).sum(axis=2).argmin(axis=1)
        for j in range(k):
            members = pts[assign == j]
            if len(members):
                centres[j] = members.mean(axis=0)
    snapped = pts[((pts[:, None, :] - centres[None]) ** 2).sum(axis=2).argmin(axis=0)]
    anchors = np.unique(np.vstack([first[None], snapped]), axis=0)
    order = np.argsort(((anchors - first) ** 2).sum(axis=1), kind="stable")
    return anchors[order]


def patch_depth(depth_m: np.ndarray, px: np.ndarray, half: int, min_valid: float) -> np.ndarray:
    """(K,) median of the valid depths in the (2 half + 1)^2 window around each (K, 2) integer depth pixel.

    nan where fewer than `min_valid` of the window's pixels hold a reading. Windows are clipped at the border.
    """
    h, w = depth_m.shape
    offs = np.arange(-half, half + 1)
    us = np.clip(px[:, 0, None, None] + offs[None, None, :], 0, w - 1)
    vs = np.clip(px[:, 1, None, None] + offs[None, :, None], 0, h - 1)
    window = depth_m[vs, us].reshape(len(px), -1).astype(np.float64)
    window[window <= 0] = np.nan
    valid = np.isfinite(window).mean(axis=1)
    out = np.full(len(px), np.nan)
    ok = (valid >= min_valid) & (valid > 0)
    if ok.any():
        out[ok] = np.nanmedian(window[ok], axis=1)
    return out


def check_anchors(
    anchors: np.ndarray,
    profile: np.ndarray,
    w2c: np.ndarray,
    depth_m: np.ndarray,
    camera: CameraPair,
    params: VisibilityParams,
) -> AnchorTest:
    """Test each anchor in one frame: in front of the camera, in view, valid patch depth, not occluded.

    Args:
        anchors: (K, 3) aligned points to test.
        profile: (M, 3) aligned subsample of the object's cloud, used for its front depth along each line of sight.
        w2c: (4, 4) aligned frame to depth camera.
        depth_m: (H, W) depth of the frame, metres.
    Returns:
        AnchorTest. An anchor is occluded if the observed depth d < front - epsilon, where front is the nearest depth
        of the object's own points projecting within `front_radius_px` of the anchor (at most the anchor's depth); it
        is a mismatch if d > z + epsilon (the sensor sees past where the object should be). A passed anchor is on the
        surface when front - surface_m <= d <= z + surface_m.

    Why two tolerances: epsilon (0.4 m, the paper's) decides whether the frame sees the object at all and must
    absorb depth noise, pose drift and a rough preliminary cloud; a point prompt or a mask-support probe needs more,
    the object itself under the pixel. Where an anchor passes only because a touching occluder (a chair in front of
    the target chair, 0.3 m nearer) or the supporting surface behind a small object (an ottoman under a tissue box)
    lies within 0.4 m, a prompt there segments that other object; the ablation traced full-method losses to such
    prompts (docs/geometry.md, "Surface anchors").
    """
    w_d, h_d = camera.depth_size
    w_c, h_c = camera.color_size
    cam = transform_points(w2c, np.asarray(anchors, dtype=np.float64))
    z = cam[:, 2]
    behind = z <= params.min_depth_m
    uv_d, _ = project_points(cam, camera.K_depth)
    px_d, in_d = round_pixels_in_image(uv_d, w_d, h_d)
    cam_c = transform_points(camera.depth_to_color, cam)
    uv_c, z_c = project_points(cam_c, camera.K_color)
    _, in_c = round_pixels_in_image(uv_c, w_c, h_c, border=params.border_px)
    in_view = ~behind & in_d & in_c & (z_c > params.min_depth_m)
    observed = np.full(len(cam), np.nan)
    if in_view.any():
        observed[in_view] = patch_depth(depth_m, px_d[in_view], params.patch_px, params.min_patch_valid)
    front = _front_depth(profile, w2c, camera, uv_d, z, params)
    with np.errstate(invalid="ignore"):
        no_depth = in_view & ~np.isfinite(observed)
        occluded = in_view & ~no_depth & (observed < front - params.epsilon_m)
        mismatch = in_view & ~no_depth & ~occluded & (observed > z + params.epsilon_m)
    reason = np.full(len(cam), -1)
    for code, flag in enumerate((behind, ~behind & ~in_view, no_depth, occluded, mismatch)):
        reason[(reason < 0) & flag] = code
    passed = reason < 0
    on_surface = passed.copy()
    if params.surface_m is not None:
        with np.errstate(invalid="ignore"):
            on_surface &= (observed >= front - params.surface_m) & (observed <= z + params.surface_m)
    return AnchorTest(passed=passed, on_surface=on_surface, reason=reason, color_px=uv_c, observed_m=observed,
                      anchor_z=z)


def color_pixels(points: np.ndarray, w2c: np.ndarray, camera: CameraPair) -> np.ndarray:
    """(N, 2) colour pixels of (N, 3) aligned points through the depth camera `w2c` (nan behind the camera)."""
    cam = transform_points(camera.depth_to_color @ w2c, np.asarray(points, dtype=np.float64))
    return project_points(cam, camera.K_color)[0]


def _front_depth(
    profile: np.ndarray, w2c: np.ndarray, camera: CameraPair, uv_anchor: np.ndarray, z_anchor: np.ndarray,
    params: VisibilityParams,
) -> np.ndarray:
    """(K,) nearest object depth along each anchor's line of sight (never beyond the anchor itself)."""
    cam = transform_points(w2c, profile)
    keep = cam[:, 2] > params.min_depth_m
    if not keep.any():
        return z_anchor
    uv, zp = project_points(cam[keep], camera.K_depth)
    near = (np.abs(uv[None, :, :] - uv_anchor[:, None, :]) <= params.front_radius_px).all(axis=2)
    z_near = np.where(near, zp[None, :], np.inf).min(axis=1, initial=np.inf)
    return np.minimum(z_anchor, z_near)


def summarise(
    test: AnchorTest, min_fraction: float, centre_in_view: bool = True
) -> tuple[bool, float, VisibilityReason]:
    """(visible, score, reason) of one frame.

    Visible when the object's centre projects into the image (the reference's FoV test) and either the central
    anchor (index 0) passes or at least `min_fraction` of all anchors do: a large object half out of view still
    counts when its middle is seen.
    """
    score = float(test.passed.mean()) if len(test.passed) else 0.0
    if centre_in_view and test.passed.any() and (test.passed[0] or score >= min_fraction):
        return True, score, "visible"
    failed = test.reason[test.reason >= 0]
    reason: VisibilityReason = (REASONS[int(np.bincount(failed, minlength=len(REASONS)).argmax())] if failed.size
                                else "out_of_view")
    if not centre_in_view and reason != "behind_camera":
        reason = "out_of_view"
    return False, score, reason


#: Colour pixels an anchor may miss a mask by and still count as on it (pose error, mask boundary error).
MASK_SUPPORT_RADIUS_PX = 4


def mask_support(test: AnchorTest, mask: np.ndarray, radius_px: int = MASK_SUPPORT_RADIUS_PX) -> float | None:
    """Fraction of the on-surface anchors whose colour pixel lies on `mask` (within `radius_px`); None if none is.

    A box test cannot tell two touching chairs apart in an image where their boxes overlap; the mask can. A mask of
    the target holds most visible anchors of the target's cloud, a neighbour's mask few of them. Anchors where the
    sensor reads another surface (an occluder in front) are left out: a neighbour's mask covers exactly those.
    """
    px = test.color_px[test.on_surface]
    if len(px) == 0:
        return None
    hits = 0
    for u, v in np.rint(px).astype(np.int64):
        rows = slice(max(v - radius_px, 0), max(v + radius_px + 1, 0))
        hits += bool(mask[rows, max(u - radius_px, 0) : max(u + radius_px + 1, 0)].any())
    return hits / len(px)


def ordered_prompts(test: AnchorTest, centre_px: np.ndarray) -> np.ndarray:
    """(P, 2) colour pixels of the on-surface anchors, the one nearest `centre_px` (projected centroid) first."""
    px = test.color_px[test.on_surface]
    if len(px) == 0 or not np.isfinite(centre_px).all():
        return px
    return px[np.argsort(((px - centre_px) ** 2).sum(axis=1), kind="stable")]


def camera_features(geom: SceneGeometry, frames: list[int], direction_weight_m: float = 1.0) -> np.ndarray:
    """(F, 6) view descriptors: camera centre (aligned, metres) and viewing direction scaled by `direction_weight_m`."""
    mats = np.stack([geom.aligned_c2w(f) for f in frames]) if frames else np.zeros((0, 4, 4))
    return np.concatenate([mats[:, :3, 3], mats[:, :3, 2] * direction_weight_m], axis=1)


def rank_by_diversity(features: np.ndarray, scores: np.ndarray, covered: np.ndarray, cap: int) -> list[int]:
    """Greedy farthest-point order of the rows of `features`, at most `cap`, starting far from `covered`.

    Args:
        features: (F, D) descriptors of the candidate views.
        scores: (F,) visibility scores in [0, 1]; distances are weighted by (0.5 + 0.5 score) so well-seen views win
            among equally new ones, and the first pick without `covered` is the best-seen view.
        covered: (C, D) descriptors of views already collected.
    Returns:
        Row indices into `features`, in selection order.
    """
    n = len(features)
    if n == 0 or cap <= 0:
        return []
    weight = 0.5 + 0.5 * np.asarray(scores, dtype=np.float64)
    if len(covered):
        dist = np.sqrt(((features[:, None, :] - covered[None]) ** 2).sum(axis=2)).min(axis=1)
    else:
        dist = np.full(n, np.inf)
    chosen: list[int] = []
    taken = np.zeros(n, dtype=bool)
    for _ in range(min(cap, n)):
        gain = np.where(taken, -np.inf, np.where(np.isinf(dist), 1e9, dist) * weight)
        best = int(np.argmax(gain))
        chosen.append(best)
        taken[best] = True
        dist = np.minimum(dist, np.sqrt(((features - features[best]) ** 2).sum(axis=1)))
    return chosen


__all__ = [
    "MASK_SUPPORT_RADIUS_PX",
    "REASONS",
    "AnchorTest",
    "VisibilityParams",
    "box_centre",
    "camera_features",
    "check_anchors",
    "color_pixels",
    "mask_support",
    "ordered_prompts",
    "patch_depth",
    "rank_by_diversity",
    "sample_anchors",
    "summarise",
]
