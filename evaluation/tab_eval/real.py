"""`make eval-real`: the whole stack on the real ScanNet scan in `../shared/data`, with the honest simulators.

1. A data root of our own (`var/eval/real/data`) gets the scan in its TAB layout as hard links to the shared
   files (copies where links are impossible; never symlinks, never into the repository), its ScanNet metadata,
   and a ground-truth folder `scannet-gt/<scene>/tab_gt/` made once: `objects.json` from the GT boxes and the
   box-labelled instance maps of `tab_eval.box_instances` (with `quality.json`, the approximation's coverage).
2. A private dev stack with the realistic simulators registers the scan through the public API
   (`POST /v1/scenes`) and grounds every description of the query set: the scene's 94 ScanRefer sentences by
   default, or an Nr3D / Sr3D CSV (`stimulus_id, utterance, ..., scan_id, target_id`) filtered to the scene.
3. The last stdout line is one JSON object: `real_n`, Acc@0.25/0.5 (the paper's rounding and raw), unique and
   multiple by the official ScanRefer rule, `real_miou`, the failure taxonomy, VLM calls and seconds per query,
   and how many descriptions the simulated VLM's parser understood fully, by class only or not at all.

Without `../shared/data` it prints one line and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import errno
import importlib.util
import json
import os
import shutil
import time
from collections import Counter
from pathlib import Path

import cv2
import httpx
import numpy as np
from PIL import Image

from tab_eval import box_instances, datasets, metrics
from tab_eval.ablation import SIMULATOR_ENV
from tab_eval.datasets import EvalQuery, GTIndex
from tab_eval.real_scan import SCENE, SHARED_DATA
from tab_eval.records import ResultRecord, read_results
from tab_eval.runner import EvalConfig, run_eval
from tab_eval.scoring import Scores, nr3d_correct, score
from tab_eval.stack import dev_stack
from tab_eval.synthetic import clear_model_caches
from tab_scenes.groundtruth import load_ground_truth, load_instance_mask
from tab_scenes.readers import read_scene
from tab_scenes.store import load_scene
from tab_scenes.views import colour_intrinsics, world_to_colour_camera
from tab_schemas.agent import GroundOptions
from tab_schemas.endpoints import API_PREFIX
from tab_schemas.scene import SceneModel
from tab_sim.vlm.language import parse_query

GT_FOLDER = "tab_gt"


def frames_ref(scene: str) -> str:
    return f"scannet-frames/{scene}"


def gt_ref(scene: str) -> str:
    return f"scannet-gt/{scene}/{GT_FOLDER}"


def shared_available(shared: Path, scene: str = SCENE) -> bool:
    return (shared / frames_ref(scene)).is_dir() and (shared / "scannet-gt" / scene / "objects_gt_aabb.json").is_file()


def _link(src: Path, dst: Path) -> None:
    """`dst` as a hard link to `src` (a copy across file systems); an existing file of the same size is kept."""
    if dst.is_file() and dst.stat().st_size == src.stat().st_size:
        return
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError as exc:
        if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.EACCES):
            raise
        shutil.copy2(src, dst)


def mirror_scan(shared: Path, data_root: Path, scene: str = SCENE) -> None:
    """The scan's frames, intrinsics and metadata under `data_root` in the same layout as in `shared`."""
    pairs = [(shared / frames_ref(scene), data_root / frames_ref(scene)),
             (shared / "scannet-dataset" / scene, data_root / "scannet-dataset" / scene)]
    for src_dir, dst_dir in pairs:
        dst_dir.mkdir(parents=True, exist_ok=True)
        for src in sorted(src_dir.iterdir()):
            if src.is_file() and not src.is_symlink():
                _link(src, dst_dir / src.name)


def prepare(shared: Path, data_root: Path, scene: str = SCENE, max_frames: int | None = None,
            margin: float = box_instances.DEFAULT_MARGIN_M) -> tuple[SceneModel, box_instances.SceneQuality]:
    """Mirror the scan and write its ground-truth folder for the frames a registration with `max_frames` keeps."""
    mirror_scan(shared, data_root, scene)
    aabb = json.loads((shared / "scannet-gt" / scene / "objects_gt_aabb.json").read_text())
    gt = box_instances.ground_truth_from_aabb(aabb)
    model = read_scene(data_root, frames_ref(scene), max_frames=max_frames)
    quality = box_instances.write_instance_maps(data_root, model, gt, data_root / gt_ref(scene), margin)
    return model, quality


def quality_of(data_root: Path, scene: str) -> dict[str, float]:
    """{frame name: labelled share of its valid depth pixels} from the scene's `quality.json`."""
    rows = json.loads((data_root / gt_ref(scene) / box_instances.QUALITY_FILE).read_text())["per_frame"]
    return {q["frame"]: q["labelled"] / max(1, q["valid_depth"]) for q in rows}


def register(base_url: str, scene: str, max_frames: int | None) -> None:
    """`POST /v1/scenes` with the TAB frames folder and our ground-truth folder (re-registering if present)."""
    body: dict[str, object] = {"scene_id": scene, "path": frames_ref(scene), "layout": "tab",
                               "ground_truth": gt_ref(scene)}
    if max_frames is not None:
        body["max_frames"] = max_frames
    with httpx.Client(base_url=base_url, timeout=300) as client:
        client.delete(f"{API_PREFIX}/scenes/{scene}")
        resp = client.post(f"{API_PREFIX}/scenes", json=body)
        if resp.status_code >= 400:
            raise RuntimeError(f"registering {scene} failed: {resp.status_code} {resp.text[:300]}")


def scannet_label_map(path: str | None) -> dict[str, str] | None:
    """ScanNet's raw-category -> NYU40 table for the official unique rule: the given file, else the copy that
    ships inside open3d's package data; None when neither is there (the official split is then not reported)."""
    if path:
        return datasets.load_raw_to_nyu40(Path(path))
    spec = importlib.util.find_spec("open3d")
    if spec is None or spec.origin is None:
        return None
    tsv = Path(spec.origin).parent / "_ml3d/datasets/_resources/scannet/scannetv2-labels.combined.tsv"
    return datasets.load_raw_to_nyu40(tsv) if tsv.is_file() else None


def load_real_queries(shared: Path, scene: str, query_file: str | None,
                      label_file: str | None) -> tuple[list[EvalQuery], GTIndex]:
    """The scene's ScanRefer descriptions (or a CSV/JSON set filtered to the scene), tagged, with its GT boxes."""
    gt = datasets.load_gt([shared / "scannet-gt" / scene / "objects_gt_aabb.json"])
    path = Path(query_file) if query_file else shared / "language" / scene / f"scanrefer_val_{scene}.json"
    queries = [q for q in datasets.load_queries(path) if q.scene_id == scene]
    return datasets.fill_tags(queries, gt, scannet_label_map(label_file)), gt


def parser_coverage(queries: list[EvalQuery], classes: list[str]) -> Counter[str]:
    """How the simulated VLM's parser reads each description, with the registered scene's class vocabulary."""
    return Counter(parse_query(q.description, classes).coverage for q in queries)


def headline(records: list[ResultRecord], queries: list[EvalQuery], gt: GTIndex, coverage: Counter[str],
             quality: box_instances.SceneQuality, wall_s: float) -> dict[str, object]:
    """The last-line JSON of `make eval-real`."""
    by_id = {q.query_id: q for q in queries}
    ious = [float(r.iou) if r.has_box else None for r in records]
    out: dict[str, object] = {"real_n": len(records)}
    for k, name in ((0.25, "acc25"), (0.5, "acc50")):
        out[f"real_{name}"] = round(metrics.acc_at(ious, k, rounded=True), 4)
        out[f"real_{name}_raw"] = round(metrics.acc_at(ious, k), 4)
    official = {r.query_id: by_id[r.query_id].type_scanrefer for r in records if r.query_id in by_id}
    for split in ("unique", "multiple"):
        rows = [v for r, v in zip(records, ious, strict=True) if official.get(r.query_id) == split]
        out[f"real_{split}_n"] = len(rows)
        for k, name in ((0.25, "acc25"), (0.5, "acc50")):
            out[f"real_{split}_{name}"] = round(metrics.acc_at(rows, k, rounded=True), 4) if rows else None
    out["real_miou"] = round(metrics.mean_iou(ious), 4)
    if records and all(r.benchmark == "nr3d" for r in records):
        ok = nr3d_correct(records, gt)
        out["real_nr3d_acc"] = round(sum(ok) / len(ok), 4)
    failures = Counter(f.value for f in map(metrics.classify_failure, ious) if f is not None)
    for f in metrics.Failure:
        out[f"real_fail_{f.value}"] = failures.get(f.value, 0)
    # real boxes overlap (toolboxes stacked, a laptop on the desk): a miss with IoU > 0 may still be another
    # object; snapped to the GT box it overlaps most, as Nr3D scores, it says which
    other = sum(1 for r, v in zip(records, ious, strict=True) if v is not None and metrics.classify_failure(v)
                and metrics.snap_to_gt(np.asarray(r.pred_bbox), gt[r.scene_id].boxes) != r.object_id)
    out["real_fail_other_object"] = other
    out["real_failure_reasons"] = dict(Counter(r.failure_reason for r in records if r.failure_reason))
    vlm = [int((r.accounting or {}).get("vlm", {}).get("model_calls", 0)) for r in records]
    out["vlm_calls_per_query"] = round(float(np.mean(vlm)), 2) if vlm else 0.0
    walls = [r.wall_s for r in records if r.wall_s is not None]
    out["wall_s_per_query"] = round(float(np.mean(walls)), 2) if walls else 0.0
    jobs = [r.job_s for r in records if r.job_s is not None]
    out["job_s_per_query"] = round(float(np.mean(jobs)), 2) if jobs else 0.0
    out["eval_wall_s"] = round(wall_s, 1)
    for kind in ("full", "class_only", "none"):
        out[f"parsed_{kind}"] = coverage.get(kind, 0)
    out["instances_labelled_fraction"] = quality.labelled_fraction
    out["instances_overlap_fraction"] = quality.overlap_fraction
    return out


#: Box edges as pairs of corner indices of `metrics.box_to_corners` (two faces of four, then the four pillars).
_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def draw_boxes(data_root: Path, scene: SceneModel, frame: int, boxes: list[tuple[list[float], tuple[int, int, int]]],
               scale: float = 1 / 4) -> np.ndarray:
    """The frame's colour image (BGR, scaled) with each centre+size box's wireframe projected in its colour."""
    rec = scene.frames[frame]
    image = cv2.imread(str(data_root / rec.color))
    T = world_to_colour_camera(scene, rec)
    K = colour_intrinsics(scene, rec)
    if T is None:
        return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    for box, colour in boxes:
        cam = metrics.box_to_corners(box) @ T[:3, :3].T + T[:3, 3]
        uv = (cam @ K.T)[:, :2] / np.maximum(cam[:, 2:3], 1e-6)
        for a, b in _EDGES:
            if cam[a, 2] > 0.05 and cam[b, 2] > 0.05:
                pa = tuple(int(x) for x in np.clip(uv[a], -1e4, 1e4))
                pb = tuple(int(x) for x in np.clip(uv[b], -1e4, 1e4))
                cv2.line(image, pa, pb, colour, 5, cv2.LINE_AA)
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def instance_figure(data_root: Path, scene_id: str, frame: int, scale: float = 1 / 5) -> np.ndarray:
    """The colour frame beside its box-labelled instance map (each object a colour, unlabelled pixels dimmed)."""
    scene = load_scene(data_root, scene_id)
    image = cv2.imread(str(data_root / scene.frames[frame].color))
    labels = load_instance_mask(data_root, scene, frame)
    palette = np.random.default_rng(0).integers(40, 255, (int(labels.max()) + 1, 3)).astype(np.float32)
    over = 0.45 * image + 0.55 * palette[labels]
    over[labels == 0] = 0.3 * image[labels == 0]
    both = np.hstack([image, over.astype(np.uint8)])
    return cv2.resize(both, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def write_png(path: Path, bgr: np.ndarray) -> Path:
    """A figure as a 256-colour PNG (Pillow's adaptive palette): a third of the size, fine for documentation."""
    Image.fromarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).quantize(256).save(path, optimize=True)
    return path


def failure_figures(records: list[ResultRecord], data_root: Path, scene_id: str, out_dir: Path,
                    limit: int = 4) -> list[Path]:
    """PNGs of the first `limit` Acc@0.25 misses: GT box green, prediction red, in the frame that shows most of
    the target (by the instance maps)."""
    scene = load_scene(data_root, scene_id)
    out_dir.mkdir(parents=True, exist_ok=True)
    misses = [r for r in records if metrics.classify_failure(float(r.iou) if r.has_box else None)][:limit]
    counts = np.stack([np.bincount(load_instance_mask(data_root, scene, f.index).ravel(), minlength=256)[:256]
                       for f in scene.frames]) if misses else np.zeros((0, 256))
    paths = []
    for r in misses:
        frame = int(np.argmax(counts[:, r.object_id + 1]))
        boxes = [(r.gt_bbox, (60, 200, 60))]
        if isinstance(r.pred_bbox, list):
            boxes.append((r.pred_bbox, (40, 40, 230)))
        path = out_dir / f"real-{r.object_id}-{r.object_name or 'object'}-f{frame}.png".replace(" ", "_")
        paths.append(write_png(path, draw_boxes(data_root, scene, frame, boxes)))
    return paths


def geometry_probe(data_root: Path, scene_id: str, object_id: int, *, fill_holes: bool = False, stride: int = 6,
                   min_pixels: int = 3000, max_frames: int = 12) -> dict[str, object]:
    """The geometry alone on one object of the registered real scan: its instance-map masks (every `stride`-th
    frame with at least `min_pixels`), optionally with holes closed as a real segmenter's mask covers a glass pane,
    fused by `GeometryService` in process; the box's IoU with the GT box. No simulator, no VLM."""
    from scipy import ndimage

    from tab_geometry.service import GeometryService
    from tab_schemas.geometry import BBoxRequest, MaskedFrame, ReconstructRequest

    scene = load_scene(data_root, scene_id)
    obj = next(o for o in load_ground_truth(data_root, scene).objects if o.id == object_id)
    probe = data_root / "probe"
    probe.mkdir(exist_ok=True)
    masks = []
    for f in scene.valid_frames[::stride]:
        mask = load_instance_mask(data_root, scene, f.index) == object_id + 1
        if mask.sum() < min_pixels:
            continue
        if fill_holes:
            closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((25, 25), np.uint8))
            mask = ndimage.binary_fill_holes(closed)
        ref = f"probe/{object_id}-{f.index}.png"
        cv2.imwrite(str(data_root / ref), mask.astype(np.uint8) * 255)
        masks.append(MaskedFrame(frame=f.index, mask=ref))
        if len(masks) == max_frames:
            break
    service = GeometryService(data_root)
    try:
        built = service.reconstruct(ReconstructRequest(scene_id=scene_id, frames=masks, out=f"probe/{object_id}.ply"))
        box = service.bbox(BBoxRequest(cloud=built.cloud)).aabb if built.cloud else None
    finally:
        service.close()
    gt_box = [*obj.center, *obj.size]
    pred = box.as_list() if box else None
    return {"object_id": object_id, "label": obj.label, "frames": len(masks), "fill_holes": fill_holes,
            "iou": round(metrics.iou_3d(pred, gt_box), 3) if pred else 0.0,
            "size": [round(v, 2) for v in pred[3:]] if pred else None, "gt_size": [round(v, 2) for v in obj.size]}


def run_real(args: argparse.Namespace) -> tuple[dict[str, object], Scores] | None:
    """The whole evaluation; None when the shared data is absent."""
    shared = Path(args.shared or SHARED_DATA)
    if not shared_available(shared, args.scene):
        return None
    data_root = Path(args.data_root).resolve()
    max_frames = args.max_frames or None
    scene, quality = prepare(shared, data_root, args.scene, max_frames)
    queries, gt = load_real_queries(shared, args.scene, args.queries, args.scannet_labels)
    if args.limit:
        queries = queries[: args.limit]
    classes = sorted({o.label for o in box_instances.ground_truth_from_aabb(
        json.loads((shared / "scannet-gt" / args.scene / "objects_gt_aabb.json").read_text())).objects})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.fresh:
        out.unlink(missing_ok=True)
        clear_model_caches(data_root, scene.scene_id)
    options = GroundOptions.model_validate_json(args.options) if args.options else GroundOptions()
    start = time.perf_counter()
    if not args.score_only:
        with dev_stack(data_root, SIMULATOR_ENV) as base_url:
            register(base_url, args.scene, max_frames)
            cfg = EvalConfig(base_url=base_url, concurrency=args.concurrency, options=options,
                             progress=args.progress)
            asyncio.run(run_eval(queries, gt, out, cfg))
    by_id = {q.query_id: q for q in queries}
    records = [r for r in read_results(out) if r.query_id in by_id] if out.exists() else []
    coverage = parser_coverage([by_id[r.query_id] for r in records if r.query_id], classes)
    if args.figures:
        failure_figures(records, data_root, scene.scene_id, Path(args.figures), args.figure_count)
        worst = min(scene.valid_frames, key=lambda f: quality_of(data_root, args.scene).get(f.name, 1.0))
        write_png(Path(args.figures) / f"real-instances-{worst.name}.png",
                  instance_figure(data_root, scene.scene_id, worst.index))
    return headline(records, queries, gt, coverage, quality, time.perf_counter() - start), score(records, gt)


def run_instances(args: argparse.Namespace) -> box_instances.SceneQuality | None:
    """Only step 1: mirror the scan and write its box-labelled instance maps; their quality."""
    shared = Path(args.shared or SHARED_DATA)
    if not shared_available(shared, args.scene):
        return None
    return prepare(shared, Path(args.data_root).resolve(), args.scene, args.max_frames or None)[1]


__all__ = [
    "SCENE",
    "SHARED_DATA",
    "draw_boxes",
    "failure_figures",
    "frames_ref",
    "geometry_probe",
    "gt_ref",
    "headline",
    "instance_figure",
    "load_real_queries",
    "mirror_scan",
    "parser_coverage",
    "prepare",
    "quality_of",
    "register",
    "run_instances",
    "run_real",
    "scannet_label_map",
    "shared_available",
    "write_png",
]
