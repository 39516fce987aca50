"""Artifact images to JPEG within a pixel budget, cached: reference clips are re-sent at every expansion step.

JPEG sources already inside the budget are sent byte for byte (no decode, no generation loss); larger ones are
decoded at a reduced DCT scale where possible, area-resized and re-encoded. A JPEG's size comes from Pillow,
which reads only the header (`Image.open` is lazy); the cache is cachetools' LRU.
"""

from __future__ import annotations

import io
import math
import threading
from pathlib import Path

import cv2
import numpy as np
from cachetools import LRUCache
from PIL import Image, UnidentifiedImageError

from tab_common.artifacts import resolve_ref
from tab_common.errors import InvalidInput, NotFound
from tab_vlm.backends.base import ImagePart

_JPEG_MAGIC = b"\xff\xd8\xff"
_REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))


def fit_to_budget(width: int, height: int, max_pixels: int) -> tuple[int, int]:
    """Largest (w, h) with the same aspect ratio and w*h <= max_pixels; never upscales."""
    if width * height <= max_pixels:
        return width, height
    scale = math.sqrt(max_pixels / (width * height))
    return max(1, math.floor(width * scale)), max(1, math.floor(height * scale))


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's header without decoding pixels; None if it is not a readable JPEG.

    Raises `InvalidInput` for a header whose size Pillow calls a decompression bomb (over twice
    `Image.MAX_IMAGE_PIXELS`): no decoder gets to allocate it.
    """
    try:
        with Image.open(io.BytesIO(data)) as img:
            return img.size if img.format == "JPEG" else None
    except Image.DecompressionBombError as exc:
        raise InvalidInput(f"image too large to decode: {exc}", code="invalid_image") from exc
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError):
        return None


def encode_image(data: bytes, *, max_pixels: int, quality: int) -> ImagePart:
    """JPEG bytes of an encoded image (JPEG, PNG, ...) within `max_pixels`; raises `InvalidInput` if undecodable."""
    if data.startswith(_JPEG_MAGIC):
        size = _jpeg_size(data)
        if size is not None and size[0] * size[1] <= max_pixels:
            return ImagePart(jpeg=data, width=size[0], height=size[1])
    buf = np.frombuffer(data, np.uint8)
    full = _jpeg_size(data) if data.startswith(_JPEG_MAGIC) else None
    flag = cv2.IMREAD_COLOR
    if full is not None:
        target = fit_to_budget(*full, max_pixels)
        flag = next((f for k, f in _REDUCED if full[0] / k >= target[0]), cv2.IMREAD_COLOR)
    img = cv2.imdecode(buf, flag)
    if img is None:
        raise InvalidInput("image cannot be decoded", code="invalid_image")
    h, w = img.shape[:2]
    source_w = full[0] if full is not None else w
    tw, th = fit_to_budget(w, h, max_pixels)
    if (tw, th) != (w, h):
        img = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
    ok, out = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InvalidInput("image cannot be encoded as JPEG", code="invalid_image")
    return ImagePart(jpeg=out.tobytes(), width=tw, height=th, scale=tw / source_w)


class ImageLoader:
    """Artifact ref -> `ImagePart`, with an LRU keyed by (path, mtime, size, pixel budget) so a rewritten file is
    re-read."""

    def __init__(self, data_root: Path, *, max_pixels: int, quality: int, cache_size: int) -> None:
        self._root = data_root
        self._max_pixels = max_pixels
        self._quality = quality
        self._cache: LRUCache[tuple[str, int, int, int], ImagePart] | None = (
            LRUCache(cache_size) if cache_size else None
        )
        self._lock = threading.Lock()

    def load(self, ref: str, max_pixels: int | None = None) -> ImagePart:
        """Within the loader's pixel budget, or `max_pixels` (a video frame's); raises `NotFound`
        (artifact_not_found) or `ArtifactEscape` for a bad reference."""
        budget = max_pixels or self._max_pixels
        path = resolve_ref(self._root, ref)
        if not path.is_file():
            raise NotFound(f"artifact is not a file: {ref}", code="artifact_not_found", details={"ref": ref})
        stat = path.stat()
        key = (str(path), stat.st_mtime_ns, stat.st_size, budget)
        if self._cache is not None:
            with self._lock:
                hit = self._cache.get(key)
            if hit is not None:
                return hit
        part = encode_image(path.read_bytes(), max_pixels=budget, quality=self._quality)
        if self._cache is not None:
            with self._lock:
                self._cache[key] = part
        return part


__all__ = ["ImageLoader", "encode_image", "fit_to_budget"]
