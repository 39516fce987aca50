"""Reused image embeddings (tab_vision.embeddings): the same answers with less vision-encoder work, in the model
backends, the service and the oracle's latency model; and never across generations, models or opted-out calls."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch

from tab_scenes.store import load_scene
from tab_schemas.vision import EncodeRequest, PointPrompt, SegmentPointsRequest, SegmentRequest
from tab_sim.latency import VISION_FRAME_S, VISION_HEAD_FRAME_S, sam3_head_share
from tab_sim.mini_scene import MINI_ID
from tab_vision.backends.base import FrameInput, PointQuery
from tab_vision.backends.oracle import SAM3_EMBEDDING_BYTES, SAM3_TRUNK, OracleBackend, OracleConfig
from tab_vision.backends.registry import BackendRegistry
from tab_vision.cache import CACHE_DIR
from tab_vision.embeddings import EmbeddingCache, SceneEmbeddings
from tab_vision.service import VisionService


@pytest.fixture
def root(tmp_path: Path, mini_root: Path) -> Path:
    dst = tmp_path / "data"
    shutil.copytree(mini_root, dst, ignore=shutil.ignore_patterns("cache"))
    return dst


def _frames(root: Path, indices: tuple[int, ...] = (0, 1)) -> list[FrameInput]:
    scene = load_scene(root, MINI_ID)
    return [FrameInput(root, scene, scene.frames[i]) for i in indices]


@contextmanager
def _encoder_passes(module: torch.nn.Module) -> Iterator[list[int]]:
    """Images put through `module` (a ViT trunk or a whole vision encoder), per forward pass."""
    passes: list[int] = []
    hook = module.register_forward_hook(lambda _m, args, _o: passes.append(int(args[0].shape[0])))
    try:
        yield passes
    finally:
        hook.remove()


def _trunk(backend: object) -> torch.nn.Module:
    return backend.model.vision_encoder.backbone  # type: ignore[attr-defined]


def test_the_cache_holds_its_capacity_in_bytes_least_recently_used_out_first() -> None:
    cache = EmbeddingCache(capacity_bytes=300)
    for key in "abc":
        cache.put(key, key.upper(), 100)
    assert cache.get("a") == "A"  # a is now the most recent
    cache.put("d", "D", 100)
    assert (cache.get("b"), cache.get("a"), cache.get("c"), cache.get("d")) == (None, "A", "C", "D")
    assert cache.used_bytes == 300 and len(cache) == 3
    cache.put("huge", "X", 301)  # larger than the whole cache: not kept, nothing evicted for it
    assert cache.get("huge") is None and len(cache) == 3


def test_keys_separate_models_generations_and_frame_contents(root: Path) -> None:
    cache = EmbeddingCache(1 << 20)
    f0, f1 = _frames(root)
    old, new = SceneEmbeddings(cache, MINI_ID, "gen-1"), SceneEmbeddings(cache, MINI_ID, "gen-2")
    old.put("sam3", f0, "e0", 10)
    assert old.get("sam3", f0) == "e0"
    assert old.get("sam3_tracker", f0) is None and old.get("sam3", f1) is None and new.get("sam3", f0) is None
    (root / f0.record.color).write_bytes((root / f1.record.color).read_bytes())  # other image, same index
    assert old.get("sam3", f0) is None


def test_sam3_text_reuses_a_frames_embedding_for_another_prompt_with_unchanged_answers(
    tiny_registry: BackendRegistry, root: Path
) -> None:
    sam3 = tiny_registry.segmenter("sam3")
    frames = _frames(root)
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    with _encoder_passes(_trunk(sam3)) as passes:
        first = sam3.segment(frames, "red chair", 0.0, True, embeddings=embeddings)
        assert passes == [2]
        mixed = sam3.segment(_frames(root, (1, 2)), "table", 0.0, True, embeddings=embeddings)
        assert passes == [2, 1]  # frame 1 reused, only frame 2 encoded
        reused = sam3.segment(frames, "table", 0.0, True, embeddings=embeddings)
        assert passes == [2, 1]
    for got, want in ((first, sam3.segment(frames, "red chair", 0.0, True)),
                      (reused, sam3.segment(frames, "table", 0.0, True)),
                      (mixed, sam3.segment(_frames(root, (1, 2)), "table", 0.0, True))):
        assert [len(r) for r in got] == [len(r) for r in want]
        for a, b in zip((d for r in got for d in r), (d for r in want for d in r), strict=True):
            assert a.score == pytest.approx(b.score, abs=1e-5) and np.array_equal(a.mask, b.mask)


@pytest.mark.parametrize("name", ["sam3_tracker", "sam"])
def test_point_models_reuse_a_frames_embedding_with_unchanged_answers(
    tiny_registry: BackendRegistry, root: Path, name: str
) -> None:
    backend = tiny_registry.pointer(name)
    f0, f1 = _frames(root)
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    queries = [PointQuery(points=[(50.0, 150.0)], labels=[1]), PointQuery(points=[(240.0, 150.0)], labels=[1])]
    encoder = _trunk(backend) if name == "sam3_tracker" else backend.model.vision_encoder
    with _encoder_passes(encoder) as passes:
        backend.segment_points([f0], queries[:1], embeddings=embeddings)
        got = backend.segment_points([f0, f1], queries, embeddings=embeddings)
    assert passes == [1, 1]  # the second call encodes frame 1 only
    want = backend.segment_points([f0, f1], queries)
    for a, b in zip(got, want, strict=True):
        assert a is not None and b is not None
        assert a.score == pytest.approx(b.score, abs=1e-5) and np.array_equal(a.mask, b.mask)


def test_text_and_point_prompts_share_sam3s_one_trunk(tiny_registry: BackendRegistry, root: Path) -> None:
    sam3, tracker = tiny_registry.segmenter("sam3"), tiny_registry.pointer("sam3_tracker")
    assert sam3.weights == tracker.weights  # one checkpoint folder
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    frames = _frames(root)
    query = [PointQuery(points=[(50.0, 150.0)], labels=[1])] * 2
    with _encoder_passes(_trunk(sam3)) as text_passes, _encoder_passes(_trunk(tracker)) as point_passes:
        sam3.segment(frames, "chair", 0.0, True, embeddings=embeddings)
        got = tracker.segment_points(frames, query, embeddings=embeddings)
    assert (text_passes, point_passes) == ([2], [])  # the tracker ran its neck and head only
    want = tracker.segment_points(frames, query)
    for a, b in zip(got, want, strict=True):
        assert a is not None and b is not None
        assert a.score == pytest.approx(b.score, abs=1e-5) and np.array_equal(a.mask, b.mask)


def test_the_service_reuses_embeddings_only_when_allowed_and_a_cleared_scene_cache_starts_over(
    tiny_registry: BackendRegistry, root: Path
) -> None:
    service = VisionService(root, tiny_registry, embedding_cache_mb=1024)
    sam3 = _trunk(tiny_registry.segmenter("sam3"))

    def seg(prompt: str, use_cache: bool = True) -> None:
        service.segment(SegmentRequest(scene_id=MINI_ID, backend="sam3", frames=[0, 1], prompt=prompt,
                                       threshold=0.0, use_cache=use_cache))

    with _encoder_passes(sam3) as passes:
        seg("chair")
        seg("lamp")  # another prompt: a result-cache miss, but both embeddings are reused
        assert passes == [2]
        seg("sofa", use_cache=False)  # the authors' schedule: neither reads nor keeps embeddings
        assert passes == [2, 2]
        shutil.rmtree(root / CACHE_DIR / MINI_ID)  # what a benchmark's cold query does
        seg("lamp")
        assert passes == [2, 2, 2]
    tracker = _trunk(tiny_registry.pointer("sam3_tracker"))
    with _encoder_passes(tracker) as passes:
        for _ in range(2):
            service.segment_points(SegmentPointsRequest(
                scene_id=MINI_ID, backend="sam3_tracker", use_cache=False,
                prompts=[PointPrompt(frame=0, points=[[50, 150]])]))
    assert passes == [1, 1]  # use_cache false: the tracker encodes the frame again too
    off = VisionService(root, tiny_registry, embedding_cache_mb=0)
    with _encoder_passes(sam3) as passes:
        for prompt in ("desk", "bed"):
            off.segment(SegmentRequest(scene_id=MINI_ID, backend="sam3", frames=[0], prompt=prompt, threshold=0.0))
    assert passes == [1, 1]


def test_encoding_ahead_leaves_the_prompts_only_their_heads_with_unchanged_answers(
    tiny_registry: BackendRegistry, root: Path
) -> None:
    service = VisionService(root, tiny_registry, embedding_cache_mb=1024)
    sam3, tracker = _trunk(tiny_registry.segmenter("sam3")), _trunk(tiny_registry.pointer("sam3_tracker"))
    want = VisionService(root, tiny_registry).segment(SegmentRequest(
        scene_id=MINI_ID, backend="sam3", frames=[0, 1], prompt="chair", threshold=0.0))
    with _encoder_passes(sam3) as text_passes, _encoder_passes(tracker) as point_passes:
        out = service.encode(EncodeRequest(scene_id=MINI_ID, backend="sam3", frames=[0, 1, 1]))
        again = service.encode(EncodeRequest(scene_id=MINI_ID, backend="sam3", frames=[1, 2]))
        got = service.segment(SegmentRequest(scene_id=MINI_ID, backend="sam3", frames=[0, 1], prompt="chair",
                                             threshold=0.0))
        service.segment_points(SegmentPointsRequest(scene_id=MINI_ID, backend="sam3_tracker",
                                                    prompts=[PointPrompt(frame=2, points=[[50, 150]])]))
    assert (out.encoded, out.held, out.reusable, out.accounting.images) == (2, 0, True, 2)
    assert (again.encoded, again.held) == (1, 1)
    assert (text_passes, point_passes) == ([2, 1], [])  # the prompts ran their heads only
    for a, b in zip(got.results, want.results, strict=True):
        assert [(i.score, i.box_xyxy, i.area) for i in a.instances] == [(i.score, i.box_xyxy, i.area)
                                                                         for i in b.instances]


def test_encoding_ahead_is_a_no_op_where_nothing_is_kept(tiny_registry: BackendRegistry, root: Path) -> None:
    off = VisionService(root, tiny_registry, embedding_cache_mb=0)
    with _encoder_passes(_trunk(tiny_registry.segmenter("sam3"))) as passes:
        out = off.encode(EncodeRequest(scene_id=MINI_ID, backend="sam3", frames=[0]))
    assert (passes, out.encoded, out.reusable, out.accounting.model_calls) == ([], 0, False, 0)


def test_the_oracle_charges_a_full_frame_to_encode_and_the_head_after(root: Path) -> None:
    oracle = OracleBackend(OracleConfig(batch_cost_s=0.06, frame_cost_s=0.03, head_frame_cost_s=0.004))
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    frames = _frames(root)
    assert oracle.encode(frames, embeddings) == 2
    assert oracle.encode(frames, embeddings) == 0  # held: no modeled GPU time at all
    assert oracle.batch_cost(frames, embeddings, SAM3_TRUNK) == pytest.approx(0.06 + 2 * 0.004)


def test_the_oracle_charges_the_head_only_for_a_reused_trunk(root: Path) -> None:
    oracle = OracleBackend(OracleConfig(batch_cost_s=0.06, frame_cost_s=0.03, head_frame_cost_s=0.004))
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    f0, f1, f2 = _frames(root, (0, 1, 2))
    assert oracle.batch_cost([f0, f1], embeddings, "vit") == pytest.approx(0.06 + 2 * 0.03)
    assert oracle.batch_cost([f0, f1, f2], embeddings, "vit") == pytest.approx(0.06 + 2 * 0.004 + 0.03)
    assert oracle.batch_cost([f0, f0], embeddings, "other") == pytest.approx(0.06 + 0.03)  # another encoder
    assert oracle.batch_cost([f0, f1]) == pytest.approx(0.06 + 2 * 0.03)  # no reuse allowed
    unset = OracleBackend(OracleConfig(batch_cost_s=0.06, frame_cost_s=0.03))
    assert unset.batch_cost([f0], embeddings, "vit") == unset.batch_cost([f0], embeddings, "vit") == 0.09
    small = SceneEmbeddings(EmbeddingCache(SAM3_EMBEDDING_BYTES), MINI_ID, "g")  # room for one frame
    oracle.batch_cost([f0, f1], small, "vit")
    assert oracle.batch_cost([f0], small, "vit") == pytest.approx(0.09)  # f0 was evicted by f1


def test_the_oracles_text_and_point_prompts_share_one_trunk(root: Path) -> None:
    oracle = OracleBackend(OracleConfig(batch_cost_s=0.0, frame_cost_s=0.03, head_frame_cost_s=0.004))
    embeddings = SceneEmbeddings(EmbeddingCache(1 << 30), MINI_ID, "g")
    frames = _frames(root)
    oracle.segment(frames, "chair", 0.5, True, embeddings=embeddings)
    assert oracle.batch_cost(frames, embeddings, SAM3_TRUNK) == pytest.approx(2 * 0.004)  # what segment_points pays


def test_the_head_cost_is_at_least_the_head_share_of_sam3s_compute() -> None:
    share = sam3_head_share()
    assert 0.08 < share < 0.13  # the published configuration puts ~90% of a frame in the ViT trunk
    assert share <= VISION_HEAD_FRAME_S / VISION_FRAME_S  # rounded up, never kinder than the arithmetic
