"""ScanNet's raw `.sens` stream (SensReader's `sensorData.h`): header, then per frame a camera-to-world pose,
two timestamps and the compressed colour (JPEG/PNG/raw) and depth (zlib or raw uint16) payloads.

Only the frame headers are read to index the file; payloads of the frames kept after subsampling are decoded
into `unpacked/<scene_id>/` (colour bytes written as they are, depth as 16-bit PNG in the stream's
`depth_shift` units per metre).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np

from tab_scenes.errors import SceneReadError

SENS_VERSION = 4
COLOR_SUFFIX = {1: ".png", 2: ".jpg"}  # 0 = raw RGB (re-encoded as PNG)
_MAX_NAME = 1 << 16
_MAX_SIDE = 1 << 14


@dataclass
class SensHeader:
    sensor_name: str
    intrinsic_color: np.ndarray
    extrinsic_color: np.ndarray
    intrinsic_depth: np.ndarray
    extrinsic_depth: np.ndarray
    color_compression: int
    depth_compression: int
    color_size: tuple[int, int]  # (width, height)
    depth_size: tuple[int, int]
    depth_shift: float
    num_frames: int


@dataclass
class SensFrame:
    pose: np.ndarray
    color_offset: int
    color_bytes: int
    depth_offset: int
    depth_bytes: int


def _read(fh: BinaryIO, fmt: str) -> tuple[Any, ...]:
    size = struct.calcsize(fmt)
    data = fh.read(size)
    if len(data) != size:
        raise SceneReadError("sens_invalid", "the .sens file ends inside its header or a frame header")
    return struct.unpack(fmt, data)


def _matrix(fh: BinaryIO) -> np.ndarray:
    return np.array(_read(fh, "<16f"), dtype=np.float64).reshape(4, 4)


def read_header(fh: BinaryIO, file_size: int) -> tuple[SensHeader, list[SensFrame]]:
    """Parse the header and index every frame (payloads are skipped, not read)."""
    (version,) = _read(fh, "<I")
    if version != SENS_VERSION:
        raise SceneReadError("sens_invalid", f"unsupported .sens version {version} (expected {SENS_VERSION})")
    (name_len,) = _read(fh, "<Q")
    if name_len > _MAX_NAME:
        raise SceneReadError("sens_invalid", "the .sens sensor name is implausibly long")
    name = fh.read(name_len).decode("utf-8", errors="replace")
    mats = [_matrix(fh) for _ in range(4)]
    color_c, depth_c, cw, ch, dw, dh = _read(fh, "<iiIIII")
    (shift,) = _read(fh, "<f")
    (num,) = _read(fh, "<Q")
    if not (0 < cw <= _MAX_SIDE and 0 < ch <= _MAX_SIDE and 0 < dw <= _MAX_SIDE and 0 < dh <= _MAX_SIDE):
        raise SceneReadError("sens_invalid", f"implausible image sizes {cw}x{ch} / {dw}x{dh}")
    if not np.isfinite(shift) or shift <= 0:
        raise SceneReadError("sens_invalid", f"depth_shift must be positive, got {shift}")
    if color_c not in (0, 1, 2):
        raise SceneReadError("sens_unsupported", f"colour compression {color_c} is not raw, PNG or JPEG")
    if depth_c not in (0, 1):
        raise SceneReadError("sens_unsupported", f"depth compression {depth_c} is not raw or zlib uint16")
    header = SensHeader(name, mats[0], mats[1], mats[2], mats[3], color_c, depth_c, (cw, ch), (dw, dh), float(shift),
                        int(num))
    frames: list[SensFrame] = []
    for _ in range(num):
        pose = _matrix(fh)
        _ts_color, _ts_depth, n_color, n_depth = _read(fh, "<QQQQ")
        start = fh.tell()
        if start + n_color + n_depth > file_size:
            raise SceneReadError("sens_invalid", f"frame {len(frames)} runs past the end of the file")
        frames.append(SensFrame(pose, start, n_color, start + n_color, n_depth))
        fh.seek(start + n_color + n_depth)
    return header, frames


def _depth_array(header: SensHeader, payload: bytes, index: int) -> np.ndarray:
    dw, dh = header.depth_size
    expected = dw * dh * 2
    if header.depth_compression == 1:
        inflater = zlib.decompressobj()
        try:
            payload = inflater.decompress(payload, expected + 1)
        except zlib.error as exc:
            raise SceneReadError("sens_invalid", f"frame {index}: depth stream is not valid zlib") from exc
    if len(payload) != expected:
        raise SceneReadError("sens_invalid", f"frame {index}: depth holds {len(payload)} bytes, expected {expected}")
    return np.frombuffer(payload, dtype="<u2").reshape(dh, dw)


def _write_color(header: SensHeader, payload: bytes, dest: Path, index: int) -> Path:
    if header.color_compression in COLOR_SUFFIX:
        path = dest.with_suffix(COLOR_SUFFIX[header.color_compression])
        path.write_bytes(payload)
        return path
    cw, ch = header.color_size
    if len(payload) != cw * ch * 3:
        raise SceneReadError("sens_invalid", f"frame {index}: raw colour holds {len(payload)} bytes")
    rgb = np.frombuffer(payload, dtype=np.uint8).reshape(ch, cw, 3)
    path = dest.with_suffix(".png")
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path


def unpack_frames(path: Path, header: SensHeader, frames: list[SensFrame], indices: list[int],
                  out: Path) -> list[tuple[str, Path, Path, np.ndarray]]:
    """Decode the frames at `indices` into `out/color`, `out/depth`; (name, colour, depth, pose) each."""
    (out / "color").mkdir()
    (out / "depth").mkdir()
    written = []
    with path.open("rb") as fh:
        for i in indices:
            f = frames[i]
            name = f"{i:05d}"
            fh.seek(f.color_offset)
            color = _write_color(header, fh.read(f.color_bytes), out / "color" / name, i)
            fh.seek(f.depth_offset)
            depth_path = out / "depth" / f"{name}.png"
            cv2.imwrite(str(depth_path), _depth_array(header, fh.read(f.depth_bytes), i))
            written.append((name, color, depth_path, f.pose))
    return written


def index_sens(path: Path) -> tuple[SensHeader, list[SensFrame]]:
    try:
        with path.open("rb") as fh:
            return read_header(fh, path.stat().st_size)
    except OSError as exc:
        raise SceneReadError("sens_invalid", f"cannot read {path.name}: {exc}") from exc


__all__ = ["SENS_VERSION", "SensFrame", "SensHeader", "index_sens", "read_header", "unpack_frames"]
