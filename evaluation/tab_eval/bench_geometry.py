"""`python -m tab_eval.bench_geometry`: time the service's reconstruct and centroid-complete; last stdout line is JSON.

Uses the real scan in ../shared/data when present (`tab_eval.real_scan`; oracle masks of the ottoman from its
ground-truth box, dilated by 8 px), else (or with `--synthetic`) a 300-frame clean synthetic scene from
tab_sim.generate (generated first, a few minutes) and its most-seen object. Timings are of `GeometryService`
methods, as the routes run them. Keys say whether the depth cache was cold (first decode of each frame) or warm.
"""

from __future__ import annotations

import json
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from tab_eval.metrics import iou_3d
from tab_eval.oracle_masks import write_oracle_masks
from tab_eval.real_scan import SCENE, SHARED_DATA, Box, gt_boxes, register_in_place
from tab_geometry.service import GeometryService
from tab_scenes.groundtruth import load_ground_truth
from tab_scenes.readers import read_scene
from tab_scenes.store import save_scene
from tab_schemas.geometry import (
    BBoxRequest,
    CentroidCompleteRequest,
    MaskedFrame,
    ReconstructOptions,
    ReconstructRequest,
)
from tab_sim.generate import generate_scene

T = TypeVar("T")
R = TypeVar("R")
OBJECTS = (8, 9, 10, 11, 28)
SYNTH_SCENE, SYNTH_SEED, SYNTH_FRAMES = "bench_synth", 5, 300
OPTION_SETS: dict[str, dict[str, object]] = {
    "reference": {
        "contact_erode_px": 0, "drop_depth_edges": False, "consistency_min_fraction": None, "sor_confirm_views": None,
        "sor_std_ratio": 1.5, "sor_voxel_m": None, "dbscan_keep_fraction": None, "smooth_thickness_factor": None,
    },
    "b3_previous_default": {"contact_erode_px": 0, "sor_confirm_views": None, "smooth_thickness_factor": None},
    "default_without_contact_erosion": {"contact_erode_px": 0},
    "default_without_confirmation": {"sor_confirm_views": None},
    "default_without_smoothing": {"smooth_thickness_factor": None},
    "default_without_vote": {"consistency_min_fraction": None},
    "default_erode2": {"erode_px": 2, "contact_erode_px": 0},
    "default": {},
}


def _register_synthetic(root: Path) -> dict[int, Box]:
    """Generate and register a 300-frame clean synthetic scene; its non-structural objects' boxes."""
    folder = generate_scene(root / "scenes", SYNTH_SCENE, seed=SYNTH_SEED, num_frames=SYNTH_FRAMES)
    scene = read_scene(root, folder.relative_to(root).as_posix(), scene_id=SYNTH_SCENE)
    save_scene(root, scene)
    objs = [o for o in load_ground_truth(root, scene).objects if not o.structural]
    return {o.id: (np.array(o.center) - np.array(o.size) / 2, np.array(o.center) + np.array(o.size) / 2) for o in objs}


def _timed(fn: Callable[[R], T], arg: R) -> tuple[T, float]:
    t = time.perf_counter()
    out = fn(arg)
    return out, time.perf_counter() - t


def run(root: Path, real: bool) -> dict[str, object]:
    """Time the operations on the real scan (the ottoman, object 11) or, without it, a synthetic scene's most-seen
    object; on the real scan also compare the option sets' IoU."""
    if real:
        register_in_place(root)
        scene_id = SCENE
        boxes = {oid: box for oid, box in gt_boxes().items() if oid in OBJECTS}
    else:
        scene_id = SYNTH_SCENE
        boxes = _register_synthetic(root)
    masks = write_oracle_masks(root, GeometryService(root, depth_cache_frames=0), scene_id, boxes, dilate_px=8)
    target = 11 if real else max(masks, key=lambda oid: len(masks[oid]))
    result: dict[str, object] = {"scene": scene_id, "mask_spill_px": 8, "target": target}
    frames = masks[target]
    result["target_frames"] = len(frames)
    for n in (32, 64):
        svc = GeometryService(root)
        req = ReconstructRequest(scene_id=scene_id, frames=frames[:n], out=f"bench/r{n}.ply")
        resp, cold = _timed(svc.reconstruct, req)
        _, warm = _timed(svc.reconstruct, req)
        result[f"reconstruct_{n}_s"] = round(cold, 3)
        result[f"reconstruct_{n}_cold_depth_s"] = round(cold, 3)
        result[f"reconstruct_{n}_warm_depth_s"] = round(warm, 3)
        result[f"reconstruct_{n}_stages_ms"] = resp.stats.timings_ms
    svc = GeometryService(root)
    cc = CentroidCompleteRequest(scene_id=scene_id, cloud="bench/r64.ply")
    resp, cold = _timed(svc.centroid_complete, cc)
    _, warm = _timed(svc.centroid_complete, cc)
    result["centroid_complete_300_cold_depth_s"] = round(cold, 3)
    result["centroid_complete_300_warm_depth_s"] = round(warm, 3)
    result["centroid_complete_300_s"] = round(warm, 3)
    result["centroid_complete_frames"] = len(resp.frames)
    result["centroid_complete_visible"] = sum(f.visible for f in resp.frames)
    if real:
        result["robustness_iou_dilate8"] = _option_ious(svc, masks, boxes)
    result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return result


def _option_ious(
    svc: GeometryService, masks: dict[int, list[MaskedFrame]], boxes: dict[int, Box]
) -> dict[str, dict[str, float]]:
    """IoU per real-scan object and option set, from the 8 px spilled oracle masks."""
    ious: dict[str, dict[str, float]] = {}
    for name, opts in OPTION_SETS.items():
        per = {}
        for oid in OBJECTS:
            out = f"bench/{name}_{oid}.ply"
            svc.reconstruct(
                ReconstructRequest(scene_id=SCENE, frames=masks[oid], options=ReconstructOptions(**opts), out=out)
            )
            bb = svc.bbox(BBoxRequest(cloud=out))
            lo, hi = boxes[oid]
            per[str(oid)] = round(iou_3d(bb.aabb.as_list(), [*(lo + hi) / 2, *(hi - lo)]), 3) if bb.aabb else 0.0
        per["mean"] = round(float(np.mean([per[str(o)] for o in OBJECTS])), 3)
        ious[name] = per
    return ious


def main() -> None:
    real = (SHARED_DATA / "scannet-frames" / SCENE).is_dir() and "--synthetic" not in sys.argv
    with tempfile.TemporaryDirectory(prefix="tab-geometry-bench-") as tmp:
        result = run(Path(tmp), real)
    sys.stdout.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
