"""How a job spends its model calls: our schedule, or the authors' (the reference code's call pattern).

The tools have one code path; what differs between the two schedules is data here, read where the tools
decide how many frames go into one request, what is cached, how far a search goes and which shortcut may skip a
model call. `AUTHORS` imitates the reference code (docs/reference-code.md#tools and #cost-per-query) so that
`make bench` compares schedules on the same tools, planner and models; it is named after the paper's authors so
that it is never confused with the pipeline's "reference view". Each field says which reference behaviour it
imitates, and tests/agent/pipeline/test_schedule.py compares the two schedules' call logs on every one of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from tab_schemas.agent import GroundOptions
from tab_schemas.vlm import PromptLayout

ScheduleName = Literal["ours", "authors"]

#: Frames verified concurrently per STE step in our schedule at most (speculation; 1 is the sequential rule; the
#: window grows from ste.START_WINDOW), so a 16-frame direction takes 4 rounds for at most 7 wasted verifications.
STE_WINDOW = 8
#: Ranked views our `argmax_image_and_seg_id` tries before the job fails with `no_reference_view`.
MAX_VIEW_TRIES = 5
#: The early fine filter's first coarse request holds every other probed frame (`Schedule.early_fine_filter`).
#: A third was tried (its judgments would end ~1 s after the segmenter instead of ~2.5 s): on the tuning and the
#: report seeds it cost nothing, but on the 300-frame bench scenes two of 20 queries lost their reference view
#: (IoU 0.53 and 0.97 with a half, 0.06 with a third), so the fine filter keeps picking from half the coarse frames.
EARLY_FINE_STRIDE = 2
#: Frames our coarse filter segments at most (`Schedule.coarse_probe_frames`): every other frame of a 300-frame
#: scan; smaller scenes are segmented whole.
COARSE_PROBE_FRAMES = 150


@dataclass(frozen=True)
class Schedule:
    """The call pattern of one schedule; every field is read by exactly one decision of the tools."""

    name: ScheduleName
    #: Frames per vision or VLM request (None: all of a step's frames in one request). The authors send one
    #: frame per request, one request after the other (reference-code.md#tools, tools 3-5; #cost-per-query: batch 1).
    frames_per_request: int | None
    #: Segment each (frame, prompt, threshold) once per job and let the vision service reuse its result cache;
    #: the authors run SAM3 again at every step, up to four times on a frame (reference-code.md#cost-per-query).
    cache: bool
    #: The coarse filter asks only for presence (scores, no masks); the authors' `masks_filter`
    #: (reference-code.md#tools, tool 3) does, and so segments again later; ours keeps the coarse filter's masks
    #: for every later step.
    coarse_presence_only: bool
    #: Frames verified concurrently per STE step (1: the sequential rule, reference-code.md#tools, tool 8).
    ste_window: int
    #: Box overlap identifies the target in the next STE frame when it is unambiguous; the authors ask the
    #: VLM for a mark id in every frame (reference-code.md#tools, tool 8).
    geometric_association: bool
    #: A frame with a single candidate instance is its id without a VLM call (the prompt's own override); the
    #: authors ask every time (reference-code.md#tools, tools 6, 8 and 10).
    single_candidate_shortcut: bool
    #: A ranked view whose only candidate scores under the segmenter's default threshold is tried after the other
    #: ranked views (`tools.reference_view.LONE_CANDIDATE_MIN_SCORE`); the authors take the first view with an id.
    defer_doubtful_lone_candidate: bool
    #: STE walks forward and backward at the same time, each direction's clip holding the reference view and its
    #: own accepted frames; the authors' Algorithm 1 walks backward after forward, the backward clip also holding
    #: the forward frames (reference-code.md#tools, tool 8).
    ste_directions_concurrent: bool
    #: Every frame of a speculative STE window is verified against the clip as it stood when the window opened, the
    #: first frame alone and the others after it, so that they find the shared prefix (system prompt, clip video)
    #: in the server's prefix cache, and are skipped when the first says NO; the sequential rule shows frame t+k
    #: the window's frames before it as well (`tools.temporal_expansion`), which makes every prompt's clip
    #: different.
    ste_shared_window_clip: bool
    #: The next STE window is prepared (segmented, marks chosen, target images rendered) while the current one is
    #: verified, and used when the whole window is accepted; the authors' walk prepares a frame after the
    #: previous one's verification (reference-code.md#tools, tool 8).
    ste_prepare_ahead: bool
    #: Ranked views tried for the reference view (None: the whole ranked list, as the authors do;
    #: reference-code.md#tools, tool 6).
    view_tries: int | None
    #: The fine filter sees at most `GroundOptions.vlm_filter_max_frames` frames; the authors judge every coarse
    #: frame (reference-code.md#tools, tool 4; #cost-per-query: M calls).
    fine_filter_capped: bool
    #: Drop STE frames whose box misses the reference mask's projection (one geometry call, no model call);
    #: the reference code has no such check.
    off_target_check: bool
    #: Before reconstruction, segment every collected frame again and ask the VLM for the target's id (the
    #: authors' tool 10, reference-code.md#tools); ours reuses the masks STE already chose.
    reidentify_collected: bool
    #: MGE keeps at most `GroundOptions.mge_max_frames` visible frames and segments them with point prompts in
    #: one batch; the authors take every visible coarse frame (reference-code.md#geometric-expansion: C <= M) and
    #: choose among its text-prompted instances.
    mge_capped_point_prompts: bool
    #: The fine filter's and the scoring's prompts open with one shared system prompt (both judgments'
    #: instructions) and the frame's image, so that a server with prefix caching computes the instructions once
    #: and each frame's image once for both judgments and for later queries on the scene
    #: (tab_schemas.vlm.PromptLayout); the reference code gives each tool its own system prompt before the image.
    shared_prompt_prefix: bool
    #: The coarse filter segments every `EARLY_FINE_STRIDE`-th probed frame first and the rest after; the fine
    #: filter's VLM judgments of the first part's picks run meanwhile (the VLM and the segmenter are different
    #: servers), topped up from the rest when the first part has fewer frames than the cap. The authors' skill
    #: finishes the coarse filter before the fine filter starts (reference-code.md#tools, tools 3-4).
    early_fine_filter: bool
    #: Frames the coarse filter segments at most, evenly spaced over the job's frames (None: every frame, as the
    #: reference code's `masks_filter` does, reference-code.md#tools, tool 3). Consecutive frames of a dense scan
    #: show nearly the same view, so half of a 300-frame scan finds the same candidate views; the frames in between are
    #: segmented when Semantic Temporal Expansion walks them or MGE picks them (among those next to a frame the
    #: coarse filter kept), from the same cache.
    coarse_probe_frames: int | None
    #: While the segmenter would idle, it computes and keeps image embeddings (tools.frames): the coarse filter's
    #: first frames while the VLM parses the query (the trunk needs no prompt), the unprobed frames next to the
    #: coarse ones while it judges and scores; the authors' skill runs the segmenter only when a prompt asks
    #: (reference-code.md#tools, tools 1 and 3).
    encode_ahead: bool

    @property
    def prompt_layout(self) -> PromptLayout:
        return "shared_prefix" if self.shared_prompt_prefix else "per_tool"

    def coarse_probe(self, frames: list[int]) -> list[int]:
        """The frames the coarse filter segments: all of them, or `coarse_probe_frames` evenly spaced."""
        cap = self.coarse_probe_frames
        if cap is None or len(frames) <= cap:
            return list(frames)
        return [frames[i] for i in np.unique(np.linspace(0, len(frames) - 1, cap).round().astype(int))]

    def chunks(self, frames: list[int]) -> list[list[int]]:
        """`frames` split into the requests this schedule sends, in order."""
        size = self.frames_per_request or max(1, len(frames))
        return [frames[i : i + size] for i in range(0, len(frames), size)]

    def fine_filter_cap(self, options: GroundOptions) -> int | None:
        return options.vlm_filter_max_frames if self.fine_filter_capped else None

    def mge_cap(self, options_cap: int, pool: int) -> int:
        return options_cap if self.mge_capped_point_prompts else pool


OURS = Schedule(
    name="ours", frames_per_request=None, cache=True, coarse_presence_only=False, ste_window=STE_WINDOW,
    geometric_association=True, single_candidate_shortcut=True, defer_doubtful_lone_candidate=True,
    ste_directions_concurrent=True, ste_shared_window_clip=True, ste_prepare_ahead=True, view_tries=MAX_VIEW_TRIES,
    fine_filter_capped=True, off_target_check=True, reidentify_collected=False, mge_capped_point_prompts=True,
    shared_prompt_prefix=True, early_fine_filter=True, coarse_probe_frames=COARSE_PROBE_FRAMES, encode_ahead=True,
)
AUTHORS = Schedule(
    name="authors", frames_per_request=1, cache=False, coarse_presence_only=True, ste_window=1,
    geometric_association=False, single_candidate_shortcut=False, defer_doubtful_lone_candidate=False,
    ste_directions_concurrent=False, ste_shared_window_clip=False, ste_prepare_ahead=False, view_tries=None,
    fine_filter_capped=False, off_target_check=False, reidentify_collected=True, mge_capped_point_prompts=False,
    shared_prompt_prefix=False, early_fine_filter=False, coarse_probe_frames=None, encode_ahead=False,
)
SCHEDULES: dict[str, Schedule] = {s.name: s for s in (OURS, AUTHORS)}


__all__ = ["AUTHORS", "COARSE_PROBE_FRAMES", "EARLY_FINE_STRIDE", "MAX_VIEW_TRIES", "OURS", "SCHEDULES", "STE_WINDOW",
           "Schedule", "ScheduleName"]
