"""Transformers backends: SAM3 (text), SAM3 tracker and SAM v1 (points/boxes), GroundingDINO (detection).

Each is a thin adapter: processor -> model -> the processor's own post-processing, plus our de-duplication.
Model outputs are cast to float32 before post-processing so thresholds behave the same in bf16. Each names its
model and processor classes and the published repositories it reads (`checkpoint`): both SAM3 backends load the
one facebook/sam3 repository (a `sam3_video` checkpoint whose processor config names `Sam3Processor`).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cached_property
from typing import Any

import numpy as np
import torch
from transformers.modeling_outputs import BaseModelOutput

from tab_common.checkpoints import CheckpointSpec, folder_fingerprint
from tab_scenes.boxes import iou_xyxy_matrix
from tab_vision.backends.base import BackendKind, Detection, FrameInput, PointQuery, box_of_mask
from tab_vision.backends.loader import Placement, load_pretrained
from tab_vision.cache import cache_key
from tab_vision.embeddings import SceneEmbeddings
from tab_vision.postprocess import greedy_nms, mask_iou_matrix

_WARMUP_HW = (240, 320)


def _clip_box(box: Sequence[float], size_hw: tuple[int, int]) -> tuple[float, float, float, float]:
    """xyxy box clipped to the image (DETR-style heads may predict boxes reaching outside it)."""
    h, w = size_hw
    x1, y1, x2, y2 = (float(v) for v in box)
    return min(max(x1, 0.0), w), min(max(y1, 0.0), h), min(max(x2, 0.0), w), min(max(y2, 0.0), h)


def _float_outputs(outputs: Any, names: Sequence[str]) -> Any:
    """Copy of a ModelOutput with the named tensors in float32 (post-processing thresholds in full precision)."""
    return type(outputs)(**{n: getattr(outputs, n).float() for n in names if getattr(outputs, n, None) is not None})


def _slice_features(features: Any, i: int) -> Any:
    """Item `i` of a batch of features (a tensor, or a list/tuple of them), as its own batch of one (a copy, so
    that a kept item does not pin the whole batch's memory)."""
    if isinstance(features, torch.Tensor):
        return features[i : i + 1].clone()
    if isinstance(features, list | tuple):
        return type(features)(_slice_features(f, i) for f in features)
    return features


def _nbytes(features: Any) -> int:
    if isinstance(features, torch.Tensor):
        return features.element_size() * features.nelement()
    if isinstance(features, list | tuple):
        return sum(_nbytes(f) for f in features)
    if hasattr(features, "values"):
        return sum(_nbytes(v) for v in features.values())
    return 0


class _HFBackend:
    """Shared identity, placement and a lock that serialises forward passes of one model (GPU memory)."""

    name: str
    kinds: tuple[BackendKind, ...]
    checkpoint: CheckpointSpec
    # attributes that change this backend's answers, so they enter its identity (and the cache key)
    output_settings: tuple[str, ...] = ()

    def __init__(self, source: str, placement: Placement, *, dedupe_iou: float = 0.7, mask_threshold: float = 0.5,
                 local_files_only: bool = False) -> None:
        self.model_id = source
        self.placement = placement
        self.device = placement.device_name
        self.dtype = placement.dtype_name
        self.dedupe_iou = dedupe_iou
        self.mask_threshold = mask_threshold
        self.model, self.processor, folder = load_pretrained(
            self.checkpoint, self.name, source, placement, local_files_only=local_files_only
        )
        settings = "".join(f"|{k}={getattr(self, k)}" for k in self.output_settings)
        self.weights = folder_fingerprint(folder)
        self.identity = f"{self.name}:{self.checkpoint.model_class}@{self.weights}{settings}"
        self._lock = threading.Lock()

    def _to_device(self, inputs: Any) -> dict[str, Any]:
        """Processor tensors on the device; floating ones in the model dtype, integer ids and labels unchanged."""
        dev, dtype = self.placement.device, self.placement.dtype
        return {
            k: (v.to(dev, dtype=dtype) if v.is_floating_point() else v.to(dev)) if isinstance(v, torch.Tensor) else v
            for k, v in inputs.items()
            if k not in ("original_sizes", "reshaped_input_sizes")
        }

    def _forward(self, **inputs: Any) -> Any:
        with self._lock, torch.inference_mode():
            return self.model(**inputs)

    @staticmethod
    def _images(frames: Sequence[FrameInput]) -> list[np.ndarray]:
        return [f.image for f in frames]


class _PrecomputedTrunk(torch.nn.Module):
    """Stands in for a SAM3 vision encoder's ViT during one forward pass: returns trunk outputs computed earlier."""

    def __init__(self, hidden: torch.Tensor) -> None:
        super().__init__()
        self.hidden = hidden

    def forward(self, pixel_values: torch.Tensor, **_: Any) -> BaseModelOutput:
        return BaseModelOutput(last_hidden_state=self.hidden)


@contextmanager
def _precomputed_trunk(encoder: torch.nn.Module, hidden: torch.Tensor) -> Iterator[None]:
    """`encoder.backbone` answers with `hidden` for the duration (hold the model's lock): the neck, heads and
    post-processing stay transformers' own code."""
    backbone = encoder.backbone
    encoder.backbone = _PrecomputedTrunk(hidden)
    try:
        yield
    finally:
        encoder.backbone = backbone


class _Sam3Trunk(_HFBackend):
    """SAM3's ViT trunk output per frame, kept in `SceneEmbeddings` and shared by the text model and the
    tracker: both read the checkpoint's one `detector_model.vision_encoder.backbone` (SAM3's detector and
    tracker share a single backbone), so the owner key is the folder's fingerprint and the image processor's
    settings, not the backend's name."""

    @cached_property
    def _trunk_owner(self) -> str:
        """Fixed for the backend's life: computed once, not on every request."""
        processor = self.processor.image_processor.to_dict()
        return f"sam3-vit@{self.weights}|{cache_key(processor=processor)}"

    def _trunks(self, frames: Sequence[FrameInput], pixel_values: torch.Tensor,
                embeddings: SceneEmbeddings) -> torch.Tensor:
        """(n, tokens, width) trunk outputs of `frames`: kept ones reused, the rest in one ViT pass."""
        owner = self._trunk_owner
        found = [embeddings.get(owner, f) for f in frames]
        missing = [i for i, v in enumerate(found) if v is None]
        if missing:
            with self._lock, torch.inference_mode():
                hidden = self.model.vision_encoder.backbone(pixel_values[missing]).last_hidden_state
            for j, i in enumerate(missing):
                found[i] = _slice_features(hidden, j)
                embeddings.put(owner, frames[i], found[i], _nbytes(found[i]))
        return torch.cat(found)

    def encode(self, frames: Sequence[FrameInput], embeddings: SceneEmbeddings) -> int:
        """The trunk outputs of the frames `embeddings` does not hold, kept under the key the prompts read (the
        text model's and the tracker's alike); only the image processor runs, no prompt is needed."""
        missing = embeddings.missing(self._trunk_owner, frames)
        if missing:
            pixels = self.processor.image_processor(images=self._images(missing), return_tensors="pt")
            self._trunks(missing, self._to_device(pixels)["pixel_values"], embeddings)
        return len(missing)


class Sam3TextBackend(_Sam3Trunk):
    """SAM3 text prompts: every instance, score = sigmoid(class) x sigmoid(presence) as in the reference."""

    name = "sam3"
    kinds: tuple[BackendKind, ...] = ("segment",)
    checkpoint = CheckpointSpec(
        model_class="Sam3Model", processor_class="Sam3Processor", model_types=("sam3_video", "sam3"),
        processor_classes=("Sam3Processor", "Sam3VideoProcessor"), example="facebook/sam3", tokenizer=True,
    )
    output_settings = ("mask_threshold", "dedupe_iou")

    def segment(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, with_masks: bool,
        embeddings: SceneEmbeddings | None = None,
    ) -> list[list[Detection]]:
        if embeddings is None:
            images = self._images(frames)
            inputs = self.processor(images=images, text=[prompt] * len(images), return_tensors="pt")
            sizes = [tuple(int(v) for v in s) for s in inputs["original_sizes"].tolist()]
            outputs = self._forward(**self._to_device(inputs))
            return self.postprocess(outputs, sizes, threshold, label=prompt)
        inputs = self._to_device(self.processor(images=self._images(frames), text=[prompt] * len(frames),
                                                return_tensors="pt"))
        trunk = self._trunks(frames, inputs["pixel_values"], embeddings)
        with self._lock, torch.inference_mode(), _precomputed_trunk(self.model.vision_encoder, trunk):
            outputs = self.model(**inputs)
        return self.postprocess(outputs, [f.size_hw for f in frames], threshold, label=prompt)

    def postprocess(
        self, outputs: Any, sizes: Sequence[tuple[int, int]], threshold: float, label: str | None = None
    ) -> list[list[Detection]]:
        """Threshold scores, binarise upsampled masks at `mask_threshold`, then drop duplicates by mask IoU."""
        outputs = _float_outputs(outputs, ("pred_logits", "pred_boxes", "pred_masks", "presence_logits"))
        results = self.processor.post_process_instance_segmentation(
            outputs, threshold=threshold, mask_threshold=self.mask_threshold, target_sizes=list(sizes)
        )
        return [self._frame_detections(r, hw, label) for r, hw in zip(results, sizes, strict=True)]

    def _frame_detections(
        self, result: dict[str, torch.Tensor], size_hw: tuple[int, int], label: str | None
    ) -> list[Detection]:
        scores = result["scores"].cpu().numpy().astype(np.float64)
        masks = result["masks"].bool().cpu().numpy()
        boxes = result["boxes"].cpu().numpy().astype(np.float64)
        if len(scores) == 0:
            return []
        keep = greedy_nms(mask_iou_matrix(masks), scores, self.dedupe_iou)
        out = []
        for i in keep:
            if not masks[i].any():
                continue
            box = _clip_box(boxes[i], size_hw)
            out.append(Detection(score=float(np.clip(scores[i], 0, 1)), box_xyxy=box, mask=masks[i], label=label))
        return out

    def warmup(self) -> None:
        frame = np.zeros((*_WARMUP_HW, 3), dtype=np.uint8)
        inputs = self.processor(images=[frame], text=["object"], return_tensors="pt")
        self._forward(**self._to_device(inputs))


class _PointBackend(_HFBackend):
    """Point/box prompts: each distinct frame of a call is encoded once (one vision-encoder pass for all of
    them), then every frame's prompts of one shape go through the prompt encoder and mask decoder together."""

    kinds: tuple[BackendKind, ...] = ("segment_points",)

    def segment_points(self, frames: Sequence[FrameInput], queries: Sequence[PointQuery],
                       embeddings: SceneEmbeddings | None = None) -> list[Detection | None]:
        slots: dict[tuple[str, int], int] = {}
        unique: list[FrameInput] = []
        groups: dict[tuple[int, int, bool], list[int]] = {}
        for i, (f, q) in enumerate(zip(frames, queries, strict=True)):
            key = (f.scene.scene_id, f.record.index)
            if key not in slots:
                slots[key] = len(unique)
                unique.append(f)
            groups.setdefault((slots[key], len(q.points), q.box_xyxy is not None), []).append(i)
        inputs = self.processor(images=self._images(unique), return_tensors="pt")
        per_frame = self._frame_embeddings(unique, inputs["pixel_values"], embeddings)
        out: list[Detection | None] = [None] * len(queries)
        for (slot, _, _), idx in groups.items():
            sizes = {k: inputs[k][slot : slot + 1] for k in ("original_sizes", "reshaped_input_sizes") if k in inputs}
            prompts = self._prompt_inputs([queries[i] for i in idx], sizes)
            outputs = self._forward(image_embeddings=per_frame[slot], **self._to_device(prompts),
                                    multimask_output=False)
            for i, det in zip(idx, self.postprocess(outputs, sizes), strict=True):
                out[i] = det
        return out

    def _embed(self, pixel_values: torch.Tensor) -> Any:
        """The vision encoder's output for a batch of images (a tensor or a list of feature maps per model)."""
        pixels = pixel_values.to(self.placement.device, dtype=self.placement.dtype)
        with self._lock, torch.inference_mode():
            return self.model.get_image_embeddings(pixels)

    def _frame_embeddings(self, frames: Sequence[FrameInput], pixel_values: torch.Tensor,
                          embeddings: SceneEmbeddings | None) -> list[Any]:
        """Each frame's image embedding (batch of one): reused where `embeddings` holds it, the rest encoded in
        one vision-encoder pass."""
        found = [embeddings.get(self.identity, f) if embeddings is not None else None for f in frames]
        missing = [i for i, v in enumerate(found) if v is None]
        if missing:
            batch = self._embed(pixel_values[missing])
            for j, i in enumerate(missing):
                found[i] = _slice_features(batch, j)
                if embeddings is not None:
                    embeddings.put(self.identity, frames[i], found[i], _nbytes(found[i]))
        return found

    def _prompt_inputs(self, queries: Sequence[PointQuery], sizes: dict[str, torch.Tensor]) -> dict[str, Any]:
        """Prompt tensors of one image with one mask per query, normalised by the processor."""
        kwargs: dict[str, Any] = {}
        if queries[0].points:
            kwargs["input_points"] = [[[list(p) for p in q.points] for q in queries]]
            kwargs["input_labels"] = [[list(q.labels) for q in queries]]
        if queries[0].box_xyxy is not None:
            kwargs["input_boxes"] = [[list(q.box_xyxy or ()) for q in queries]]
        return dict(self.processor(original_sizes=sizes["original_sizes"], return_tensors="pt", **kwargs))

    def postprocess(self, outputs: Any, sizes: Any) -> list[Detection | None]:
        """One mask per (image, prompt), image-major: logits upsampled to the original size, binarised at 0
        (p = 0.5). The score is the model's predicted IoU of its mask, clipped to [0, 1].
        """
        masks = self._post_process_masks(outputs.pred_masks.float().cpu(), sizes)
        scores = outputs.iou_scores.float().clamp(0, 1).cpu().numpy()
        dets: list[Detection | None] = []
        for b, m in enumerate(masks):
            for p in range(m.shape[0]):
                mask = m[p, 0].bool().numpy()
                box = box_of_mask(mask)
                dets.append(None if box is None else Detection(score=float(scores[b, p, 0]), box_xyxy=box, mask=mask))
        return dets

    def _post_process_masks(self, pred_masks: torch.Tensor, sizes: Any) -> list[torch.Tensor]:
        return self.processor.post_process_masks(pred_masks, sizes["original_sizes"], mask_threshold=0.0)

    def warmup(self) -> None:
        frame = np.zeros((*_WARMUP_HW, 3), dtype=np.uint8)
        inputs = self.processor(images=[frame], input_points=[[[[10.0, 10.0]]]], input_labels=[[[1]]],
                                return_tensors="pt")
        self._forward(**self._to_device(inputs), multimask_output=False)


class Sam3TrackerBackend(_PointBackend, _Sam3Trunk):
    """SAM3's tracker head (the SAM2-style promptable decoder) on single images."""

    def _frame_embeddings(self, frames: Sequence[FrameInput], pixel_values: torch.Tensor,
                          embeddings: SceneEmbeddings | None) -> list[Any]:
        """The tracker's image embeddings from the shared ViT trunk (kept or computed), through its own neck."""
        if embeddings is None:
            return super()._frame_embeddings(frames, pixel_values, None)
        pixels = pixel_values.to(self.placement.device, dtype=self.placement.dtype)
        trunk = self._trunks(frames, pixels, embeddings)
        with self._lock, torch.inference_mode(), _precomputed_trunk(self.model.vision_encoder, trunk):
            batch = self.model.get_image_embeddings(pixels)
        return [[e[j : j + 1] for e in batch] for j in range(len(frames))]  # not kept: views, no copies

    name = "sam3_tracker"
    checkpoint = CheckpointSpec(
        model_class="Sam3TrackerModel", processor_class="Sam3TrackerProcessor",
        model_types=("sam3_video", "sam3_tracker", "sam3_tracker_video"),
        processor_classes=("Sam3Processor", "Sam3VideoProcessor", "Sam3TrackerProcessor",
                           "Sam3TrackerVideoProcessor"),
        example="facebook/sam3",
    )


class SamBackend(_PointBackend):
    """SAM v1 (facebook/sam-vit-*): padded square input, so masks are cropped with `reshaped_input_sizes`."""

    name = "sam"
    checkpoint = CheckpointSpec(model_class="SamModel", processor_class="SamProcessor", model_types=("sam",),
                                processor_classes=("SamProcessor",), example="facebook/sam-vit-base")

    def _prompt_inputs(self, queries: Sequence[PointQuery], sizes: dict[str, torch.Tensor]) -> dict[str, Any]:
        """Prompts in the resized image's pixels (longest side = the encoder's input), as SamProcessor scales them.

        SamProcessor only scales prompts together with an image; the image is already encoded, so the scale
        comes from its `reshaped_input_sizes` instead of preprocessing it again.
        """
        (oh, ow), (rh, rw) = sizes["original_sizes"][0].tolist(), sizes["reshaped_input_sizes"][0].tolist()
        scale = torch.tensor([rw / ow, rh / oh])
        out: dict[str, Any] = {}
        if queries[0].points:
            out["input_points"] = torch.tensor([[q.points for q in queries]], dtype=torch.float32) * scale
            out["input_labels"] = torch.tensor([[q.labels for q in queries]], dtype=torch.int64)
        if queries[0].box_xyxy is not None:
            out["input_boxes"] = torch.tensor([[q.box_xyxy for q in queries]], dtype=torch.float32) * scale.repeat(2)
        return out

    def _post_process_masks(self, pred_masks: torch.Tensor, sizes: Any) -> list[torch.Tensor]:
        return self.processor.post_process_masks(
            pred_masks, sizes["original_sizes"], sizes["reshaped_input_sizes"], mask_threshold=0.0
        )


class GroundingDinoBackend(_HFBackend):
    """GroundingDINO open-vocabulary boxes; post-processing takes `threshold` (not `box_threshold`) in v5."""

    name = "groundingdino"
    kinds: tuple[BackendKind, ...] = ("detect",)
    checkpoint = CheckpointSpec(
        model_class="GroundingDinoForObjectDetection", processor_class="GroundingDinoProcessor",
        model_types=("grounding-dino",), processor_classes=("GroundingDinoProcessor",),
        example="IDEA-Research/grounding-dino-base", tokenizer=True,
    )
    output_settings = ("dedupe_iou",)

    def detect(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, text_threshold: float
    ) -> list[list[Detection]]:
        images = self._images(frames)
        text = prompt if prompt.rstrip().endswith(".") else prompt.rstrip() + "."
        inputs = self.processor(images=images, text=[text.lower()] * len(images), return_tensors="pt", padding=True)
        outputs = self._forward(**self._to_device(inputs))
        sizes = [img.shape[:2] for img in images]
        return self.postprocess(outputs, inputs["input_ids"], sizes, threshold, text_threshold)

    def postprocess(
        self, outputs: Any, input_ids: torch.Tensor, sizes: Sequence[tuple[int, int]], threshold: float,
        text_threshold: float,
    ) -> list[list[Detection]]:
        """The processor's grounded post-processing, then box NMS at `dedupe_iou` (DETR queries can repeat)."""
        outputs = _float_outputs(outputs, ("logits", "pred_boxes"))
        results = self.processor.post_process_grounded_object_detection(
            outputs, input_ids.cpu(), threshold=threshold, text_threshold=text_threshold, target_sizes=list(sizes)
        )
        frames_out = []
        for r, hw in zip(results, sizes, strict=True):
            scores = r["scores"].cpu().numpy().astype(np.float64)
            boxes = r["boxes"].cpu().numpy().astype(np.float64)
            labels = r.get("text_labels") or [None] * len(scores)
            keep = greedy_nms(iou_xyxy_matrix(boxes, boxes), scores, self.dedupe_iou) if len(scores) else []
            frames_out.append([
                Detection(score=float(np.clip(scores[i], 0, 1)), box_xyxy=_clip_box(boxes[i], hw),
                          label=labels[i] or None)
                for i in keep
            ])
        return frames_out

    def warmup(self) -> None:
        frame = np.zeros((*_WARMUP_HW, 3), dtype=np.uint8)
        inputs = self.processor(images=[frame], text=["object."], return_tensors="pt")
        self._forward(**self._to_device(inputs))


MODEL_BACKENDS: dict[str, type[_HFBackend]] = {
    cls.name: cls for cls in (Sam3TextBackend, Sam3TrackerBackend, SamBackend, GroundingDinoBackend)
}

__all__ = ["MODEL_BACKENDS", "GroundingDinoBackend", "Sam3TextBackend", "Sam3TrackerBackend", "SamBackend"]
