"""Depth maps in every file format a capture app writes, decoded to float32 metres (0 = no reading).

uint16 PNG in `1/depth_scale` metres (ScanNet, Nerfstudio: millimetres), float32 OpenEXR and NumPy `.npy` in
metres (a uint16 `.npy` is read like a PNG). Non-finite and negative values become 0, the one "no reading" value
every consumer understands.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import OpenEXR

DEPTH_SUFFIXES = (".png", ".exr", ".npy")
_EXR_CHANNELS = ("Z", "Y", "R", "depth", "V")


class DepthFormatError(ValueError):
    """A depth file that is missing, undecodable or not a single-channel depth map."""


def _read_exr(path: Path) -> np.ndarray:
    try:
        with OpenEXR.File(str(path)) as exr:
            channels = exr.channels()
            name = next((c for c in _EXR_CHANNELS if c in channels), None)
            if name is None and len(channels) == 1:
                name = next(iter(channels))
            if name is None:
                raise DepthFormatError(f"depth EXR {path.name} has no depth channel (Z, Y, R or a single one)")
            pixels = np.array(channels[name].pixels)
    except (OSError, RuntimeError, TypeError, ValueError) as exc:
        if isinstance(exc, DepthFormatError):
            raise
        raise DepthFormatError(f"depth image {path.name} unreadable") from exc
    return pixels[..., 0] if pixels.ndim == 3 else pixels


def _read_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise DepthFormatError(f"depth array {path.name} unreadable") from exc


def load_depth_m(path: Path, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres of the depth file at `path`; `depth_scale` (units per metre) applies to integers."""
    if not path.is_file():
        raise DepthFormatError("depth image missing")
    suffix = path.suffix.lower()
    if suffix == ".exr":
        raw = _read_exr(path)
    elif suffix == ".npy":
        raw = _read_npy(path)
    else:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise DepthFormatError("depth image unreadable")
        if image.dtype != np.uint16:
            raise DepthFormatError(f"depth image must be single-channel uint16, got {image.dtype} with shape "
                                   f"{image.shape}")
        raw = image
    if raw.ndim != 2:
        raise DepthFormatError(f"depth must be single-channel, got shape {raw.shape}")
    if raw.dtype == np.uint16:
        depth = raw.astype(np.float32) / np.float32(depth_scale)
    elif raw.dtype in (np.float32, np.float64, np.float16):
        depth = raw.astype(np.float32)
    else:
        raise DepthFormatError(f"depth must be uint16 or float (metres), got {raw.dtype}")
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


__all__ = ["DEPTH_SUFFIXES", "DepthFormatError", "load_depth_m"]
