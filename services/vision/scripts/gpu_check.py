"""GPU check of the vision backends: device selection, bf16 and batching, with the tiny random models.

Run on a GPU host (`python services/vision/scripts/gpu_check.py`): it loads each tiny model through the
production loader on `cuda` in bf16 when a GPU is visible (on `cpu` in fp32 otherwise, and says so), runs
batches of 1, 4 and 8 frames through every backend and prints per-backend frames/s and peak GPU memory.
The last stdout line is one JSON object. No weights are downloaded.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from tab_vision.backends.base import PointQuery
from tab_vision.backends.hf import MODEL_BACKENDS
from tab_vision.backends.loader import resolve_placement
from tab_vision.tiny import TINY_KINDS, save_tiny


class _Frame:
    """Stand-in for FrameInput: a decoded 1296x968 colour image."""

    def __init__(self, seed: int) -> None:
        self.image = np.random.default_rng(seed).integers(0, 255, (968, 1296, 3), dtype=np.uint8)


def _run(name: str, backend: object, frames: list[_Frame]) -> None:
    if name == "sam3":
        backend.segment(frames, "chair", 0.0, True)
    elif name == "groundingdino":
        backend.detect(frames, "chair", 0.0, 0.0)
    else:
        backend.segment_points(frames, [PointQuery(points=[(648.0, 484.0)], labels=[1])] * len(frames))


def main() -> None:
    placement = resolve_placement("auto", "auto")
    on_gpu = placement.device.type == "cuda"
    if on_gpu:
        print(f"GPU: {torch.cuda.get_device_name(placement.device)}; running in {placement.dtype_name}")  # noqa: T201 - script output
    else:
        print("no CUDA device visible: running on CPU in float32 (this checks the code path, not GPU speed)")  # noqa: T201 - script output
    report: dict[str, object] = {"device": placement.device_name, "dtype": placement.dtype_name,
                                 "gpu": torch.cuda.get_device_name(placement.device) if on_gpu else None}
    with tempfile.TemporaryDirectory() as tmp:
        for name in TINY_KINDS:
            backend = MODEL_BACKENDS[name](str(save_tiny(name, Path(tmp) / name)), placement, local_files_only=True)
            param = next(backend.model.parameters())
            assert param.device.type == placement.device.type and param.dtype == placement.dtype
            backend.warmup()
            if on_gpu:
                torch.cuda.reset_peak_memory_stats()
            fps = {}
            for batch in (1, 4, 8):
                frames = [_Frame(i) for i in range(batch)]
                _run(name, backend, frames)
                if on_gpu:
                    torch.cuda.synchronize()
                start = time.perf_counter()
                _run(name, backend, frames)
                if on_gpu:
                    torch.cuda.synchronize()
                fps[f"batch_{batch}"] = round(batch / (time.perf_counter() - start), 2)
            peak = torch.cuda.max_memory_allocated() / 2**20 if on_gpu else None
            report[name] = {"frames_per_s": fps, "peak_mib": round(peak, 1) if peak is not None else None}
            print(f"{name}: {fps}", file=sys.stderr)  # noqa: T201 - script output
    print(json.dumps(report))  # noqa: T201 - script output


if __name__ == "__main__":
    main()
