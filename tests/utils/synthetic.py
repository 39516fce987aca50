"""Session fixtures of synthetic scenes (generated once per test session by tab_sim; see the scenes issue).

Fixtures:
  synthetic_root  Path of a session data root holding the registered scenes below (`registry/scenes/*.json`,
                  frames under `scenes/<id>/`, ground truth under `scenes/<id>/gt/`).
  synth_clean     SceneModel of scene "synth_clean": clean sensor, CLEAN_FRAMES frames, seed CLEAN_SEED.
  synth_noisy     SceneModel of scene "synth_noisy": `SensorConfig.noisy()`, NOISY_FRAMES frames.
Helper:
  register_synthetic_scene(data_root, scene_id, *, seed, num_frames, sensor) -> SceneModel  (generate, copy in,
  register)

Generated folders are cached under `<repo>/var/test-cache/<key>/`, keyed on the generator's source code and
the parameters, so local reruns skip rendering (CI starts without the cache and renders once).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest

import tab_sim
from tab_scenes.readers import read_scene
from tab_scenes.store import load_scene, save_scene
from tab_schemas.scene import SceneModel
from tab_sim.generate import generate_scene
from tab_sim.sensor import SensorConfig

REPO = Path(__file__).resolve().parents[2]
CACHE_DIR = REPO / "var" / "test-cache"
SYNTH_CLEAN = "synth_clean"
SYNTH_NOISY = "synth_noisy"
CLEAN_SEED, CLEAN_FRAMES = 11, 60
NOISY_SEED, NOISY_FRAMES = 12, 60


def _generator_digest() -> str:
    """Hash of tab_sim's scene-generation sources, so a changed generator never reuses stale scenes."""
    root = Path(tab_sim.__file__).parent
    h = hashlib.sha256()
    for path in sorted(root.glob("*.py")):
        h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()[:16]


def cached_scene_folder(scene_id: str, *, seed: int, num_frames: int, sensor: SensorConfig | None = None) -> Path:
    """Folder of the generated scene (TAB layout + gt/), generating it into the cache on a miss."""
    cfg = sensor or SensorConfig.clean()
    params = {"gen": _generator_digest(), "id": scene_id, "seed": seed, "n": num_frames, "sensor": cfg.model_dump()}
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:20]
    folder = CACHE_DIR / key / scene_id
    if not (folder / "gt" / "generator.json").is_file():
        generate_scene(folder.parent, scene_id, seed=seed, num_frames=num_frames, sensor=cfg)
    return folder


def _copy_tree(src: Path, dst: Path) -> None:
    """Hard links where the file system allows (fast, no extra space), copies elsewhere."""

    def link_or_copy(s: str, d: str) -> None:
        try:
            os.link(s, d)
        except OSError:
            shutil.copy2(s, d)

    shutil.copytree(src, dst, copy_function=link_or_copy, dirs_exist_ok=True)


def register_synthetic_scene(data_root: Path, scene_id: str, *, seed: int, num_frames: int = 60,
                             sensor: SensorConfig | None = None, with_ground_truth: bool = False) -> SceneModel:
    """Generate (or reuse from the cache) a synthetic scene, place it at `scenes/<id>/` and register it (with its
    `gt/` folder as the record's ground truth when `with_ground_truth`). Files are hard links into the cache:
    replace a file (unlink, then write) rather than writing into it."""
    src = cached_scene_folder(scene_id, seed=seed, num_frames=num_frames, sensor=sensor)
    _copy_tree(src, data_root / "scenes" / scene_id)
    gt = f"scenes/{scene_id}/gt" if with_ground_truth else None
    scene = read_scene(data_root, f"scenes/{scene_id}", ground_truth=gt)
    save_scene(data_root, scene)
    return scene


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A session data root with the registered scenes `synth_clean` and `synth_noisy`."""
    root = tmp_path_factory.mktemp("synthetic_root")
    register_synthetic_scene(root, SYNTH_CLEAN, seed=CLEAN_SEED, num_frames=CLEAN_FRAMES, sensor=SensorConfig.clean())
    register_synthetic_scene(root, SYNTH_NOISY, seed=NOISY_SEED, num_frames=NOISY_FRAMES, sensor=SensorConfig.noisy())
    return root


@pytest.fixture(scope="session")
def synth_clean(synthetic_root: Path) -> SceneModel:
    return load_scene(synthetic_root, SYNTH_CLEAN)


@pytest.fixture(scope="session")
def synth_noisy(synthetic_root: Path) -> SceneModel:
    return load_scene(synthetic_root, SYNTH_NOISY)
