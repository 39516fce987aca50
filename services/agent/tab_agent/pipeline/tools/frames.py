"""The job's frames, the coarse filter's first request over them, and the segmenter's work while it would idle.

SAM3's ViT trunk (~90% of a frame's cost) needs no prompt, so the vision service can compute and keep a frame's
trunk output before anyone knows what to ask of the frame (`POST /v1/encode`, tab_vision.embeddings); the text or
point prompts that follow then cost only the heads, with the same answers. Our schedule
(`Schedule.encode_ahead`) does this twice, when the segmenter would otherwise idle while the VLM works:
* during the query parse (about a second, most of it decoding), the coarse filter's first frames;
* during the fine filter's judgments and the scoring (the VLM's longest stretch), the frames the coarse filter
  did not probe next to the ones it kept, nearest to the fine filter's picks first: what Semantic Temporal
  Expansion walks from the reference view and where MGE looks.
Each runs one batch per request and stops as soon as the job sends the segmenter a prompt, so that prompt waits
for one batch at most.
"""

from __future__ import annotations

import numpy as np

from tab_agent.errors import ToolCallError
from tab_agent.pipeline.endpoints import VISION_DETECT, VISION_ENCODE, VISION_SEGMENT, VISION_SEGMENT_POINTS
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.schedule import EARLY_FINE_STRIDE, Schedule
from tab_agent.pipeline.state import PipelineState
from tab_schemas.vision import EncodeRequest, EncodeResponse

#: Frames per encode-ahead request: one batch of the vision service (TAB_VISION_BATCH_SIZE's default), so that a
#: prompt the job sends meanwhile waits for one batch at most.
ENCODE_AHEAD_FRAMES = 8
#: The requests that prompt the segmenter: once the job sends one, an encode-ahead stops (it would delay it).
_SEGMENTER_PROMPTS = (VISION_SEGMENT, VISION_SEGMENT_POINTS, VISION_DETECT)


def job_frames(state: PipelineState) -> list[int]:
    """The posed valid frames the job works on, in scan order; at most `max_frames`, evenly spaced."""
    frames = [f.index for f in state.scene.valid_frames if f.pose_c2w is not None]
    cap = state.options.max_frames
    if cap is not None and len(frames) > cap:
        picks = np.unique(np.linspace(0, len(frames) - 1, cap).round().astype(int))
        frames = [frames[i] for i in picks]
    return frames


def first_coarse_request(schedule: Schedule, probe: list[int]) -> list[int]:
    """The frames of the coarse filter's first segmentation request: every `EARLY_FINE_STRIDE`-th probed frame
    with the early fine filter, else all of them."""
    if schedule.early_fine_filter and len(probe) >= 2:
        return probe[::EARLY_FINE_STRIDE]
    return probe


def nearest_first(frames: list[int], around: list[int], order: list[int]) -> list[int]:
    """`frames` by their distance in `order` to the nearest of `around` (ties: earlier first)."""
    pos = {f: i for i, f in enumerate(order)}
    anchors = [pos[f] for f in around if f in pos]
    if not anchors:
        return list(frames)
    return sorted(frames, key=lambda f: (min(abs(pos[f] - a) for a in anchors), pos[f]))


def start_encode_ahead(run: Run, frames: list[int]) -> None:
    """With `Schedule.encode_ahead`, encode `frames` in the background (replacing an earlier encode-ahead) until
    they are done or the job sends the segmenter a prompt."""
    state = run.state
    if not state.schedule.encode_ahead or not frames:
        return
    if state.encoding is not None:
        state.encoding.cancel()
    state.encoding = run.meter.background(_encode(run, frames))


def _prompts_sent(run: Run) -> int:
    return sum(run.meter.sent[path] for path in _SEGMENTER_PROMPTS)


async def _encode(run: Run, frames: list[int]) -> None:
    """One batch per request; the first always goes. A vision service that keeps no embeddings says so and the
    loop stops; one that fails is left to the next prompt to report (a prefetch never fails a job)."""
    state, asked = run.state, _prompts_sent(run)
    for start in range(0, len(frames), ENCODE_AHEAD_FRAMES):
        if start and _prompts_sent(run) > asked:
            return
        body = EncodeRequest(scene_id=state.scene.scene_id, frames=frames[start : start + ENCODE_AHEAD_FRAMES])
        try:
            out = await run.meter.call("vision", VISION_ENCODE, body, EncodeResponse)
        except ToolCallError as exc:
            run.fallback(f"encode_ahead_failed:{exc.code}")
            return
        if not out.reusable:
            return


__all__ = ["ENCODE_AHEAD_FRAMES", "first_coarse_request", "job_frames", "nearest_first", "start_encode_ahead"]
