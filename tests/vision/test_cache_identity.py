"""The result cache keys on each backend's identity: differently configured backends never share entries."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from safetensors.torch import load_file, save_file

from tab_schemas.vision import PointPrompt, SegmentPointsRequest, SegmentRequest
from tab_sim.mini_scene import MINI_ID
from tab_vision.backends.hf import Sam3TextBackend
from tab_vision.backends.loader import resolve_placement
from tab_vision.backends.oracle import OracleBackend, OracleConfig
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.service import VisionService, frame_batches


@pytest.fixture
def root(tmp_path: Path, mini_root: Path) -> Path:
    dst = tmp_path / "data"
    shutil.copytree(mini_root, dst, ignore=shutil.ignore_patterns("cache"))
    return dst


def _service(root: Path, config: OracleConfig) -> VisionService:
    """A fresh replica (own registry, own oracle instance) on the shared data root."""
    registry = BackendRegistry(Settings(TAB_DATA_DIR=root, backends=[]))
    registry.add(OracleBackend(config))
    return VisionService(root, registry)


SEG = SegmentRequest(scene_id=MINI_ID, frames=[0, 1, 2], prompt="chair", threshold=0.0)
POINTS = SegmentPointsRequest(scene_id=MINI_ID, prompts=[PointPrompt(frame=0, points=[[50, 150]]),
                                                         PointPrompt(frame=1, points=[[240, 150]])])


def test_two_oracle_configurations_do_not_share_cache_entries_and_one_configuration_does(root: Path) -> None:
    clean = OracleConfig()
    noisy = OracleConfig(mask_px=3, spill_px=2, miss_rate=0.3, false_positive_rate=1.0, score_jitter=0.1, seed=5)
    first = _service(root, clean).segment(SEG)
    other = _service(root, noisy).segment(SEG)
    again = _service(root, OracleConfig()).segment(SEG)
    assert first.accounting.cache_hits == 0 and other.accounting.cache_hits == 0
    assert again.accounting.cache_hits == 3 and again.results == [r.model_copy(update={"cached": True})
                                                                  for r in first.results]
    # the noisy answers are the noisy simulator's own (dilated masks, an added false positive), not the clean ones
    assert [len(r.instances) for r in other.results] != [len(r.instances) for r in first.results]
    assert other.results[0].instances[0].area > first.results[0].instances[0].area
    noisy_again = _service(root, noisy).segment(SEG)
    assert noisy_again.accounting.cache_hits == 3 and noisy_again.results[0].instances == other.results[0].instances

    p_clean = _service(root, clean).segment_points(POINTS)
    p_dilated = _service(root, OracleConfig(mask_px=4)).segment_points(POINTS)
    assert p_dilated.accounting.cache_hits == 0 and p_dilated.results[0].area > p_clean.results[0].area
    assert _service(root, OracleConfig(mask_px=4)).segment_points(POINTS).accounting.cache_hits == 2


@pytest.mark.parametrize(
    "change",
    [{"seed": 1}, {"mask_px": 1}, {"spill_px": 1}, {"miss_rate": 0.1}, {"false_positive_rate": 0.1}, {"score": 0.8},
     {"false_positive_score": 0.5}, {"score_jitter": 0.1}, {"min_pixels": 5}, {"profile": "perfect"}],
)
def test_every_imperfection_setting_changes_the_oracle_identity(change: dict[str, float]) -> None:
    assert OracleBackend(OracleConfig(**change)).identity != OracleBackend().identity


def test_latency_settings_leave_the_oracle_identity_alone() -> None:
    slow = OracleBackend(OracleConfig(batch_cost_s=0.5, frame_cost_s=0.1))
    assert slow.identity == OracleBackend().identity == OracleBackend(OracleConfig()).identity
    assert slow.identity.startswith("oracle-simulator@")


def test_model_identity_follows_weights_and_output_settings_not_dtype_or_path(
    tiny_dirs: dict[str, Path], tmp_path: Path
) -> None:
    src = tiny_dirs["sam3"]
    copy = tmp_path / "elsewhere"
    shutil.copytree(src, copy)
    fp32 = Sam3TextBackend(str(src), resolve_placement("cpu", "float32"), local_files_only=True)
    bf16 = Sam3TextBackend(str(copy), resolve_placement("cpu", "bfloat16"), local_files_only=True)
    assert fp32.identity == bf16.identity and fp32.identity.startswith("sam3:Sam3Model@")
    other_mask = Sam3TextBackend(str(src), resolve_placement("cpu", "float32"), mask_threshold=0.6,
                                 local_files_only=True)
    other_dedupe = Sam3TextBackend(str(src), resolve_placement("cpu", "float32"), dedupe_iou=0.5,
                                   local_files_only=True)
    assert len({fp32.identity, other_mask.identity, other_dedupe.identity}) == 3
    weights = load_file(copy / "model.safetensors")
    name = next(iter(weights))
    weights[name] = weights[name] + 1.0  # fine-tuned weights: same architecture, same path, other answers
    save_file(weights, copy / "model.safetensors", metadata={"format": "pt"})
    retrained = Sam3TextBackend(str(copy), resolve_placement("cpu", "float32"), local_files_only=True)
    assert retrained.identity != fp32.identity


def test_frame_batches_keep_a_frames_prompts_together() -> None:
    frames = [3, 1, 3, 2, 1, 5]
    assert frame_batches(frames, range(6), 2) == [[0, 2, 1, 4], [3, 5]]
    assert frame_batches(frames, [1, 2, 5], 8) == [[1, 2, 5]]
    assert frame_batches(frames, [0, 2], 1) == [[0, 2]]  # two prompts on one frame never split across calls
