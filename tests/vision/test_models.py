"""The real transformers code paths with tiny random models loaded through the production loader.

Random weights make the outputs meaningless, so end-to-end runs check shapes and types; the post-processing
(score = class x presence, threshold, binarisation at 0.5, de-duplication) is checked on crafted logits.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from transformers.models.grounding_dino.modeling_grounding_dino import GroundingDinoObjectDetectionOutput
from transformers.models.sam.modeling_sam import SamImageSegmentationOutput
from transformers.models.sam3.modeling_sam3 import Sam3ImageSegmentationOutput

from tab_scenes.store import load_scene
from tab_schemas.vision import PointPrompt, SegmentPointsRequest
from tab_sim.mini_scene import MINI_ID
from tab_vision.backends.base import FrameInput, PointQuery
from tab_vision.backends.hf import GroundingDinoBackend, Sam3TextBackend, SamBackend
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.service import VisionService
from tests.vision.conftest import AppFactory

H, W = 240, 320


def _frames(root: Path) -> list[FrameInput]:
    scene = load_scene(root, MINI_ID)
    return [FrameInput(root, scene, scene.frames[0]), FrameInput(root, scene, scene.frames[1])]


def test_one_sam3_folder_serves_both_sam3_backends_with_their_own_processors(
    tiny_registry: BackendRegistry, tiny_settings: Settings
) -> None:
    folder = Path(tiny_settings.sam3_model)
    assert tiny_settings.sam3_tracker_model == str(folder)
    config = json.loads((folder / "config.json").read_text())
    assert (config["model_type"], config["architectures"]) == ("sam3_video", ["Sam3VideoModel"])
    assert json.loads((folder / "processor_config.json").read_text())["processor_class"] == "Sam3Processor"
    text, tracker = tiny_registry.states["sam3"].backend, tiny_registry.states["sam3_tracker"].backend
    assert (type(text.model).__name__, type(text.processor).__name__) == ("Sam3Model", "Sam3Processor")
    assert (type(tracker.model).__name__, type(tracker.processor).__name__) == (
        "Sam3TrackerModel", "Sam3TrackerProcessor")
    # both heads hold the checkpoint's weights (the shared ViT under detector_model., the tracker's own under
    # tracker_model. and tracker_neck.), none randomly initialised at load
    weights = load_file(folder / "model.safetensors")
    assert torch.equal(tracker.model.vision_encoder.backbone.embeddings.patch_embeddings.projection.weight,
                       weights["detector_model.vision_encoder.backbone.embeddings.patch_embeddings.projection.weight"])
    assert torch.equal(tracker.model.mask_decoder.iou_token.weight,
                       weights["tracker_model.mask_decoder.iou_token.weight"])
    assert torch.equal(tracker.model.vision_encoder.neck.fpn_layers[0].proj1.weight,
                       weights["tracker_neck.fpn_layers.0.proj1.weight"])
    assert torch.equal(text.model.vision_encoder.neck.fpn_layers[0].proj1.weight,
                       weights["detector_model.vision_encoder.neck.fpn_layers.0.proj1.weight"])


def test_tracker_point_prompts_reach_the_model_and_change_the_mask(
    tiny_registry: BackendRegistry, mini_root: Path
) -> None:
    tracker = tiny_registry.pointer("sam3_tracker")
    frame = _frames(mini_root)[0]
    seen: list[dict[str, torch.Tensor]] = []

    def record(_module: object, _args: object, kwargs: dict[str, object]) -> None:
        seen.append({k: v.clone() for k, v in kwargs.items() if k.startswith("input_") and v is not None})

    hook = tracker.model.register_forward_pre_hook(record, with_kwargs=True)
    try:
        left, right = (tracker.segment_points([frame], [PointQuery(points=[p], labels=[1])])[0]
                       for p in ((50.0, 150.0), (240.0, 60.0)))
        negative = tracker.segment_points([frame], [PointQuery(points=[(50.0, 150.0), (240.0, 60.0)],
                                                               labels=[1, 0])])[0]
    finally:
        hook.remove()
    assert [sorted(s) for s in seen] == [["input_labels", "input_points"]] * 3
    # pixels of the 320x240 frame, normalised by Sam3TrackerProcessor to its 224 px input: (x*224/320, y*224/240)
    assert seen[0]["input_points"].flatten().tolist() == pytest.approx([35.0, 140.0])
    assert seen[1]["input_points"].flatten().tolist() == pytest.approx([168.0, 56.0])
    assert seen[2]["input_points"].flatten().tolist() == pytest.approx([35.0, 140.0, 168.0, 56.0])
    assert seen[0]["input_labels"].flatten().tolist() == [1] and seen[2]["input_labels"].flatten().tolist() == [1, 0]
    assert left is not None and right is not None and negative is not None
    assert (left.mask ^ right.mask).sum() > 0.01 * left.mask.size  # another point, another mask
    assert (left.mask ^ negative.mask).sum() > 0  # a negative point changes the mask too


def test_every_backend_loads_from_its_directory_on_cpu_in_fp32(tiny_registry: BackendRegistry) -> None:
    for name in ("sam3", "sam3_tracker", "sam", "groundingdino"):
        state = tiny_registry.states[name]
        assert state.error is None and state.warm, state.error
        assert (state.backend.device, state.backend.dtype) == ("cpu", "float32")
        assert next(state.backend.model.parameters()).dtype == torch.float32
    assert type(tiny_registry.states["sam3"].backend.model).__name__ == "Sam3Model"
    assert type(tiny_registry.states["sam3_tracker"].backend.model).__name__ == "Sam3TrackerModel"
    assert type(tiny_registry.states["groundingdino"].backend.model).__name__ == "GroundingDinoForObjectDetection"


def test_sam3_text_batch_of_two_frames(tiny_registry: BackendRegistry, mini_root: Path) -> None:
    sam3 = tiny_registry.segmenter("sam3")
    results = sam3.segment(_frames(mini_root), "red chair", 0.0, with_masks=True)
    assert len(results) == 2 and all(len(r) >= 1 for r in results)  # threshold 0 keeps >= 1 (after dedupe)
    for det in (d for r in results for d in r):
        assert det.mask.shape == (H, W) and det.mask.dtype == bool and det.mask.any()
        assert 0.0 <= det.score <= 1.0 and det.label == "red chair"
        x1, y1, x2, y2 = det.box_xyxy
        assert 0 <= x1 <= x2 <= W and 0 <= y1 <= y2 <= H


def _block_logits(blocks: list[tuple[int, int, int, int]], size: int = 32) -> torch.Tensor:
    """(Q, size, size) mask logits: +8 inside each query's block (p ~ 1), -8 outside (p ~ 0)."""
    out = torch.full((len(blocks), size, size), -8.0)
    for q, (x1, y1, x2, y2) in enumerate(blocks):
        out[q, y1:y2, x1:x2] = 8.0
    return out


def test_sam3_postprocess_scores_thresholds_binarises_and_dedupes(tiny_registry: BackendRegistry) -> None:
    sam3: Sam3TextBackend = tiny_registry.states["sam3"].backend
    logit = torch.logit
    blocks = [(0, 0, 16, 16), (0, 0, 16, 15), (16, 16, 32, 32), (16, 0, 32, 16)]
    outputs = Sam3ImageSegmentationOutput(
        pred_logits=torch.stack([logit(torch.tensor([0.9, 0.8, 0.95, 0.3])), logit(torch.tensor([0.9] * 4))]),
        presence_logits=torch.stack([logit(torch.tensor([0.9])), logit(torch.tensor([0.01]))]),
        pred_boxes=torch.tensor([[[0.0, 0.0, 0.5, 0.5]] * 4] * 2),  # normalised xyxy
        pred_masks=torch.stack([_block_logits(blocks)] * 2),
    )
    frame0, frame1 = sam3.postprocess(outputs, [(H, W), (H, W)], threshold=0.5)
    # scores 0.81, 0.72 (duplicate of the first, IoU 0.94), 0.855, 0.27 (below threshold); presence 0.01 kills frame 1
    assert [round(d.score, 3) for d in frame0] == [0.855, 0.81]
    assert frame1 == []
    expected = np.zeros((H, W), bool)
    expected[120:, 160:] = True
    got = frame0[0].mask  # 32 px logits -> sigmoid -> bilinear to 240x320 -> > 0.5: the block within a pixel or two
    assert got.dtype == bool and (got & expected).sum() / (got | expected).sum() > 0.97
    assert got[130:, 170:].all() and not got[:110].any() and not got[:, :150].any()
    assert frame0[1].box_xyxy == pytest.approx((0.0, 0.0, 160.0, 120.0))


@pytest.mark.parametrize("name", ["sam3_tracker", "sam"])
def test_point_models_batch_of_two_frames(tiny_registry: BackendRegistry, mini_root: Path, name: str) -> None:
    backend = tiny_registry.pointer(name)
    frames = _frames(mini_root)
    queries = [PointQuery(points=[(50.0, 150.0)], labels=[1]), PointQuery(points=[(240.0, 150.0)], labels=[1])]
    boxes = [PointQuery(box_xyxy=(20.0, 100.0, 80.0, 200.0)), PointQuery(box_xyxy=(200.0, 80.0, 280.0, 220.0))]
    for dets in (backend.segment_points(frames, queries), backend.segment_points(frames, boxes)):
        assert len(dets) == 2
        for det in dets:
            if det is not None:  # random weights may predict an empty mask
                assert det.mask.shape == (H, W) and det.mask.dtype == bool and 0.0 <= det.score <= 1.0


def test_point_postprocess_binarises_at_probability_half_and_clips_scores(tiny_registry: BackendRegistry) -> None:
    sam: SamBackend = tiny_registry.states["sam"].backend
    logits = torch.full((2, 1, 1, 64, 64), -5.0)
    logits[0, 0, 0, :32, :] = 5.0
    outputs = SamImageSegmentationOutput(iou_scores=torch.tensor([[[1.3]], [[0.4]]]), pred_masks=logits)
    inputs = sam.processor(images=[np.zeros((H, W, 3), np.uint8)] * 2, return_tensors="pt")
    first, second = sam.postprocess(outputs, inputs)
    assert second is None  # an all-negative mask is "nothing there"
    assert first.score == 1.0
    rows = first.mask.any(axis=1)
    # top half of the 256 px padded square = 128 of the image's 192 resized rows = 2/3 of its 240 rows
    assert rows[:155].all() and not rows[165:].any()


def test_groundingdino_batch_of_two_and_postprocess(tiny_registry: BackendRegistry, mini_root: Path) -> None:
    gd: GroundingDinoBackend = tiny_registry.states["groundingdino"].backend
    results = gd.detect(_frames(mini_root), "chair", threshold=0.0, text_threshold=0.0)
    assert len(results) == 2
    for det in (d for r in results for d in r):
        assert det.mask is None and 0 <= det.box_xyxy[0] <= det.box_xyxy[2] <= W

    ids = gd.processor(text=["chair."], return_tensors="pt")["input_ids"]
    logits = torch.full((1, 3, 32), -9.0)
    logits[0, :, 1] = torch.logit(torch.tensor([0.9, 0.85, 0.2]))  # token 1 = "chair"
    boxes = torch.tensor([[[0.5, 0.5, 0.2, 0.2], [0.5, 0.505, 0.2, 0.2], [0.1, 0.1, 0.1, 0.1]]])
    out = GroundingDinoObjectDetectionOutput(logits=logits, pred_boxes=boxes)
    (dets,) = gd.postprocess(out, ids, [(H, W)], threshold=0.35, text_threshold=0.25)
    assert [round(d.score, 2) for d in dets] == [0.9]  # the duplicate box is suppressed, 0.2 is below threshold
    assert dets[0].box_xyxy == pytest.approx((128.0, 96.0, 192.0, 144.0))
    assert dets[0].label == "chair"


async def test_each_model_backend_serves_over_http(
    tiny_registry: BackendRegistry, tiny_settings: object, mini_root: Path, make_client: AppFactory
) -> None:
    async with make_client(tiny_settings, registry=tiny_registry) as client:
        seg = await client.post("/v1/segment", json={"scene_id": MINI_ID, "frames": [0, 1], "prompt": "chair",
                                                     "threshold": 0.0, "backend": "sam3", "use_cache": False})
        det = await client.post("/v1/detect", json={"scene_id": MINI_ID, "frames": [0, 1], "prompt": "chair",
                                                    "threshold": 0.0, "backend": "groundingdino"})
        pts = {}
        for name in ("sam3_tracker", "sam"):
            pts[name] = await client.post("/v1/segment-points", json={
                "scene_id": MINI_ID, "backend": name,
                "prompts": [{"frame": 0, "points": [[50, 150]]}, {"frame": 1, "box_xyxy": [200, 80, 280, 220]}]})
        ready = await client.get("/readyz")
    assert seg.status_code == 200 and seg.json()["model"].endswith("sam3")
    assert seg.json()["accounting"]["model_calls"] == 1 and seg.json()["accounting"]["frames"] == 2
    mask = cv2.imread(str(mini_root / seg.json()["results"][0]["instances"][0]["mask"]), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (H, W) and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    assert det.status_code == 200 and len(det.json()["results"]) == 2
    assert all(r.status_code == 200 and len(r.json()["results"]) == 2 for r in pts.values())
    assert ready.status_code == 200 and len(ready.json()["checks"]) == 5


@pytest.mark.parametrize("name", ["sam3_tracker", "sam"])
def test_prompts_on_one_frame_share_one_vision_encoder_pass(
    tiny_registry: BackendRegistry, mini_root: Path, name: str
) -> None:
    backend = tiny_registry.pointer(name)
    (frame0, frame1) = _frames(mini_root)
    queries = [PointQuery(points=[(50.0, 150.0)], labels=[1]), PointQuery(points=[(240.0, 150.0)], labels=[1]),
               PointQuery(points=[(130.0, 150.0), (30.0, 30.0)], labels=[1, 0]),
               PointQuery(box_xyxy=(160.0, 120.0, 260.0, 200.0)), PointQuery(points=[(60.0, 190.0)], labels=[1])]
    frames = [frame0, frame0, frame0, frame0, frame1]
    passes: list[int] = []
    hook = backend.model.vision_encoder.register_forward_hook(lambda *_: passes.append(1))
    try:
        batched = backend.segment_points(frames, queries)
        assert len(passes) == 1  # two frames, five prompts of three shapes: one encoder pass for the call
        alone = [backend.segment_points([f], [q])[0] for f, q in zip(frames, queries, strict=True)]
    finally:
        hook.remove()
    assert len(passes) == 1 + len(queries) and len(batched) == len(queries)
    assert all(d is not None for d in batched)  # the tiny models (seeded) predict a non-empty mask for each
    assert not np.array_equal(batched[0].mask, batched[1].mask)  # one mask per prompt, not one per frame
    for got, want in zip(batched, alone, strict=True):  # batching changes the work, not the answers
        assert got is not None and want is not None and got.mask.shape == (H, W) and got.mask.dtype == bool
        assert got.score == pytest.approx(want.score, abs=1e-4)
        assert (got.mask ^ want.mask).sum() <= 0.001 * got.mask.size


def test_service_sends_a_frames_prompts_in_one_call_even_with_batch_size_one(
    tiny_registry: BackendRegistry, mini_root: Path
) -> None:
    service = VisionService(mini_root, tiny_registry, batch_size=1)
    backend = tiny_registry.pointer("sam3_tracker")
    req = SegmentPointsRequest(scene_id=MINI_ID, backend="sam3_tracker", use_cache=False, prompts=[
        PointPrompt(frame=0, points=[[50, 150]]), PointPrompt(frame=1, points=[[240, 150]]),
        PointPrompt(frame=0, box_xyxy=[160, 120, 260, 200])])
    passes: list[int] = []
    hook = backend.model.vision_encoder.register_forward_hook(lambda *_: passes.append(1))
    try:
        res = service.segment_points(req)
    finally:
        hook.remove()
    assert len(passes) == 2 and (res.accounting.model_calls, res.accounting.images) == (2, 2)
    assert [r.frame for r in res.results] == [0, 1, 0] and all(r.mask for r in res.results)


def test_a_wrong_folder_is_reported_by_readiness_in_one_line(tiny_dirs: dict[str, Path], mini_root: Path) -> None:
    settings = Settings(TAB_DATA_DIR=mini_root, backends=["sam", "oracle"], sam_model=str(tiny_dirs["groundingdino"]),
                        local_files_only=True, device="cpu")
    registry = BackendRegistry(settings)
    registry.load()
    assert registry.states["sam"].backend is None and registry.states["oracle"].warm
    assert registry.states["sam"].error == (
        f"wrong checkpoint: {tiny_dirs['groundingdino']} holds a 'grounding-dino' model; sam loads sam checkpoints "
        f"(such as facebook/sam-vit-base)")
