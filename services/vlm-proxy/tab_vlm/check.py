"""`python -m tab_vlm check`: does the configured VLM (a server, or Qwen-VL in process) answer what the method asks?

Builds the configured backend (TAB_VLM_*), checks it is reachable, then sends one request of each kind the method
makes (query parse, scene filter, score, track verification, mark selection) through the proxy's service on a
real frame of a registered scene, and requires each reply to parse. The track verification carries
TAB_VLM_MAX_IMAGES pictures, the most one call may carry (a reference clip of all but one of them, as one video
unless TAB_VLM_CLIP_AS_VIDEO=false, and the full-size candidate), so a server whose `--limit-mm-per-prompt` or
`--max-model-len` is too small for that fails here, not in a job. One line per request kind gives its latency,
images and tokens; a failure is one line saying why (unreachable server, a model without image input, too many
images, context too small, an unparseable reply, a wrong checkpoint folder). The last stdout line is one JSON
object; the exit status is non-zero when anything failed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Any

from tab_common.checkpoints import CheckpointError
from tab_common.errors import ServiceError
from tab_common.resources import peak_memory_mib
from tab_schemas.vlm import (
    FrameImage,
    MarkBox,
    ParsedQuery,
    ParseQueryRequest,
    SceneFilterRequest,
    ScoreRequest,
    SelectMarkRequest,
    VerifyTrackRequest,
)
from tab_vlm.backends import VLMBackend, create_backend
from tab_vlm.config import Settings
from tab_vlm.images import ImageLoader
from tab_vlm.service import VLMService

QUERY = "the chair closest to the door"
PARSED = ParsedQuery(target_class="chair", attributes=[], conditions=["closest to the door"],
                     scene_feature="A room with a chair.")


def frame_ref(data_root: Path, scene_id: str | None, frame: int | None) -> tuple[str, int, int, int]:
    """(colour image ref, frame index, width, height) of a registered scene's frame (tab_scenes.pick)."""
    from tab_scenes.pick import pick_frame

    scene, record = pick_frame(data_root, scene_id, frame)
    return record.color, record.index, scene.color_intrinsics.width, scene.color_intrinsics.height


def _requests(ref: str, index: int, width: int, height: int, max_images: int
              ) -> list[tuple[str, Callable[[VLMService], Awaitable[Any]]]]:
    """One request per kind on the frame; the verification carries `max_images` images."""
    image = FrameImage(frame=index, image=ref)
    boxed = FrameImage(frame=index, image=ref, box_xyxy=[width * 0.3, height * 0.3, width * 0.6, height * 0.7])
    clip = [boxed] * min(max(max_images - 1, 1), 64)
    marks = [MarkBox(id=1, box_xyxy=[0, 0, width / 2, height / 2]),
             MarkBox(id=2, box_xyxy=[width / 2, height / 2, width, height])]
    return [
        ("parse_query", lambda s: s.parse_query(ParseQueryRequest(query=QUERY))),
        ("scene_filter", lambda s: s.scene_filter(SceneFilterRequest(query=QUERY, parsed=PARSED, frames=[image]))),
        ("score", lambda s: s.score(ScoreRequest(query=QUERY, parsed=PARSED, frames=[image]))),
        ("verify_track", lambda s: s.verify_track(VerifyTrackRequest(query=QUERY, parsed=PARSED,
                                                                     reference_clip=clip, candidate=image))),
        ("select_mark", lambda s: s.select_mark(SelectMarkRequest(query=QUERY, parsed=PARSED, image=image,
                                                                  marks=marks))),
    ]


def _statuses(response: Any) -> tuple[list[str], list[str | None]]:
    results = getattr(response, "results", None) or [response]
    return [r.status for r in results], [r.raw for r in results]


async def run_check(settings: Settings, backend: VLMBackend, ref: str, index: int, width: int, height: int
                    ) -> tuple[bool, list[str], dict[str, Any]]:
    """(all ok, one line per step, JSON report) for a built backend."""
    ok, detail = await backend.ready()
    lines = [f"{'ok  ' if ok else 'FAIL'} server: {detail}"]
    report: dict[str, Any] = {"backend": backend.name, "model": settings.model, "ready": ok, "kinds": {}}
    if not ok:
        return False, lines, report
    images = ImageLoader(settings.data_dir, max_pixels=settings.max_pixels, quality=settings.jpeg_quality,
                         cache_size=settings.image_cache_size)
    service = VLMService(settings, backend, images)
    all_ok = True
    for kind, send in _requests(ref, index, width, height, settings.max_images):
        start = time.perf_counter()
        try:
            response = await send(service)
        except ServiceError as exc:
            reason = " ".join(str(exc).split())
            lines.append(f"FAIL {kind}: {reason}")
            report["kinds"][kind] = {"ok": False, "reason": reason}
            all_ok = False
            continue
        ms = (time.perf_counter() - start) * 1000
        statuses, raws = _statuses(response)
        acc = response.accounting
        bad = [raw for status, raw in zip(statuses, raws, strict=True) if status != "ok"]
        if bad:
            reason = f"the reply did not parse ({', '.join(statuses)}): {str(bad[0])[:120]!r}"
            lines.append(f"FAIL {kind}: {reason}")
            report["kinds"][kind] = {"ok": False, "reason": reason}
            all_ok = False
            continue
        lines.append(f"ok   {kind}: {ms:.0f} ms, {acc.images} image(s), {acc.prompt_tokens} prompt + "
                     f"{acc.completion_tokens} completion tokens")
        report["kinds"][kind] = {"ok": True, "ms": round(ms, 1), "images": acc.images,
                                 "prompt_tokens": acc.prompt_tokens, "completion_tokens": acc.completion_tokens}
    device = getattr(backend, "device", None)
    if device is not None:  # in process: this host holds the model
        report["peak_mib"] = round(peak_memory_mib(device), 1)
        lines.append(f"peak memory {report['peak_mib']:.0f} MiB on {device}")
    return all_ok, lines, report


async def _main(args: argparse.Namespace) -> int:
    try:
        settings = Settings()
        ref, index, width, height = frame_ref(settings.data_dir, args.scene, args.frame)
    except (LookupError, ValueError) as exc:
        reason = " ".join(str(exc).split())
        print(f"FAIL vlm: {reason}")  # noqa: T201 - command output
        print(json.dumps({"ok": False, "reason": reason}))  # noqa: T201 - command output
        return 1
    try:
        backend = create_backend(settings)
    except CheckpointError as exc:
        reason = str(exc)
    except Exception as exc:  # a backend that cannot be built is reported in one line, not a traceback
        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:400]
    else:
        try:
            ok, lines, report = await run_check(settings, backend, ref, index, width, height)
        finally:
            await backend.aclose()
        for line in lines:
            print(line)  # noqa: T201 - command output
        print(json.dumps({"ok": ok, "frame": {"image": ref, "frame": index}, **report}))  # noqa: T201
        return 0 if ok else 1
    print(f"FAIL {settings.backend} backend: {reason}")  # noqa: T201 - command output
    print(json.dumps({"ok": False, "reason": reason}))  # noqa: T201 - command output
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tab_vlm check", description=__doc__.splitlines()[0])
    parser.add_argument("--scene", help="registered scene id (default: the first registered)")
    parser.add_argument("--frame", type=int, help="frame index (default: the scene's middle frame)")
    return asyncio.run(_main(parser.parse_args(argv)))


__all__ = ["frame_ref", "main", "run_check"]
