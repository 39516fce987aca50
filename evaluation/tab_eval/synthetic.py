"""Synthetic scenes for the ablation and the benchmark: generated once (cached by their generator settings),
registered through the agent's public API, and read back as queries plus ground truth."""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import httpx

from tab_eval import datasets
from tab_schemas.endpoints import API_PREFIX
from tab_sim import GENERATOR_VERSION
from tab_sim.generate import generate_scene
from tab_sim.sensor import SensorConfig

log = logging.getLogger(__name__)

SCENES_DIR = "scenes"


@dataclass(frozen=True)
class SceneSpec:
    scene_id: str
    seed: int
    num_frames: int
    noisy: bool


def _up_to_date(folder: Path, spec: SceneSpec, sensor: SensorConfig) -> bool:
    meta = folder / "gt" / "generator.json"
    if not meta.is_file():
        return False
    info = json.loads(meta.read_text())
    return (
        info.get("generator_version") == GENERATOR_VERSION
        and info.get("seed") == spec.seed
        and info.get("num_frames") == spec.num_frames
        and info.get("sensor") == sensor.model_dump(mode="json")
    )


def ensure_scene(data_root: Path, spec: SceneSpec) -> Path:
    """The scene folder under `<data_root>/scenes/`, generated only when missing or made with other settings."""
    sensor = SensorConfig.noisy() if spec.noisy else SensorConfig.clean()
    folder = data_root / SCENES_DIR / spec.scene_id
    if _up_to_date(folder, spec, sensor):
        return folder
    log.warning("generating synthetic scene %s (%d frames; a few minutes)", spec.scene_id, spec.num_frames)
    return generate_scene(data_root / SCENES_DIR, spec.scene_id, seed=spec.seed, num_frames=spec.num_frames,
                          sensor=sensor, progress=True)  # fmt: skip


def register(base_url: str, scene_id: str) -> None:
    """Register (or re-register) a generated scene with the running agent: `POST /v1/scenes`."""
    with httpx.Client(base_url=base_url, timeout=300) as client:
        client.delete(f"{API_PREFIX}/scenes/{scene_id}")
        resp = client.post(f"{API_PREFIX}/scenes", json={"scene_id": scene_id, "path": f"{SCENES_DIR}/{scene_id}"})
        if resp.status_code >= 400:
            raise RuntimeError(f"registering {scene_id} failed: {resp.status_code} {resp.text[:300]}")


def clear_model_caches(data_root: Path, scene_id: str) -> None:
    """Drop the scene's cached model results (`cache/<service>/<scene>/`): their keys do not include the
    simulators' imperfection settings, and a benchmark's first query must pay for a cold cache."""
    for folder in (data_root / "cache").glob(f"*/{scene_id}"):
        shutil.rmtree(folder, ignore_errors=True)


def load_scene_set(data_root: Path, scene_ids: list[str]) -> tuple[list[datasets.EvalQuery], datasets.GTIndex]:
    """Every query of the scenes' `gt/queries.json` with its split tags, and their ground truth."""
    dirs = [data_root / SCENES_DIR / s / "gt" for s in scene_ids]
    gt = datasets.load_gt(dirs)
    queries = [q for d in dirs for q in datasets.load_synthetic_queries(d)]
    return datasets.fill_tags(queries, gt), gt


__all__ = ["SceneSpec", "clear_model_caches", "ensure_scene", "load_scene_set", "register"]
