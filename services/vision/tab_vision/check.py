"""`python -m tab_vision check`: does each configured model backend work with the weights it is pointed at?

For a user who has just downloaded weights: every configured model backend (TAB_VISION_BACKENDS, the oracle
simulator skipped) is loaded through the production loader and run once through the vision service on a real
frame of a registered scene (text segmentation, point + box prompts, or detection, by backend). One line per
backend gives load time, ms per frame, device, dtype, peak memory and what came back, and a picture of the masks
(or boxes) is written; a failure is one line saying why (missing files, wrong checkpoint or processor, a gated
repository without a token, masks at the wrong size). The last stdout line is one JSON object; the exit status is
non-zero when any backend failed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from tab_common.artifacts import resolve_ref
from tab_common.checkpoints import CheckpointError
from tab_common.resources import peak_memory_mib
from tab_scenes.io import read_color
from tab_scenes.pick import NoFrame, pick_frame
from tab_schemas.scene import FrameRecord, SceneModel
from tab_schemas.vision import DetectRequest, PointPrompt, SegmentPointsRequest, SegmentRequest
from tab_vision.backends.registry import BackendRegistry, build_backend
from tab_vision.config import Settings
from tab_vision.service import VisionService

_COLOURS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180)]


class CheckFailed(Exception):
    """One backend's failure; the message is the one line printed for it."""


@dataclass
class Outcome:
    name: str
    ok: bool
    line: str
    report: dict[str, Any]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if isinstance(exc, CheckpointError | CheckFailed) else f"{type(exc).__name__}: {text}"[:400]


def _run(service: VisionService, name: str, kinds: Sequence[str], scene: SceneModel, record: FrameRecord,
         prompt: str) -> tuple[list[tuple[str | None, tuple[float, ...]]], str]:
    """One request of the backend's kind; (mask ref or None, box) per result and a short summary."""
    sid, f = scene.scene_id, record.index
    w, h = scene.color_intrinsics.width, scene.color_intrinsics.height
    if "segment" in kinds:
        seg = service.segment(SegmentRequest(scene_id=sid, frames=[f], prompt=prompt, threshold=0.0, backend=name,
                                             use_cache=False))
        found = [(i.mask, tuple(i.box_xyxy)) for i in seg.results[0].instances]
        return found, f"{len(found)} instance(s) of {prompt!r} at threshold 0"
    if "segment_points" in kinds:
        prompts = [PointPrompt(frame=f, points=[[w / 2, h / 2]]),
                   PointPrompt(frame=f, box_xyxy=[w * 0.25, h * 0.25, w * 0.75, h * 0.75])]
        pts = service.segment_points(SegmentPointsRequest(scene_id=sid, prompts=prompts, backend=name,
                                                          use_cache=False))
        found = [(r.mask, tuple(r.box_xyxy or ())) for r in pts.results if r.mask]
        return found, f"{len(found)} of 2 prompts (centre point, centre box) gave a mask"
    det = service.detect(DetectRequest(scene_id=sid, frames=[f], prompt=prompt, threshold=0.0, text_threshold=0.0,
                                       backend=name, use_cache=False))
    found = [(None, tuple(i.box_xyxy)) for i in det.results[0].instances]
    return found, f"{len(found)} box(es) of {prompt!r} at threshold 0"


def _picture(data_root: Path, image: np.ndarray, found: list[tuple[str | None, tuple[float, ...]]],
             out: Path) -> None:
    """The frame with each mask tinted and each box outlined; raises CheckFailed on a mask of the wrong size."""
    canvas = image.astype(np.float32)
    h, w = image.shape[:2]
    for k, (ref, box) in enumerate(found):
        colour = np.array(_COLOURS[k % len(_COLOURS)], np.float32)
        if ref is not None:
            mask = cv2.imread(str(resolve_ref(data_root, ref)), cv2.IMREAD_GRAYSCALE)
            if mask is None or mask.shape != (h, w):
                got = "unreadable" if mask is None else f"{mask.shape[1]}x{mask.shape[0]}"
                raise CheckFailed(f"mask {ref} is {got}, the frame is {w}x{h}")
            canvas[mask > 0] = 0.5 * canvas[mask > 0] + 0.5 * colour
        if len(box) == 4:
            x1, y1, x2, y2 = (round(v) for v in box)
            cv2.rectangle(canvas, (x1, y1), (x2, y2), tuple(float(c) for c in colour), 2)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(canvas.clip(0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR))


def check_backend(name: str, settings: Settings, scene: SceneModel, record: FrameRecord, prompt: str,
                  out_dir: Path) -> Outcome:
    """Load, run twice (the second is timed) and picture one backend; never raises."""
    try:
        start = time.perf_counter()
        backend = build_backend(name, settings)
        load_s = time.perf_counter() - start
        if backend.device.startswith("cuda"):
            torch.cuda.reset_peak_memory_stats()
        registry = BackendRegistry(settings)
        registry.add(backend)
        service = VisionService(settings.data_dir, registry, batch_size=settings.batch_size,
                                embedding_cache_mb=settings.embedding_cache_mb)
        _run(service, name, backend.kinds, scene, record, prompt)
        start = time.perf_counter()
        found, summary = _run(service, name, backend.kinds, scene, record, prompt)
        ms = (time.perf_counter() - start) * 1000
        picture = out_dir / f"{name}.png"
        _picture(settings.data_dir, read_color(settings.data_dir, record), found, picture)
    except Exception as exc:  # every failure is reported as one line, and the other backends still run
        reason = _one_line(exc)
        return Outcome(name, False, f"FAIL {name}: {reason}", {"ok": False, "reason": reason})
    peak = peak_memory_mib(backend.device)
    report = {"ok": True, "model": backend.model_id, "device": backend.device, "dtype": backend.dtype,
              "load_s": round(load_s, 2), "ms_per_frame": round(ms, 1), "peak_mib": round(peak, 1),
              "results": len(found), "picture": str(picture)}
    line = (f"ok   {name}: {ms:.0f} ms/frame, loaded in {load_s:.1f} s, {backend.device} {backend.dtype}, "
            f"peak {peak:.0f} MiB, {summary} -> {picture}")
    return Outcome(name, True, line, report)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tab_vision check", description=__doc__.splitlines()[0])
    parser.add_argument("--backends", help="comma-separated backends (default: TAB_VISION_BACKENDS without oracle)")
    parser.add_argument("--scene", help="registered scene id (default: the first registered)")
    parser.add_argument("--frame", type=int, help="frame index (default: the scene's middle frame)")
    parser.add_argument("--prompt", default="chair", help="text prompt of the segment and detect runs")
    parser.add_argument("--out", type=Path, help="folder of the pictures (default: <TAB_DATA_DIR>/check/vision)")
    args = parser.parse_args(argv)
    overrides = {"backends": args.backends} if args.backends else {}
    try:
        settings = Settings(**overrides)
    except ValueError as exc:
        print(f"FAIL settings: {' '.join(str(exc).split())}")  # noqa: T201 - command output
        return 1
    names = [n for n in settings.backends if n != "oracle"]
    out_dir = args.out or settings.data_dir / "check" / "vision"
    outcomes: list[Outcome] = []
    try:
        if not names:
            raise CheckFailed("no model backend configured: set TAB_VISION_BACKENDS (e.g. sam3,sam3_tracker)")
        scene, record = pick_frame(settings.data_dir, args.scene, args.frame)
    except (CheckFailed, NoFrame) as exc:
        print(f"FAIL vision: {exc}")  # noqa: T201 - command output
        print(json.dumps({"ok": False, "reason": str(exc)}))  # noqa: T201 - command output
        return 1
    print(f"scene {scene.scene_id}, frame {record.index} "  # noqa: T201 - command output
          f"({scene.color_intrinsics.width}x{scene.color_intrinsics.height})", file=sys.stderr)
    for name in names:
        outcome = check_backend(name, settings, scene, record, args.prompt, out_dir)
        print(outcome.line)  # noqa: T201 - command output
        outcomes.append(outcome)
    ok = all(o.ok for o in outcomes)
    print(json.dumps({"ok": ok, "scene": scene.scene_id, "frame": record.index,  # noqa: T201 - command output
                      "backends": {o.name: o.report for o in outcomes}}))
    return 0 if ok else 1


__all__ = ["check_backend", "main"]
