"""`python -m tab_eval.bench_vision`: frames per second per backend through the service layer, and the cache's effect.

Runs on a generated 1280x960 rectangle scene (tab_sim.mini_scene) with the oracle simulator and the tiny
random models, so the figures measure our overhead around a model (decoding, batching, post-processing, mask
PNG encoding, cache I/O), not a real model's speed. The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from tab_schemas.vision import DetectRequest, PointPrompt, SegmentPointsRequest, SegmentRequest
from tab_sim.checkpoints import save_vision_checkpoints
from tab_sim.mini_scene import LAYOUT, build_mini_scene
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.service import VisionService

SCENE = "bench0000_00"
SCALE = 4


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _point_request(backend: str, frames: int, per_frame: int = 1) -> SegmentPointsRequest:
    """One prompt per frame on an object's centre, plus `per_frame - 1` more at other pixels of that frame."""
    prompts = []
    for i in range(frames):
        x1, y1, x2, y2 = LAYOUT[i % len(LAYOUT)][4 if i % 3 == 2 else 0]
        cx, cy = (x1 + x2) / 2 * SCALE, (y1 + y2) / 2 * SCALE
        prompts.extend(PointPrompt(frame=i, points=[[cx + 16 * k, cy]]) for k in range(per_frame))
    return SegmentPointsRequest(scene_id=SCENE, prompts=prompts, backend=backend, use_cache=False)


def run(frames: int, model_frames: int, batch_size: int, root: Path) -> dict[str, object]:
    build_mini_scene(root, SCENE, frames=frames, scale=SCALE)
    tiny = {k: str(v) for k, v in save_vision_checkpoints(root / "models").items()}
    settings = Settings(TAB_DATA_DIR=root, backends=["oracle", *tiny], device="auto", batch_size=batch_size,
                        sam3_model=tiny["sam3"], sam3_tracker_model=tiny["sam3_tracker"], sam_model=tiny["sam"],
                        groundingdino_model=tiny["groundingdino"], local_files_only=True)
    registry = BackendRegistry(settings)
    registry.load()
    service = VisionService(root, registry, batch_size=batch_size)
    all_frames, few = list(range(frames)), list(range(model_frames))
    fps: dict[str, float] = {}

    seg = SegmentRequest(scene_id=SCENE, frames=all_frames, prompt="chair", backend="oracle", use_cache=False)
    fps["oracle"] = frames / _timed(lambda: service.segment(seg))
    fps["oracle_points"] = frames / _timed(lambda: service.segment_points(_point_request("oracle", frames)))
    for name in ("sam3_tracker", "sam"):
        fps[name] = model_frames / _timed(lambda n=name: service.segment_points(_point_request(n, model_frames)))
    # prompts share their frame's encoder pass, so three prompts per frame cost little more than one
    fps["sam3_tracker_3_prompts"] = model_frames / _timed(
        lambda: service.segment_points(_point_request("sam3_tracker", model_frames, per_frame=3)))
    sam3 = SegmentRequest(scene_id=SCENE, frames=few, prompt="chair", threshold=0.0, backend="sam3", use_cache=False)
    fps["sam3"] = model_frames / _timed(lambda: service.segment(sam3))
    gd = DetectRequest(scene_id=SCENE, frames=few, prompt="chair", threshold=0.0, backend="groundingdino",
                       use_cache=False)
    fps["groundingdino"] = model_frames / _timed(lambda: service.detect(gd))

    cached = SegmentRequest(scene_id=SCENE, frames=few, prompt="red chair", threshold=0.0, backend="sam3")
    first = _timed(lambda: service.segment(cached))
    repeat = _timed(lambda: service.segment(cached))
    placement = registry.states["sam3"].backend
    return {
        "frames_per_s": {k: round(v, 2) for k, v in fps.items()},
        "cache_speedup": round(first / repeat, 1),
        "cache_first_s": round(first, 4),
        "cache_repeat_s": round(repeat, 4),
        "frames": frames,
        "model_frames": model_frames,
        "batch_size": batch_size,
        "image_size": [320 * SCALE, 240 * SCALE],
        "device": getattr(placement, "device", "cpu"),
        "dtype": getattr(placement, "dtype", "float32"),
        "models": "tiny random (overhead only; not real model speed)",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=60, help="frames for the oracle simulator")
    parser.add_argument("--model-frames", type=int, default=16, help="frames for each tiny model")
    parser.add_argument("--batch-size", type=int, default=8)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="tab-vision-bench-") as tmp:
        result = run(args.frames, args.model_frames, args.batch_size, Path(tmp))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
