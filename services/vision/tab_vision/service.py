"""The vision service's logic, free of the web framework: resolve frames, consult the cache, batch the misses
through a backend, write mask artifacts, account for the work.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import cv2
import numpy as np
from prometheus_client import Counter, Histogram

from tab_common.artifacts import atomic_write_bytes, resolve_ref, to_ref
from tab_common.errors import InvalidInput, NotFound
from tab_scenes.errors import SceneReadError
from tab_scenes.io import FrameReadError
from tab_scenes.store import SceneNotFound, load_scene
from tab_schemas.common import ModelAccounting
from tab_schemas.errors import ErrorCode
from tab_schemas.scene import SceneModel
from tab_schemas.vision import (
    BoxViewsRequest,
    BoxViewsResponse,
    DetectRequest,
    DetectResponse,
    EncodeRequest,
    EncodeResponse,
    FrameInstances,
    Instance,
    MarksRequest,
    MarksResponse,
    PointMask,
    SegmentPointsRequest,
    SegmentPointsResponse,
    SegmentRequest,
    SegmentResponse,
)
from tab_vision.backends.base import BackendKind, Detection, FrameInput, ImageEncoder, PointQuery
from tab_vision.backends.registry import BackendRegistry
from tab_vision.cache import CACHE_DIR, CacheEntry, ResultCache, cache_key, frame_key
from tab_vision.embeddings import EmbeddingCache, SceneEmbeddings
from tab_vision.marks import BoxViewSpec, MarkSpec, render_box_views, render_marks

CACHE_LOOKUPS = Counter("tab_vision_cache_total", "Per-frame cache lookups", ["endpoint", "result"])
FRAMES = Counter("tab_vision_frames_total", "Frames run through a backend", ["backend", "endpoint"])
MODEL_SECONDS = Histogram(
    "tab_vision_model_seconds", "Seconds per backend batch call", ["backend", "endpoint"],
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30),
)

T = TypeVar("T")


def _batches(items: Sequence[T], size: int) -> list[Sequence[T]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def frame_batches(frames: Sequence[int], todo: Sequence[int], size: int) -> list[list[int]]:
    """`todo` prompt positions in batches of at most `size` distinct frames, a frame's prompts all in one batch
    (a point-prompt model encodes each frame of a batch once, however many prompts it has)."""
    by_frame: dict[int, list[int]] = {}
    for i in todo:
        by_frame.setdefault(frames[i], []).append(i)
    groups = list(by_frame.values())
    return [[i for g in groups[k : k + size] for i in g] for k in range(0, len(groups), size)]


def norm_prompt(prompt: str) -> str:
    """The prompt as the cache sees it: one space between words, case-folded (both tokenizers lower-case)."""
    return " ".join(prompt.split()).casefold()


@dataclass
class _Work:
    """Accounting of one request as it runs."""

    model_calls: int = 0
    computed: int = 0
    hits: int = 0


class VisionService:
    def __init__(self, data_root: Path, registry: BackendRegistry, batch_size: int = 8,
                 embedding_cache_mb: int = 0) -> None:
        self.data_root = data_root
        self.registry = registry
        self.batch_size = batch_size
        self.cache = ResultCache(data_root)
        self.embeddings = EmbeddingCache(embedding_cache_mb * 2**20)

    def _embeddings(self, scene_id: str, use_cache: bool) -> SceneEmbeddings | None:
        """The scene's image embeddings a request may reuse: none with `use_cache: false` or no capacity."""
        if not use_cache or self.embeddings.capacity_bytes <= 0:
            return None
        return SceneEmbeddings(self.embeddings, scene_id, self.cache.generation(scene_id))

    # ---- inputs -------------------------------------------------------------------------------------------
    def scene(self, scene_id: str) -> SceneModel:
        try:
            return load_scene(self.data_root, scene_id)
        except SceneNotFound as exc:
            raise NotFound(str(exc), code=ErrorCode.SCENE_NOT_FOUND, details={"scene_id": scene_id}) from exc

    def frames(self, scene: SceneModel, indices: Sequence[int]) -> list[FrameInput]:
        by_index = {f.index: f for f in scene.frames}
        missing = sorted({i for i in indices if i not in by_index})
        if missing:
            raise NotFound(f"scene {scene.scene_id} has no frame {missing[0]}", code="frame_not_found",
                           details={"scene_id": scene.scene_id, "frames": missing[:20], "num_frames": len(by_index)})
        return [FrameInput(self.data_root, scene, by_index[i]) for i in indices]

    def _call(self, backend_name: str, endpoint: str, n_frames: int, fn: Callable[[], T]) -> T:
        """Run one backend batch, mapping unreadable inputs to 422s with codes."""
        start = time.perf_counter()
        try:
            result = fn()
        except FrameReadError as exc:
            raise InvalidInput(str(exc), code="image_unreadable") from exc
        except SceneReadError as exc:
            raise InvalidInput(exc.message, code=exc.code, details=exc.details) from exc
        MODEL_SECONDS.labels(backend_name, endpoint).observe(time.perf_counter() - start)
        FRAMES.labels(backend_name, endpoint).inc(n_frames)
        return result

    # ---- instances <-> cache entries ------------------------------------------------------------------------
    def _entry(self, frame: FrameInput, backend: str, kind: str, key: str, dets: Sequence[Detection],
               with_masks: bool) -> CacheEntry:
        instances = []
        sid, idx = frame.scene.scene_id, frame.record.index
        for i, d in enumerate(dets):
            ref = None
            if with_masks and d.mask is not None:
                ref = self.cache.write_mask(self.cache.mask_path(sid, backend, kind, idx, key, i), d.mask)
            instances.append(Instance(id=i, score=d.score, box_xyxy=list(d.box_xyxy), area=d.area, mask=ref,
                                      label=d.label))
        entry = CacheEntry(key=key, has_masks=with_masks, instances=instances)
        self.cache.put(sid, backend, kind, idx, entry)
        return entry

    def _per_frame(
        self, kind: BackendKind, endpoint: str, backend_name: str, frames: Sequence[FrameInput], key: str,
        use_cache: bool, need_masks: bool, run: Callable[[Sequence[FrameInput]], list[list[Detection]]],
    ) -> tuple[list[FrameInstances], _Work]:
        """Cached entries where they answer the question; the misses batched through `run`."""
        work = _Work()
        entries: dict[int, CacheEntry] = {}
        misses: list[FrameInput] = []
        unique = list({f.record.index: f for f in frames}.values())
        keys = {f.record.index: frame_key(key, f) for f in unique}
        for f in unique:
            hit = (self.cache.get(f.scene.scene_id, backend_name, kind, f.record.index, keys[f.record.index])
                   if use_cache else None)
            if hit is not None and (hit.has_masks or not need_masks):
                entries[f.record.index] = hit
                work.hits += 1
                CACHE_LOOKUPS.labels(endpoint, "hit").inc()
            else:
                misses.append(f)
                if use_cache:
                    CACHE_LOOKUPS.labels(endpoint, "miss").inc()
        cached = set(entries)
        batches = _batches(misses, self.batch_size)
        # The model works on batch i+1 while this thread writes batch i's masks (a GPU would otherwise idle
        # through the PNG encoding); one batch in flight at a time, in order.
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="vision-batch") as model:
            def submit(i: int) -> Future[list[list[Detection]]] | None:
                if i >= len(batches):
                    return None
                batch = batches[i]
                return model.submit(self._call, backend_name, endpoint, len(batch), lambda: run(batch))

            pending = submit(0)
            for i, batch in enumerate(batches):
                assert pending is not None
                results = pending.result()
                pending = submit(i + 1)
                work.model_calls += 1
                work.computed += len(batch)
                for f, dets in zip(batch, results, strict=True):
                    entries[f.record.index] = self._entry(f, backend_name, kind, keys[f.record.index], dets,
                                                          need_masks)
        out = [
            FrameInstances(frame=f.record.index, instances=list(entries[f.record.index].instances),
                           cached=f.record.index in cached)
            for f in frames
        ]
        return out, work

    @staticmethod
    def _accounting(work: _Work, n_frames: int, start: float) -> ModelAccounting:
        return ModelAccounting(model_calls=work.model_calls, images=work.computed, frames=n_frames,
                               cache_hits=work.hits, latency_ms=(time.perf_counter() - start) * 1000)

    # ---- endpoints ------------------------------------------------------------------------------------------
    def segment(self, req: SegmentRequest) -> SegmentResponse:
        start = time.perf_counter()
        backend = self.registry.segmenter(req.backend)
        frames = self.frames(self.scene(req.scene_id), req.frames)
        prompt = " ".join(req.prompt.split())
        key = cache_key(backend=backend.identity, prompt=norm_prompt(prompt), threshold=req.threshold)
        with_masks = not req.presence_only
        embeddings = self._embeddings(req.scene_id, req.use_cache)

        def run(batch: Sequence[FrameInput]) -> list[list[Detection]]:
            return backend.segment(batch, prompt, req.threshold, with_masks, embeddings=embeddings)

        results, work = self._per_frame("segment", "segment", backend.name, frames, key, req.use_cache,
                                        with_masks, run)
        if req.presence_only:
            results = [r.model_copy(update={"instances": [i.model_copy(update={"mask": None}) for i in r.instances]})
                       for r in results]
        return SegmentResponse(backend=backend.name, model=backend.model_id, results=results,
                               accounting=self._accounting(work, len(frames), start))

    def detect(self, req: DetectRequest) -> DetectResponse:
        start = time.perf_counter()
        backend = self.registry.detector(req.backend)
        frames = self.frames(self.scene(req.scene_id), req.frames)
        prompt = " ".join(req.prompt.split())
        key = cache_key(backend=backend.identity, prompt=norm_prompt(prompt), threshold=req.threshold,
                        text_threshold=req.text_threshold)

        def run(batch: Sequence[FrameInput]) -> list[list[Detection]]:
            return backend.detect(batch, prompt, req.threshold, req.text_threshold)

        results, work = self._per_frame("detect", "detect", backend.name, frames, key, req.use_cache, False, run)
        return DetectResponse(backend=backend.name, model=backend.model_id, results=results,
                              accounting=self._accounting(work, len(frames), start))

    def encode(self, req: EncodeRequest) -> EncodeResponse:
        """The image embeddings of `req.frames` computed and kept for the prompts that follow (the agent sends this
        while the segmenter would otherwise idle). A backend that keeps none, or a replica without embedding
        memory, does nothing: a prefetch is never an error."""
        start = time.perf_counter()
        backend = self.registry.segmenter(req.backend)
        frames = self.frames(self.scene(req.scene_id), list(dict.fromkeys(req.frames)))
        embeddings = self._embeddings(req.scene_id, use_cache=True)
        work = _Work()
        target = (backend, embeddings) if embeddings is not None and isinstance(backend, ImageEncoder) else None
        if target is not None:
            encoder, kept = target
            for batch in _batches(frames, self.batch_size):
                computed = self._call(backend.name, "encode", len(batch),
                                      lambda batch=batch: encoder.encode(batch, kept))
                work.model_calls += 1 if computed else 0
                work.computed += computed
                work.hits += len(batch) - computed
        return EncodeResponse(backend=backend.name, model=backend.model_id, encoded=work.computed, held=work.hits,
                              reusable=target is not None, accounting=self._accounting(work, len(frames), start))

    def segment_points(self, req: SegmentPointsRequest) -> SegmentPointsResponse:
        start = time.perf_counter()
        backend = self.registry.pointer(req.backend)
        scene = self.scene(req.scene_id)
        frames = self.frames(scene, [p.frame for p in req.prompts])
        queries = [
            PointQuery(points=[(float(u), float(v)) for u, v in p.points],
                       labels=list(p.labels) if p.labels is not None else [1] * len(p.points),
                       box_xyxy=_box(p.box_xyxy) if p.box_xyxy is not None else None)
            for p in req.prompts
        ]
        keys = [frame_key(cache_key(backend=backend.identity, points=q.points, labels=q.labels, box=q.box_xyxy), f)
                for q, f in zip(queries, frames, strict=True)]
        work = _Work()
        embeddings = self._embeddings(req.scene_id, req.use_cache)
        answers: dict[int, tuple[Instance | None, bool]] = {}
        todo: list[int] = []
        for i, (f, key) in enumerate(zip(frames, keys, strict=True)):
            hit = self.cache.get(scene.scene_id, backend.name, "points", f.record.index, key) if req.use_cache else None
            if hit is not None:
                answers[i] = (hit.instances[0] if hit.instances else None, True)
                work.hits += 1
                CACHE_LOOKUPS.labels("segment_points", "hit").inc()
            else:
                todo.append(i)
                if req.use_cache:
                    CACHE_LOOKUPS.labels("segment_points", "miss").inc()
        for batch in frame_batches([f.record.index for f in frames], todo, self.batch_size):
            bf, bq = [frames[i] for i in batch], [queries[i] for i in batch]
            n_images = len({f.record.index for f in bf})
            dets = self._call(backend.name, "segment_points", n_images,
                              lambda bf=bf, bq=bq: backend.segment_points(bf, bq, embeddings=embeddings))
            work.model_calls += 1
            work.computed += n_images
            for i, d in zip(batch, dets, strict=True):
                entry = self._entry(frames[i], backend.name, "points", keys[i], [d] if d is not None else [], True)
                answers[i] = (entry.instances[0] if entry.instances else None, False)
        results = []
        for i, f in enumerate(frames):
            inst, cached = answers[i]
            results.append(PointMask(frame=f.record.index, score=inst.score if inst else 0.0,
                                     mask=inst.mask if inst else None, box_xyxy=inst.box_xyxy if inst else None,
                                     area=inst.area if inst else 0, cached=cached))
        return SegmentPointsResponse(backend=backend.name, model=backend.model_id, results=results,
                                     accounting=self._accounting(work, len(frames), start))

    def marks(self, req: MarksRequest) -> MarksResponse:
        frame = self.frames(self.scene(req.scene_id), [req.frame])[0]
        try:
            image = frame.image
        except FrameReadError as exc:
            raise InvalidInput(str(exc), code="image_unreadable") from exc
        specs = [MarkSpec(m.id, _box(m.box_xyxy), self._read_mask(m.mask) if m.mask else None)
                 for m in req.marks]
        png = _png(np.asarray(render_marks(image, specs, req.style)))
        if req.out is not None:
            path = resolve_ref(self.data_root, req.out, must_exist=False)
        else:
            digest = hashlib.sha256(req.model_dump_json().encode()).hexdigest()[:16]
            path = self.data_root / CACHE_DIR / req.scene_id / "marks" / f"{req.frame:05d}_{req.style}_{digest}.png"
        atomic_write_bytes(path, png)
        h, w = image.shape[:2]
        return MarksResponse(image=to_ref(self.data_root, path), width=w, height=h)

    def box_views(self, req: BoxViewsRequest) -> BoxViewsResponse:
        """The job's box picture from corners the agent had projected (the agent never touches pixels)."""
        frames = self.frames(self.scene(req.scene_id), [v.frame for v in req.views])
        try:
            specs = [BoxViewSpec(v.frame, f.image, v.pixels, v.depths) for v, f in zip(req.views, frames, strict=True)]
        except FrameReadError as exc:
            raise InvalidInput(str(exc), code="image_unreadable") from exc
        sheet = render_box_views(specs, req.edges)
        if req.out is not None:
            path = resolve_ref(self.data_root, req.out, must_exist=False)
        else:
            digest = hashlib.sha256(req.model_dump_json().encode()).hexdigest()[:16]
            path = self.data_root / CACHE_DIR / req.scene_id / "box_views" / f"{digest}.png"
        atomic_write_bytes(path, _png(np.asarray(sheet)))
        return BoxViewsResponse(image=to_ref(self.data_root, path), width=sheet.width, height=sheet.height)

    def _read_mask(self, ref: str) -> np.ndarray:
        img = cv2.imread(str(resolve_ref(self.data_root, ref)), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InvalidInput(f"unreadable mask {ref}", code="image_unreadable", details={"ref": ref})
        return img > 127


def _box(xyxy: Sequence[float]) -> tuple[float, float, float, float]:
    """A contract box (a list of four, checked by the model) as the backends' tuple."""
    x0, y0, x1, y1 = xyxy
    return (x0, y0, x1, y1)


def _png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


__all__ = ["CACHE_LOOKUPS", "VisionService", "frame_batches", "norm_prompt"]
