"""Capture apps' formats as `RawScan`s: ScanNet `.sens`, Record3D `.r3d`, Nerfstudio `transforms.json`.

The containers (`.sens`, `.r3d`) are indexed, subsampled to `max_frames` and only the kept frames decoded
(`tab_scenes.unpack`); `transforms.json` (what Polycam, Record3D and KIRI exports turn into through Nerfstudio)
names its image files, which are read where they lie. Every pose leaves here camera-to-world; the OpenGL camera
of ARKit and Nerfstudio is flagged for `tab_scenes.validation` to convert.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from tab_scenes import r3d, sens
from tab_scenes.depth import DepthFormatError, load_depth_m
from tab_scenes.errors import SceneReadError
from tab_scenes.layouts import (
    RawFrame,
    RawScan,
    axis_alignment_of,
    image_size,
    intrinsics_from_matrix,
    parse_metadata,
)
from tab_scenes.paths import resolve_inside
from tab_scenes.unpack import unpacking
from tab_schemas.scene import Intrinsics

NERFSTUDIO_FILE = "transforms.json"
NERFSTUDIO_DEPTH_SCALE = 1000.0  # Nerfstudio's depth_unit_scale_factor 1e-3: PNG depth in millimetres
_FISHEYE = {"OPENCV_FISHEYE", "EQUIRECTANGULAR", "FISHEYE"}


def _subsample(n: int, max_frames: int | None) -> list[int]:
    from tab_scenes.readers import subsample_indices  # one rule for every layout

    return subsample_indices(n, max_frames)


def container_file(path: Path, suffix: str) -> Path | None:
    """`path` itself if it is a `suffix` file, else the only such file in the folder `path`."""
    if path.is_file():
        return path if path.suffix.lower() == suffix else None
    found = [p for p in path.iterdir() if p.is_file() and p.suffix.lower() == suffix]
    return found[0] if len(found) == 1 else None


def _frames(written: list[tuple[str, Path, Path, np.ndarray]], final: Path, staging: Path) -> list[RawFrame]:
    """Frames pointing at the unpacked folder's final place (the staging folder is renamed onto it)."""
    return [RawFrame(name=n, color=final / c.relative_to(staging), depth=final / d.relative_to(staging), pose=p)
            for n, c, d, p in written]


def read_sens_scan(data_root: Path, path: Path, scene_id: str, max_frames: int | None) -> RawScan:
    """A raw ScanNet `.sens` (file, or the scan folder holding it with its `<scene>.txt` metadata)."""
    file = container_file(path, ".sens")
    if file is None:
        raise SceneReadError("unknown_layout", "no single .sens file in the folder")
    header, frames = sens.index_sens(file)
    if not frames:
        raise SceneReadError("no_valid_frames", "the .sens file has no frames")
    indices = _subsample(len(frames), max_frames)
    with unpacking(data_root, scene_id) as staging:
        written = sens.unpack_frames(file, header, frames, indices, staging)
    final = data_root.resolve() / "unpacked" / scene_id
    color_k = intrinsics_from_matrix(header.intrinsic_color, *header.color_size)
    depth_k = intrinsics_from_matrix(header.intrinsic_depth, *header.depth_size)
    c2d = np.linalg.inv(header.extrinsic_depth) @ header.extrinsic_color
    meta = file.with_suffix(".txt")
    align = axis_alignment_of(parse_metadata(meta)) if meta.is_file() else np.eye(4)
    return RawScan("sens", header.depth_shift, color_k, depth_k, align, _frames(written, final, staging),
                   color_to_depth=None if np.allclose(c2d, np.eye(4), atol=1e-9) else c2d)


def read_r3d_scan(data_root: Path, path: Path, scene_id: str, max_frames: int | None) -> RawScan:
    """A Record3D `.r3d` export (file, a folder holding exactly one, or the unzipped export: an upload)."""
    file = path if path.is_dir() and r3d.is_unzipped_r3d(path) else container_file(path, ".r3d")
    if file is None:
        raise SceneReadError("unknown_layout", "no single .r3d file in the folder")
    with r3d.R3DSource(file) as src:
        meta = r3d.read_meta(src)
        if not len(meta.poses):
            raise SceneReadError("no_valid_frames", "the .r3d file has no poses")
        indices = _subsample(len(meta.poses), max_frames)
        with unpacking(data_root, scene_id) as staging:
            written = r3d.unpack_frames(src, meta, indices, staging)
    final = data_root.resolve() / "unpacked" / scene_id
    color_k = intrinsics_from_matrix(_k4(meta.k), meta.width, meta.height)
    depth_k = _scaled(color_k, meta.depth_width, meta.depth_height)
    return RawScan("r3d", 1.0, color_k, depth_k, r3d.Y_UP_TO_Z_UP.copy(), _frames(written, final, staging),
                   opengl_camera=True)


def _k4(k: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = k
    return out


def _scaled(k: Intrinsics, width: int, height: int) -> Intrinsics:
    """The same camera at another resolution (a depth map that covers the colour image's field of view)."""
    sx, sy = width / k.width, height / k.height
    return Intrinsics(fx=k.fx * sx, fy=k.fy * sy, cx=(k.cx + 0.5) * sx - 0.5, cy=(k.cy + 0.5) * sy - 0.5,
                      width=width, height=height)


def _ns_intrinsics(
    entry: dict[str, Any], fallback: Intrinsics | None, size: tuple[int, int] | None
) -> Intrinsics | None:
    keys = ("fl_x", "fl_y", "cx", "cy")
    if not any(k in entry for k in keys):
        return fallback
    try:
        w, h = int(entry.get("w") or (size or (0, 0))[0]), int(entry.get("h") or (size or (0, 0))[1])
        fx = float(entry["fl_x"])
        return Intrinsics(fx=fx, fy=float(entry.get("fl_y", fx)), cx=float(entry.get("cx", w / 2)),
                          cy=float(entry.get("cy", h / 2)), width=w, height=h)
    except (KeyError, TypeError, ValueError, OverflowError, ValidationError) as exc:
        raise SceneReadError("intrinsics_invalid", f"transforms.json: invalid intrinsics: {exc}") from exc


def _rel(value: object, field: str) -> str:
    if not isinstance(value, str) or not value:
        raise SceneReadError("manifest_invalid", f"transforms.json: '{field}' must be a relative path",
                             {"field": field})
    return value.removeprefix("./")


def _depth_size(path: Path) -> tuple[int, int]:
    try:
        depth = load_depth_m(path, NERFSTUDIO_DEPTH_SCALE)
    except DepthFormatError as exc:
        raise SceneReadError("intrinsics_invalid", f"cannot read depth map {path.name}: {exc}") from exc
    return depth.shape[1], depth.shape[0]


def _ns_pose(f: dict[str, Any], i: int) -> np.ndarray:
    try:
        return np.array(f["transform_matrix"], dtype=np.float64).reshape(4, 4)
    except (KeyError, ValueError, TypeError) as exc:
        raise SceneReadError("manifest_invalid", f"transforms.json: frame {i} has no 4x4 transform_matrix") from exc


def read_nerfstudio(data_root: Path, folder: Path) -> RawScan:
    """`transforms.json`: shared or per-frame pinhole intrinsics, OpenGL camera-to-world `transform_matrix`,
    `depth_file_path` per frame (16-bit PNG in millimetres, or EXR/NPY metres). Distortion terms are ignored."""
    try:
        doc = json.loads((folder / NERFSTUDIO_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SceneReadError("manifest_invalid", f"transforms.json is not readable JSON: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list) or not doc["frames"]:
        raise SceneReadError("manifest_invalid", "transforms.json needs a non-empty 'frames' list")
    if str(doc.get("camera_model", "OPENCV")).upper() in _FISHEYE:
        raise SceneReadError("intrinsics_invalid", f"camera model {doc['camera_model']} is not a pinhole camera")
    if not all(isinstance(f, dict) for f in doc["frames"]):
        raise SceneReadError("manifest_invalid", "transforms.json: every frame must be an object")
    folder_ref = folder.relative_to(data_root.resolve()).as_posix()

    def ref(value: object, field: str) -> Path:
        return resolve_inside(data_root, f"{folder_ref}/{_rel(value, field)}")

    entries = doc["frames"]
    colors = [ref(f.get("file_path"), "file_path") for f in entries]
    depths = [None if f.get("depth_file_path") is None else ref(f["depth_file_path"], "depth_file_path")
              for f in entries]
    first_depth = next((d for d in depths if d is not None), None)
    if first_depth is None:
        raise SceneReadError("no_valid_frames", "transforms.json has no depth_file_path: grounding needs depth maps")
    try:
        color_size = (int(doc["w"]), int(doc["h"])) if "w" in doc and "h" in doc else image_size(colors[0])
    except (TypeError, ValueError, OverflowError) as exc:
        raise SceneReadError("intrinsics_invalid", f"transforms.json: w and h must be integers: {exc}") from exc
    depth_size = _depth_size(first_depth)
    shared = _ns_intrinsics(doc, None, color_size)
    frames = []
    for i, (f, color, depth) in enumerate(zip(entries, colors, depths, strict=True)):
        k = _ns_intrinsics(f, shared, color_size)
        if k is None:
            raise SceneReadError("intrinsics_invalid", "transforms.json gives no intrinsics (fl_x, fl_y, cx, cy)")
        frames.append(RawFrame(name=color.stem, color=color, pose=_ns_pose(f, i), color_intrinsics=k,
                               depth=depth or folder / f".no-depth-{i}.png", depth_intrinsics=_scaled(k, *depth_size)))
    scene_k = frames[0].color_intrinsics
    assert scene_k is not None
    depth_k = _scaled(scene_k, *depth_size)
    for f in frames:  # None = the scene's, as for scene.json
        f.color_intrinsics = None if f.color_intrinsics == scene_k else f.color_intrinsics
        f.depth_intrinsics = None if f.depth_intrinsics == depth_k else f.depth_intrinsics
    return RawScan("nerfstudio", NERFSTUDIO_DEPTH_SCALE, scene_k, depth_k, np.eye(4), frames, opengl_camera=True)


__all__ = ["NERFSTUDIO_FILE", "container_file", "read_nerfstudio", "read_r3d_scan", "read_sens_scan"]
