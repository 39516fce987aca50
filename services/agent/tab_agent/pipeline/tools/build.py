"""Build (the skill's steps 9, 10, 12 and 13): the target's masks in every collected frame, their fusion into a cleaned
3D point cloud (preliminary, and final after MGE), and the cloud's 3D bounding box, the task's answer.
"""

from __future__ import annotations

from pydantic import Field

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.endpoints import GEOMETRY_BBOX, GEOMETRY_RECONSTRUCT
from tab_agent.pipeline.registry import NoArgs, ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import Track
from tab_agent.pipeline.tools.filter import segments
from tab_agent.pipeline.tools.reference_view import mark_target, track_of
from tab_schemas.common import StrictModel
from tab_schemas.geometry import BBoxRequest, BBoxResponse, MaskedFrame, ReconstructRequest, ReconstructResponse


class MaskSetOut(StrictModel):
    masks: str = Field(description="Handle of the mask set; pass it to reconstruct_point_cloud.")
    count: int
    frames: list[int]


async def segment_all_target_object(run: Run, _: NoArgs) -> MaskSetOut:
    """Masks of the target in every collected frame; the instances are already chosen, so no model call here.

    The authors' schedule does what the reference code does (docs/reference-code.md#tools, tool 10): per candidate
    frame, SAM3 again, a marks image and a VLM id call, the frame skipped on -1 (`Schedule.reidentify_collected`).
    """
    state = run.state
    tracks = state.collected
    if not tracks:
        raise ToolUsageError("missing_prerequisite", "call argmax_image_and_seg_id first")
    if state.schedule.reidentify_collected:
        tracks = [t for t in [await _reidentify(run, t.frame) for t in tracks] if t is not None]
    masks = [MaskedFrame(frame=t.frame, mask=t.mask) for t in tracks if t.mask]
    if not masks:
        raise PipelineFailure("no_target_masks", "no collected frame has a target mask")
    state.mask_sets["candidates"] = masks
    return MaskSetOut(masks="candidates", count=len(masks), frames=[m.frame for m in masks])


async def _reidentify(run: Run, frame: int) -> Track | None:
    """The reference's per-frame re-identification: text segmentation again, then the VLM's mark id."""
    found = (await segments(run, [frame], run.state.threshold))[frame]
    if not found.instances:
        return None
    mark_id = (await mark_target(run, frame, found))[1]
    return None if mark_id is None else track_of(frame, next(i for i in found.instances if i.id == mark_id))


class ReconstructArgs(StrictModel):
    masks: str = Field(default="candidates", description="'candidates' (preliminary build) or 'final' (after MGE).")


class CloudOut(StrictModel):
    cloud: str = Field(description="Handle of the point cloud; 'prelim' or 'final'.")
    status: str
    points: int
    frames: int
    centroid: list[float] | None = None
    extent: list[float] | None = None
    ply: str | None = None


async def reconstruct_point_cloud(run: Run, args: ReconstructArgs) -> CloudOut:
    state = run.state
    if args.masks not in state.mask_sets:
        raise ToolUsageError("unknown_handle", f"no mask set {args.masks!r}; known: {', '.join(state.mask_sets)}")
    name = "prelim" if args.masks == "candidates" else "final"
    out_ref = f"{run.job_dir_ref}/{'prelim' if name == 'prelim' else 'target'}.ply"
    masks = state.mask_sets[args.masks]
    resp = await reconstruct(run, masks, out_ref)
    if resp.status != "ok" and name == "prelim" and state.secondary:
        run.fallback("preliminary_cloud_empty:reconstruct_from_ste")
        keep = {t.frame for t in [state.reference, *state.ste] if t is not None}
        masks = [m for m in masks if m.frame in keep]
        state.mask_sets["candidates"] = masks
        resp = await reconstruct(run, masks, out_ref)
    prelim = state.clouds.get("prelim")
    if name == "final" and prelim is not None and prelim.status == "ok" and resp.status != "ok":
        run.fallback("final_cloud_empty:using_preliminary")
        resp = prelim
    if resp.status != "ok" or resp.cloud is None:
        raise PipelineFailure("empty_reconstruction", f"the {name} reconstruction is empty: {resp.reason}")
    state.clouds[name] = resp
    return CloudOut(cloud=name, status=resp.status, points=resp.stats.after_dbscan, frames=len(masks),
                    centroid=resp.stats.centroid, extent=resp.stats.extent, ply=resp.cloud)


async def reconstruct(run: Run, masks: list[MaskedFrame], out: str) -> ReconstructResponse:
    body = ReconstructRequest(scene_id=run.state.scene.scene_id, frames=masks, out=out)
    return await run.meter.call("geometry", GEOMETRY_RECONSTRUCT, body, ReconstructResponse)


class BBoxArgs(StrictModel):
    cloud: str = Field(default="final", description="Cloud handle: 'final' (after MGE) or 'prelim'.")


class BBoxOut(StrictModel):
    box: list[float] = Field(description="[cx, cy, cz, dx, dy, dz], aligned frame, metres.")
    num_points: int
    yaw: float | None = None


async def calculate_bbox(run: Run, args: BBoxArgs) -> BBoxOut:
    state = run.state
    cloud = state.clouds.get(args.cloud)
    if cloud is None or cloud.cloud is None:
        raise ToolUsageError("unknown_handle", f"no cloud {args.cloud!r}; known: {', '.join(state.clouds) or 'none'}")
    resp = await run.meter.call("geometry", GEOMETRY_BBOX, BBoxRequest(cloud=cloud.cloud), BBoxResponse)
    if resp.status != "ok" or resp.aabb is None:
        raise PipelineFailure("empty_reconstruction", f"no box from the cloud: {resp.reason}")
    state.bbox = resp
    state.clouds["boxed"] = cloud
    return BBoxOut(box=[round(v, 4) for v in resp.aabb.as_list()], num_points=resp.num_points,
                   yaw=resp.obb.yaw if resp.obb else None)


__all__ = [
    "BBoxArgs",
    "BBoxOut",
    "CloudOut",
    "MaskSetOut",
    "ReconstructArgs",
    "calculate_bbox",
    "reconstruct",
    "reconstruct_point_cloud",
    "segment_all_target_object",
]
