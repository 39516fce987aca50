"""The hand-made rectangle scene of tab_vision.demo_scene, re-exported for the tests."""

from tab_vision.demo_scene import LAYOUT, MINI_ID, OBJECTS, H, W, build_mini_scene, instance_map

__all__ = ["LAYOUT", "MINI_ID", "OBJECTS", "H", "W", "build_mini_scene", "instance_map"]
