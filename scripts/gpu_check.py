"""GPU check: every vision backend and the in-process VLM backend from the tiny checkpoints, in bf16, batches 1/4/8.

Run on a host with an NVIDIA GPU (`make gpu-check`, or `python scripts/gpu_check.py`): the tiny checkpoints are
built in the published repositories' layouts (tab_sim.checkpoints, no download), loaded through the production
loaders on `cuda` in bfloat16, and run on 1296x968 frames in batches of 1, 4 and 8 (for the VLM: 1, 4 and 8
images in one call). It checks the weights really sit on the GPU in bf16 and reports per backend the
milliseconds per frame of each batch and the peak GPU memory. Without a GPU it runs on the CPU in float32 and
says so (a check of the code path, not of GPU speed). The last stdout line is one JSON object. The numbers are
the overhead of our code around a model (pre/post-processing, transfers), not a real model's speed.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from PIL import Image

from tab_common.resources import peak_memory_mib
from tab_sim.checkpoints import QwenFamily, save_qwen_vl, save_vision_checkpoints
from tab_vision.backends.base import PointQuery
from tab_vision.backends.hf import MODEL_BACKENDS
from tab_vision.backends.loader import Placement, resolve_placement
from tab_vlm.backends.base import ChatCall, ImagePart, Message
from tab_vlm.backends.transformers import TransformersBackend
from tab_vlm.config import Settings as VLMSettings

BATCHES = (1, 4, 8)
H, W = 968, 1296


def _frames(n: int) -> list[Any]:
    """Stand-ins of FrameInput: distinct (scene, index) keys and a decoded 1296x968 colour image each."""
    rng = np.random.default_rng(n)
    return [SimpleNamespace(scene=SimpleNamespace(scene_id="gpu-check"), record=SimpleNamespace(index=i),
                            image=rng.integers(0, 255, (H, W, 3), dtype=np.uint8)) for i in range(n)]


def _sync(on_gpu: bool) -> None:
    if on_gpu:
        torch.cuda.synchronize()


def _timed(fn: Any, on_gpu: bool) -> float:
    fn()  # warm: lazy initialisation and kernel selection are not what is measured
    _sync(on_gpu)
    start = time.perf_counter()
    fn()
    _sync(on_gpu)
    return time.perf_counter() - start


def _vision_call(name: str, backend: Any, frames: list[Any]) -> Any:
    if name == "sam3":
        return lambda: backend.segment(frames, "chair", 0.0, True)
    if name == "groundingdino":
        return lambda: backend.detect(frames, "chair", 0.0, 0.0)
    queries = [PointQuery(points=[(W / 2, H / 2)], labels=[1])] * len(frames)
    return lambda: backend.segment_points(frames, queries)


def _check_placement(model: torch.nn.Module, placement: Placement) -> None:
    param = next(model.parameters())
    if param.device.type != placement.device.type or param.dtype != placement.dtype:
        raise SystemExit(f"weights on {param.device}/{param.dtype}, expected {placement.device}/{placement.dtype}")


def _vision(root: Path, placement: Placement, on_gpu: bool) -> dict[str, Any]:
    folders = save_vision_checkpoints(root / "vision")
    out: dict[str, Any] = {}
    for name, folder in folders.items():
        backend = MODEL_BACKENDS[name](str(folder), placement, local_files_only=True)
        _check_placement(backend.model, placement)
        backend.warmup()
        if on_gpu:
            torch.cuda.reset_peak_memory_stats()
        ms = {f"batch_{n}": round(_timed(_vision_call(name, backend, _frames(n)), on_gpu) * 1000 / n, 2)
              for n in BATCHES}
        out[name] = {"ms_per_frame": ms, "peak_mib": round(peak_memory_mib(placement.device_name), 1)}
        print(f"{name}: {ms}", file=sys.stderr)
        del backend
    return out


def _jpeg(seed: int) -> ImagePart:
    img = Image.fromarray(np.random.default_rng(seed).integers(0, 255, (H, W, 3), dtype=np.uint8))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=90)
    return ImagePart(jpeg=buf.getvalue(), width=W, height=H)


def _vlm(root: Path, placement: Placement, on_gpu: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    families: tuple[QwenFamily, ...] = ("qwen2_5_vl", "qwen3_vl")
    for family in families:
        folder = save_qwen_vl(root / family, family, answer_yes=True)
        settings = VLMSettings(backend="transformers", model=str(folder), device=placement.device_name,
                               dtype=placement.dtype_name)
        backend = TransformersBackend.load(settings)
        _check_placement(backend._model, placement)
        if on_gpu:
            torch.cuda.reset_peak_memory_stats()
        ms = {}
        for n in BATCHES:
            call = ChatCall((Message("user", (*(_jpeg(i) for i in range(n)), "Is there a chair? yes or no")),),
                            max_tokens=1)
            run = lambda c=call, b=backend: asyncio.run(b.complete(c))  # noqa: E731 - a timed thunk
            ms[f"images_{n}"] = round(_timed(run, on_gpu) * 1000 / n, 2)
        peak = round(peak_memory_mib(placement.device_name), 1)
        out[f"transformers_{family}"] = {"ms_per_image": ms, "peak_mib": peak}
        print(f"{family}: {ms}", file=sys.stderr)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="'auto' (cuda when visible), 'cuda:N' or 'cpu'")
    args = parser.parse_args()
    placement = resolve_placement(args.device, "auto")
    on_gpu = placement.device.type == "cuda"
    name = torch.cuda.get_device_name(placement.device) if on_gpu else None
    if not on_gpu:
        print("no CUDA device: running on CPU in float32 (a check of the code path, not of GPU speed)",
              file=sys.stderr)
    report: dict[str, Any] = {"device": placement.device_name, "gpu": name, "dtype": placement.dtype_name,
                              "torch": torch.__version__, "frame": f"{W}x{H}",
                              "peak_mib_is": "cuda max_memory_allocated" if on_gpu else "process peak RSS"}
    with tempfile.TemporaryDirectory() as tmp:
        report["vision"] = _vision(Path(tmp), placement, on_gpu)
        report["vlm"] = _vlm(Path(tmp), placement, on_gpu)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
