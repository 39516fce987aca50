"""Record3D's `.r3d` export (or the folder it unzips to): a zip of `metadata` (JSON: RGB size `w`/`h`,
column-major `K`, depth size `dw`/`dh`, `poses` as `[qx, qy, qz, qw, tx, ty, tz]` camera-to-world in ARKit's
world), `rgbd/<i>.jpg`, and LZFSE-compressed float32 metres `rgbd/<i>.depth` with an optional uint8 confidence
`rgbd/<i>.conf` (0 low, 1 medium, 2 high).

Poses use ARKit's OpenGL camera (y up, looking down -z) and a y-up world; the reader converts the camera and
maps the world to z up. Depth pixels of low confidence are dropped (set to 0), the rest written as float32
`.npy` metres into `unpacked/<scene_id>/`.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lzfse
import numpy as np
from scipy.spatial.transform import Rotation

from tab_scenes.errors import SceneReadError

#: ARKit's y-up world to a z-up one (x stays, y up becomes z up, z towards the viewer becomes -y).
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
_MAX_METADATA = 64 << 20
_MAX_SIDE = 1 << 13


@dataclass
class R3DMeta:
    width: int
    height: int
    depth_width: int
    depth_height: int
    k: np.ndarray  # 3x3 of the RGB stream
    poses: np.ndarray  # (N, 4, 4) camera-to-world, OpenGL camera, y-up world


def _int(meta: dict[str, Any], key: str) -> int:
    value = meta.get(key)
    if not isinstance(value, int) or not 0 < value <= _MAX_SIDE:
        raise SceneReadError("r3d_invalid", f"r3d metadata: '{key}' must be a positive image size", {"key": key})
    return value


class R3DSource:
    """The members of a capture: the `.r3d` zip itself, or the folder it was unzipped into (an upload)."""

    def __init__(self, path: Path) -> None:
        self.folder = path.resolve() if path.is_dir() else None
        self._zip: zipfile.ZipFile | None = None
        if self.folder is None:
            try:
                self._zip = zipfile.ZipFile(path)
            except (OSError, zipfile.BadZipFile) as exc:
                raise SceneReadError("r3d_invalid", f"{path.name} is not a Record3D (zip) file: {exc}") from exc

    def _file(self, name: str) -> Path | None:
        assert self.folder is not None
        path = (self.folder / name).resolve()
        return path if self.folder in path.parents and path.is_file() else None  # no link out of the capture

    def size(self, name: str) -> int | None:
        """Uncompressed size of member `name`; None when absent."""
        if self._zip is not None:
            try:
                return self._zip.getinfo(name).file_size
            except KeyError:
                return None
        path = self._file(name)
        return None if path is None else path.stat().st_size

    def read(self, name: str) -> bytes:
        """Member `name`'s bytes; KeyError when absent, `r3d_invalid` when corrupt."""
        try:
            if self._zip is not None:
                return self._zip.read(name)
            path = self._file(name)
            if path is None:
                raise KeyError(name)
            return path.read_bytes()
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
            raise SceneReadError("r3d_invalid", f"{name}: corrupt capture member: {exc}") from exc

    def __enter__(self) -> R3DSource:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._zip is not None:
            self._zip.close()


def is_unzipped_r3d(folder: Path) -> bool:
    return (folder / "metadata").is_file() and (folder / "rgbd").is_dir()


def read_meta(src: R3DSource) -> R3DMeta:
    size = src.size("metadata")
    if size is None:
        raise SceneReadError("r3d_invalid", "the .r3d capture has no 'metadata' member")
    if size > _MAX_METADATA:
        raise SceneReadError("r3d_invalid", "the .r3d metadata is implausibly large")
    try:
        meta = json.loads(src.read("metadata"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise SceneReadError("r3d_invalid", f"the .r3d metadata is not JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise SceneReadError("r3d_invalid", "the .r3d metadata must be a JSON object")
    w, h, dw, dh = (_int(meta, k) for k in ("w", "h", "dw", "dh"))
    try:
        k = np.array(meta["K"], dtype=np.float64).reshape(3, 3).T  # stored column-major
        poses = np.array(meta["poses"], dtype=np.float64).reshape(-1, 7)
    except (KeyError, ValueError, TypeError, OverflowError) as exc:
        raise SceneReadError("r3d_invalid", "r3d metadata needs 'K' (9 numbers) and 'poses' (7 per frame)") from exc
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(poses)) and np.all(np.linalg.norm(poses[:, :4], axis=1) > 0)):
        raise SceneReadError("r3d_invalid", "r3d metadata has non-finite intrinsics or poses")
    c2w = np.tile(np.eye(4), (len(poses), 1, 1))
    c2w[:, :3, :3] = Rotation.from_quat(poses[:, :4]).as_matrix()
    c2w[:, :3, 3] = poses[:, 4:]
    return R3DMeta(w, h, dw, dh, k, c2w)


def _depth(src: R3DSource, i: int, meta: R3DMeta) -> np.ndarray:
    n = meta.depth_width * meta.depth_height
    try:
        raw = lzfse.decompress(src.read(f"rgbd/{i}.depth"))
    except (KeyError, lzfse.error) as exc:
        raise SceneReadError("r3d_invalid", f"frame {i}: depth missing or not LZFSE") from exc
    if len(raw) != n * 4:
        raise SceneReadError("r3d_invalid", f"frame {i}: depth holds {len(raw)} bytes, expected {n * 4}")
    depth = np.frombuffer(raw, dtype="<f4").reshape(meta.depth_height, meta.depth_width).copy()
    if src.size(f"rgbd/{i}.conf") is not None:
        try:
            conf = np.frombuffer(lzfse.decompress(src.read(f"rgbd/{i}.conf")), dtype=np.uint8)
        except lzfse.error as exc:
            raise SceneReadError("r3d_invalid", f"frame {i}: confidence map is not LZFSE") from exc
        if conf.size == n:
            depth[conf.reshape(depth.shape) == 0] = 0.0
    return depth


def unpack_frames(src: R3DSource, meta: R3DMeta, indices: list[int],
                  out: Path) -> list[tuple[str, Path, Path, np.ndarray]]:
    """Write the frames at `indices` to `out/color/<i>.jpg` and `out/depth/<i>.npy`; (name, colour, depth, pose)."""
    (out / "color").mkdir()
    (out / "depth").mkdir()
    written = []
    for i in indices:
        name = f"{i:05d}"
        try:
            color_bytes = src.read(f"rgbd/{i}.jpg")
        except KeyError as exc:
            raise SceneReadError("r3d_invalid", f"frame {i}: rgbd/{i}.jpg missing") from exc
        color = out / "color" / f"{name}.jpg"
        color.write_bytes(color_bytes)
        depth = out / "depth" / f"{name}.npy"
        np.save(depth, _depth(src, i, meta))
        written.append((name, color, depth, meta.poses[i]))
    return written


__all__ = ["Y_UP_TO_Z_UP", "R3DMeta", "R3DSource", "is_unzipped_r3d", "read_meta", "unpack_frames"]
