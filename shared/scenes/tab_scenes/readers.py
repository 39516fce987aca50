"""`read_scene`: any supported scan folder under the data root -> one validated, normalised `SceneModel`.

Convention (docs/conventions.md): poses are camera-to-world of the depth camera in the raw world frame,
`axis_alignment` maps raw world to the aligned frame; nothing is resized, so colour and depth keep their
own sizes and intrinsics.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from tab_scenes.captures import read_nerfstudio, read_r3d_scan, read_sens_scan
from tab_scenes.errors import SceneReadError
from tab_scenes.layouts import (
    CONTAINER_SUFFIXES,
    RawScan,
    detect_layout,
    read_manifest,
    read_sensreader,
    read_tab,
)
from tab_scenes.paths import check_links, ref_of, resolve_inside
from tab_scenes.proposals import load_proposals
from tab_scenes.validation import check_frames, scene_bounds
from tab_schemas.common import SCENE_ID_MAX_LENGTH, SCENE_ID_PATTERN
from tab_schemas.scene import Bounds3D, FrameRecord, SceneLayout, SceneModel

_SCENE_ID = re.compile(SCENE_ID_PATTERN)
GT_DIR = "gt"


def subsample_indices(n: int, max_frames: int | None) -> list[int]:
    """Indices of at most `max_frames` of `n` frames, evenly spread, first and last included."""
    if max_frames is None or max_frames >= n:
        return list(range(n))
    if max_frames < 1:
        raise SceneReadError("max_frames_invalid", "max_frames must be at least 1", {"max_frames": max_frames})
    return sorted({round(x) for x in np.linspace(0, n - 1, max_frames)})


def _scene_id(scene_id: str | None, folder: Path) -> str:
    value = scene_id or folder.name
    if not _SCENE_ID.match(value) or len(value) > SCENE_ID_MAX_LENGTH:
        raise SceneReadError("scene_id_invalid", f"scene id {value!r} must be letters, digits, '_', '.', '-'",
                             {"scene_id": value})
    return value


def _ground_truth(data_root: Path, folder: Path, ground_truth: str | None) -> str | None:
    """The ground-truth folder reference: as given (checked), else `gt/` inside the scan if it has objects.json."""
    if ground_truth is not None:
        path = resolve_inside(data_root, ground_truth)
        if not (path / "objects.json").is_file():
            raise SceneReadError("ground_truth_invalid", f"no objects.json in ground-truth folder {ground_truth}",
                                 {"ref": ground_truth})
        return ref_of(data_root, path)
    if (folder / GT_DIR / "objects.json").is_file():
        return ref_of(data_root, folder / GT_DIR)
    return None


def _proposals(data_root: Path, proposals: str | None) -> str | None:
    """The proposals file reference, checked to parse now so that no job meets a broken one."""
    if proposals is None:
        return None
    path = resolve_inside(data_root, proposals)
    load_proposals(path)
    return ref_of(data_root, path)


def _read_layout(data_root: Path, path: Path, layout: SceneLayout, metadata: str | None, scene_id: str,
                 max_frames: int | None) -> RawScan:
    if path.is_file() and layout not in CONTAINER_SUFFIXES.values():
        raise SceneReadError("unknown_layout", f"layout {layout} reads a folder, not a file", {"layout": layout})
    if layout == "tab":
        return read_tab(data_root, path, metadata)
    if layout == "sensreader":
        return read_sensreader(data_root, path, metadata)
    if layout == "sens":
        return read_sens_scan(data_root, path, scene_id, max_frames)
    if layout == "r3d":
        return read_r3d_scan(data_root, path, scene_id, max_frames)
    if layout == "nerfstudio":
        return read_nerfstudio(data_root, path)
    return read_manifest(data_root, path)


def read_scene(
    data_root: Path,
    folder: str,
    *,
    layout: SceneLayout | Literal["auto"] = "auto",
    scene_id: str | None = None,
    metadata: str | None = None,
    max_frames: int | None = None,
    ground_truth: str | None = None,
    proposals: str | None = None,
) -> SceneModel:
    """Read, validate and normalise the scan at reference `folder`; raises `SceneReadError` with a code.

    `folder` may also name a `.sens` or `.r3d` capture file. `metadata`, `ground_truth` and `proposals` are references
    too (relative to `data_root`). Frames are subsampled evenly to `max_frames` before validation (containers decode
    only those, into `unpacked/<scene_id>/`); invalid frames stay in the list with their reason.
    """
    path = resolve_inside(data_root, folder)
    is_capture = path.is_file() and path.suffix.lower() in CONTAINER_SUFFIXES
    if not (path.is_dir() or is_capture):
        raise SceneReadError("scene_folder_not_found", f"scene folder not found: {folder}", {"ref": folder})
    check_links(data_root, path)
    if ground_truth is not None:
        check_links(data_root, resolve_inside(data_root, ground_truth))
    sid = _scene_id(scene_id, path.parent / path.stem if is_capture else path)
    if layout != "auto" and layout not in get_args(SceneLayout):
        raise SceneReadError("unknown_layout", f"unknown layout {layout!r}", {"layout": layout})
    chosen: SceneLayout = detect_layout(path) if layout == "auto" else layout
    scan = _read_layout(data_root, path, chosen, metadata, sid, max_frames)
    raw_frames = [scan.frames[i] for i in subsample_indices(len(scan.frames), max_frames)]
    checks = check_frames(scan, raw_frames)
    if all(c.reason is not None for c in checks):
        reasons = sorted({c.reason or "" for c in checks})
        raise SceneReadError("no_valid_frames", f"no frame of {folder} is usable: {'; '.join(reasons[:5])}",
                             {"reasons": reasons[:20]})
    frames = [
        FrameRecord(
            index=i,
            name=raw.name,
            color=ref_of(data_root, raw.color),
            depth=ref_of(data_root, raw.depth),
            pose_c2w=None if chk.pose_c2w is None else chk.pose_c2w.tolist(),
            valid=chk.reason is None,
            invalid_reason=chk.reason,
            color_intrinsics=raw.color_intrinsics,
            depth_intrinsics=raw.depth_intrinsics,
        )
        for i, (raw, chk) in enumerate(zip(raw_frames, checks, strict=True))
    ]
    bounds = scene_bounds(checks, scan.axis_alignment)
    return SceneModel(
        scene_id=sid,
        layout=chosen,
        source=ref_of(data_root, path),
        depth_scale=scan.depth_scale,
        color_intrinsics=scan.color_intrinsics,
        depth_intrinsics=scan.depth_intrinsics,
        color_to_depth=None if scan.color_to_depth is None else scan.color_to_depth.tolist(),
        axis_alignment=scan.axis_alignment.tolist(),
        bounds=None if bounds is None else Bounds3D(min=bounds[0].tolist(), max=bounds[1].tolist()),
        frames=frames,
        ground_truth=_ground_truth(data_root, path.parent if path.is_file() else path, ground_truth),
        proposals=_proposals(data_root, proposals),
    )


__all__ = ["GT_DIR", "read_scene", "subsample_indices"]
