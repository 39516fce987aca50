"""Paths of the tool-service endpoints the pipeline calls, one place so a renamed route is a one-line change."""

VISION_SEGMENT = "/v1/segment"
VISION_SEGMENT_POINTS = "/v1/segment-points"
VISION_DETECT = "/v1/detect"
VISION_MARKS = "/v1/marks"
GEOMETRY_RECONSTRUCT = "/v1/reconstruct"
GEOMETRY_CENTROID = "/v1/centroid-complete"
GEOMETRY_BBOX = "/v1/bbox"
GEOMETRY_PROJECT = "/v1/project"
VLM_PARSE = "/v1/parse-query"
VLM_SCENE_FILTER = "/v1/scene-filter"
VLM_SCORE = "/v1/score"
VLM_VERIFY_TRACK = "/v1/verify-track"
VLM_SELECT_MARK = "/v1/select-mark"
VLM_CHAT = "/v1/chat"


__all__ = [
    "GEOMETRY_BBOX",
    "GEOMETRY_CENTROID",
    "GEOMETRY_PROJECT",
    "GEOMETRY_RECONSTRUCT",
    "VISION_DETECT",
    "VISION_MARKS",
    "VISION_SEGMENT",
    "VISION_SEGMENT_POINTS",
    "VLM_CHAT",
    "VLM_PARSE",
    "VLM_SCENE_FILTER",
    "VLM_SCORE",
    "VLM_SELECT_MARK",
    "VLM_VERIFY_TRACK",
]
