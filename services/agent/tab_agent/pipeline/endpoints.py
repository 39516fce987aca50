"""Paths of the tool-service endpoints the pipeline calls, read from their one declaration (`tab_schemas.endpoints`,
where the services' routers and the contract tests read them too)."""

from tab_schemas import endpoints

VISION_SEGMENT = endpoints.VISION_SEGMENT.path
VISION_SEGMENT_POINTS = endpoints.VISION_SEGMENT_POINTS.path
VISION_DETECT = endpoints.VISION_DETECT.path
VISION_ENCODE = endpoints.VISION_ENCODE.path
VISION_MARKS = endpoints.VISION_MARKS.path
VISION_BOX_VIEWS = endpoints.VISION_BOX_VIEWS.path
GEOMETRY_RECONSTRUCT = endpoints.GEOMETRY_RECONSTRUCT.path
GEOMETRY_CENTROID = endpoints.GEOMETRY_CENTROID_COMPLETE.path
GEOMETRY_BBOX = endpoints.GEOMETRY_BBOX.path
GEOMETRY_PROJECT = endpoints.GEOMETRY_PROJECT.path
VLM_PARSE = endpoints.VLM_PARSE_QUERY.path
VLM_SCENE_FILTER = endpoints.VLM_SCENE_FILTER.path
VLM_SCORE = endpoints.VLM_SCORE.path
VLM_VERIFY_TRACK = endpoints.VLM_VERIFY_TRACK.path
VLM_SELECT_MARK = endpoints.VLM_SELECT_MARK.path
VLM_CHAT = endpoints.VLM_CHAT.path


__all__ = [
    "GEOMETRY_BBOX",
    "GEOMETRY_CENTROID",
    "GEOMETRY_PROJECT",
    "GEOMETRY_RECONSTRUCT",
    "VISION_BOX_VIEWS",
    "VISION_DETECT",
    "VISION_ENCODE",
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
