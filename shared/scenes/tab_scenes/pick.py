"""Choose one frame of a registered scene for a smoke run (the model check commands of the services)."""

from __future__ import annotations

from pathlib import Path

from tab_scenes.store import SceneNotFound, list_scenes, load_scene
from tab_schemas.errors import scene_not_found_message
from tab_schemas.scene import FrameRecord, SceneModel


class NoFrame(LookupError):
    """No such scene or frame is registered; the message says what to do, in one line."""


def pick_frame(data_root: Path, scene_id: str | None = None, frame: int | None = None
               ) -> tuple[SceneModel, FrameRecord]:
    """The scene (default: the first registered) and its frame `frame` (default: the middle one)."""
    if scene_id is None:
        scenes = list_scenes(data_root)
        if not scenes:
            raise NoFrame(f"no registered scene under TAB_DATA_DIR={data_root}: register one (POST /v1/scenes on "
                          f"the agent) or pass --scene")
        scene = scenes[0]
    else:
        try:
            scene = load_scene(data_root, scene_id)
        except SceneNotFound as exc:
            raise NoFrame(f"{scene_not_found_message(scene_id)} under {data_root}") from exc
    by_index = {f.index: f for f in scene.frames}
    index = frame if frame is not None else scene.frames[len(scene.frames) // 2].index
    if index not in by_index:
        raise NoFrame(f"scene {scene.scene_id} has no frame {index} (it has {len(by_index)})")
    return scene, by_index[index]


__all__ = ["NoFrame", "pick_frame"]
