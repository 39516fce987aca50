"""What one frame shows of each object: the perception that the segmenter and VLM simulators may use.

Everything here is computed from a single frame (its instance map, its camera) and the boxes of the objects
visible in it, so a simulator that perceives through `frame_views` knows nothing about frames it was not shown.

Visible fraction: the share of the object that this view would show if nothing hid it. Its projected 3D box
(convex hull of the 8 corners) bounds where it could appear; inside the image, pixels of *other* non-structural
objects nearer the camera hide it, and the part of the hull outside the image is cut by the border. The object's
own fill of the unhidden hull (a chair fills less of its box than a cabinet) carries over to the hidden parts:

    fill     = visible / (hull pixels inside the image - occluder pixels in the hull)
    fraction = visible / (visible + fill * (occluder pixels + hull pixels outside the image))

so a fully visible chair has fraction ~1 despite its sparse legs, and one half behind a table ~0.5.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import cv2
import numpy as np
from scipy import ndimage

from tab_schemas.groundtruth import GroundTruth, GTObject
from tab_schemas.scene import FrameRecord, SceneModel

#: Fewer pixels than this and an object is not perceived at all (the generator's `visible.json` threshold).
MIN_VIEW_PIXELS = 400


@dataclass(frozen=True)
class ObjectView:
    """One object as seen in one frame (colour-image pixels)."""

    object: GTObject
    pixels: int
    box_xyxy: tuple[float, float, float, float]
    fraction: float
    depth_m: float
    """Camera z of the object's box centre."""
    center_uv: tuple[float, float]
    """Image position of the visible pixels' centroid (left/right as the camera sees them)."""


def colour_intrinsics(scene: SceneModel, frame: FrameRecord) -> np.ndarray:
    k = frame.color_intrinsics or scene.color_intrinsics
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])


def world_to_colour_camera(scene: SceneModel, frame: FrameRecord) -> np.ndarray | None:
    """(4, 4) aligned frame -> colour camera; None for an unposed frame."""
    if frame.pose_c2w is None:
        return None
    raw_from_aligned = np.linalg.inv(np.asarray(scene.axis_alignment, dtype=np.float64))
    depth_from_raw = np.linalg.inv(np.asarray(frame.pose_c2w, dtype=np.float64))
    colour_from_depth = (np.eye(4) if scene.color_to_depth is None
                         else np.linalg.inv(np.asarray(scene.color_to_depth, dtype=np.float64)))
    return colour_from_depth @ depth_from_raw @ raw_from_aligned


def _corners(obj: GTObject) -> np.ndarray:
    c, h = np.asarray(obj.center), np.asarray(obj.size) / 2
    return np.array([c + h * np.array(s) for s in product((-1, 1), repeat=3)])


def _to_camera(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def _hull(K: np.ndarray, cam: np.ndarray) -> np.ndarray | None:
    """Convex hull (int32 pixel polygon) of the box corners in front of the camera; None if fewer than 3."""
    front = cam[cam[:, 2] > 0.05]
    if len(front) < 3:
        return None
    uv = (front @ K.T)[:, :2] / front[:, 2:3]
    uv = np.clip(uv, -1e5, 1e5)
    return cv2.convexHull(uv.astype(np.float32)).astype(np.int32)


def _fraction(labels: np.ndarray, obj: GTObject, visible: int, hull: np.ndarray | None, depth: float,
              occluder_depth: np.ndarray) -> float:
    """`occluder_depth`: per pixel, the camera depth of the solid object it shows (inf elsewhere)."""
    if hull is None:
        return 1.0
    h, w = labels.shape
    total = float(cv2.contourArea(hull.astype(np.float32)))
    x, y, bw, bh = cv2.boundingRect(hull)
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + bw, w), min(y + bh, h)
    if x1 <= x0 or y1 <= y0:
        return 1.0
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(canvas, hull - np.array([x0, y0], np.int32), 1)
    inside = canvas.view(bool)
    nearer = (occluder_depth[y0:y1, x0:x1] < depth) & (labels[y0:y1, x0:x1] != obj.id + 1)
    hull_in = float(np.count_nonzero(inside))
    occluders = float(np.count_nonzero(inside & nearer))
    outside = max(0.0, total - hull_in)
    fill = min(1.0, visible / max(1.0, hull_in - occluders))
    return float(min(1.0, visible / max(1.0, visible + fill * (occluders + outside))))


def frame_views(scene: SceneModel, frame: FrameRecord, gt: GroundTruth, instances: np.ndarray,
                min_pixels: int = MIN_VIEW_PIXELS) -> dict[int, ObjectView]:
    """{object id: view} of every object with at least `min_pixels` pixels in this frame's instance map."""
    labels = instances if instances.dtype.kind == "u" else instances.astype(np.int64)
    n = max(len(gt.objects), int(labels.max(initial=0))) + 1
    counts = np.bincount(labels.ravel(), minlength=n)
    by_id = {o.id: o for o in gt.objects}
    shown = [by_id[i - 1] for i in np.nonzero(counts >= min_pixels)[0] if i > 0 and (i - 1) in by_id]
    if not shown:
        return {}
    K = colour_intrinsics(scene, frame)
    T = world_to_colour_camera(scene, frame)
    depth = {o.id: float(_to_camera(T, np.asarray([o.center]))[0, 2]) if T is not None else 0.0 for o in shown}
    depth_of = np.full(n, np.inf)
    for o in shown:
        if not o.structural:
            depth_of[o.id + 1] = depth[o.id]
    occluder_depth = np.take(depth_of, labels) if T is not None else depth_of[:1]
    slices = ndimage.find_objects(labels)
    views: dict[int, ObjectView] = {}
    for obj in shown:
        sy, sx = slices[obj.id]
        mine = labels[sy, sx] == obj.id + 1
        # The label's bounding slices are its pixel box; the centroid from row and column counts (exact integers).
        box = (float(sx.start), float(sy.start), float(sx.stop), float(sy.stop))
        pixels = int(counts[obj.id + 1])
        cx = float(np.dot(np.count_nonzero(mine, axis=0), np.arange(sx.start, sx.stop))) / pixels
        cy = float(np.dot(np.count_nonzero(mine, axis=1), np.arange(sy.start, sy.stop))) / pixels
        hull = _hull(K, _to_camera(T, _corners(obj))) if T is not None else None
        fraction = _fraction(labels, obj, pixels, hull, depth[obj.id], occluder_depth)
        views[obj.id] = ObjectView(obj, pixels, box, round(fraction, 4), depth[obj.id], (cx, cy))
    return views


__all__ = ["MIN_VIEW_PIXELS", "ObjectView", "colour_intrinsics", "frame_views", "world_to_colour_camera"]
