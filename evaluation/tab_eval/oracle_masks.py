"""Oracle masks from ground-truth boxes: what a perfect segmenter would return, optionally with boundary spill.

A test double of the segmenter for the geometry benchmark, the snap evaluation and the real-scan tests (the
authors' `oracle_recon.py` protocol, docs/reference-code.md#fusion-check); it lives outside the geometry service,
which never sees ground truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from tab_eval.real_scan import Box
from tab_geometry.scene_geometry import CameraPair
from tab_geometry.service import GeometryService
from tab_schemas.geometry import MaskedFrame


def box_masks(
    depth_m: np.ndarray,
    camera: CameraPair,
    aligned_c2w: np.ndarray,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]],
    min_z: float | None = 0.03,
    dilate_px: int = 0,
) -> list[np.ndarray]:
    """(H_c, W_c) uint8 0/255 masks of the colour pixels whose depth pixel back-projects inside each aligned box.

    Args:
        depth_m: (H_d, W_d) depth in metres.
        boxes: (min (3,), max (3,)) aligned-frame corners per box; the frame is back-projected once for all.
        min_z: drop points at or below this aligned height (the floor slab inside boxes of floor-standing objects).
        dilate_px: dilate the (5x5-closed) mask by a disc of this radius, imitating a segmenter's spill.
    Each colour pixel takes the depth pixel K_depth K_color^-1 [u, v, 1] (rounded): identity extrinsics assumed.
    """
    T = aligned_c2w.astype(np.float32)
    p = camera.rays * depth_m[..., None] @ T[:3, :3].T + T[:3, 3]
    valid = depth_m > 0
    if min_z is not None:
        valid &= p[..., 2] > min_z
    w_c, h_c = camera.color_size
    w_d, h_d = camera.depth_size
    M = camera.K_depth @ np.linalg.inv(camera.K_color)
    ud = np.clip(np.rint(M[0, 0] * np.arange(w_c) + M[0, 2]), 0, w_d - 1).astype(np.int64)
    vd = np.clip(np.rint(M[1, 1] * np.arange(h_c) + M[1, 2]), 0, h_d - 1).astype(np.int64)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
    masks = []
    for lo, hi in boxes:
        inside = valid & np.all((p >= lo) & (p <= hi), axis=-1)
        mask = inside[vd[:, None], ud[None, :]].astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        if dilate_px > 0:
            mask = cv2.dilate(mask, disc)
        masks.append(mask * 255)
    return masks


def write_oracle_masks(
    root: Path, svc: GeometryService, scene_id: str, boxes: dict[int, Box], dilate_px: int,
    min_pixels: int = 800,
) -> dict[int, list[MaskedFrame]]:
    """Write oracle masks (dilated by `dilate_px`) of each box in every frame where it covers `min_pixels` pixels."""
    scene, geom = svc.scene(scene_id)
    out: dict[int, list[MaskedFrame]] = {oid: [] for oid in boxes}
    for f in scene.valid_frames:
        depth = svc.depth_m(scene, f)
        camera, c2w = geom.camera(f.index), geom.aligned_c2w(f.index)
        masks = box_masks(depth, camera, c2w, list(boxes.values()), dilate_px=dilate_px)
        for oid, mask in zip(boxes, masks, strict=True):
            if np.count_nonzero(mask) < min_pixels:
                continue
            ref = f"oracle/{scene_id}/{oid}/{f.index:05d}.png"
            (root / ref).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / ref), mask)
            out[oid].append(MaskedFrame(frame=f.index, mask=ref))
    return out


__all__ = ["box_masks", "write_oracle_masks"]
