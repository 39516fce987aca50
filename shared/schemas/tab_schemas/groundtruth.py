"""Ground-truth files written beside a synthetic scan (and readable for real scans that ship them).

Layout of a ground-truth folder (`SceneModel.ground_truth`):
  objects.json        `GroundTruth`
  instances/NNNNN.png uint16 PNG at colour resolution, pixel = object id + 1, 0 = no object
  visible.json        `{frame_index: [object ids with >= min_pixels pixels]}`
  queries.json        list of `ReferringQuery`
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from tab_schemas.common import SceneId, StrictModel, Vec3


class GTObject(StrictModel):
    id: int = Field(ge=0)
    label: str = Field(description="Class name, e.g. 'chair'.")
    attributes: dict[str, str] = Field(default_factory=dict, description="e.g. {'color': 'red', 'size': 'large'}.")
    center: Vec3 = Field(description="Axis-aligned box centre, aligned frame, metres.")
    size: Vec3
    parent_id: int | None = Field(default=None, description="Object this one rests on (pillow on a bed).")
    structural: bool = Field(default=False, description="Floor, wall, ceiling, door, window.")


class GroundTruth(StrictModel):
    scene_id: SceneId
    objects: list[GTObject]


class ReferringQuery(StrictModel):
    """A referring expression in ScanRefer's entry shape plus our tags and the parse the simulator knows."""

    scene_id: SceneId
    object_id: int
    object_name: str
    ann_id: str
    description: str
    unique: bool = Field(description="No other object of the target's class in the scene.")
    easy_or_hard: Literal["easy", "hard"] = Field(description="Hard: more than two same-class distractors.")
    dep_or_indep: Literal["dep", "indep"] = Field(description="View-dependent (left/right from a viewpoint).")
    relation: str | None = Field(default=None, description="on, next to, between, closest to, left of, right of")
    anchor_ids: list[int] = Field(default_factory=list)
    target_class: str
    attributes: list[str] = Field(default_factory=list)
    conditions: list[str] = Field(default_factory=list)
    scene_feature: str = ""


__all__ = ["GTObject", "GroundTruth", "ReferringQuery"]
