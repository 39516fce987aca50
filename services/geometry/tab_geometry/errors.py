"""The geometry service's error codes (the envelope and HTTP mapping come from tab_common.errors)."""

from __future__ import annotations

from tab_common.errors import InvalidInput, NotFound
from tab_schemas.errors import ErrorCode


class SceneNotFoundError(NotFound):
    code = ErrorCode.SCENE_NOT_FOUND


class FrameNotFoundError(NotFound):
    code = "frame_not_found"


class InvalidFrameError(InvalidInput):
    """The frame exists but was marked invalid at registration (no pose, unreadable files) or cannot be decoded."""

    code = "invalid_frame"


class MaskSizeMismatchError(InvalidInput):
    code = "mask_size_mismatch"


class InvalidMaskError(InvalidInput):
    code = "invalid_mask"


class InvalidCloudError(InvalidInput):
    code = "invalid_cloud"


__all__ = [
    "FrameNotFoundError",
    "InvalidCloudError",
    "InvalidFrameError",
    "InvalidMaskError",
    "MaskSizeMismatchError",
    "SceneNotFoundError",
]
