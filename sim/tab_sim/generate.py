"""Write one synthetic scan in the TAB layout, with ground truth beside it, deterministically by seed.

The room is built and rendered in the aligned frame; the written poses are in a raw world frame that is
the inverse of a random axis alignment (a rotation about z plus a translation), so readers must apply the
metadata's `axisAlignment` exactly as for a real ScanNet scan.
"""

from __future__ import annotations

import json
import os
import shutil
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from tab_schemas.groundtruth import GroundTruth, GTObject
from tab_sim import GENERATOR_VERSION
from tab_sim.queries import generate_queries
from tab_sim.render import Renderer, nearest_color_index, shade
from tab_sim.room import Room, generate_room
from tab_sim.sensor import SensorConfig, degrade_color, degrade_depth, jitter_pose
from tab_sim.trajectory import scan_trajectory

COLOR_SIZE = (1296, 968)
DEPTH_SIZE = (640, 480)
COLOR_K = (1170.187988, 1170.187988, 647.75, 483.75)
DEPTH_K = (577.870605, 577.870605, 319.5, 239.5)
MIN_VISIBLE_PIXELS = 400
_PNG_FAST = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def random_axis_alignment(rng: np.random.Generator) -> np.ndarray:
    """Raw world -> aligned: rotation about z by 10..80 degrees (either sign) plus a translation."""
    angle = np.deg2rad(rng.uniform(10, 80)) * rng.choice([-1, 1])
    align = np.eye(4)
    align[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    align[:3, 3] = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-0.1, 0.1))
    return align


def _fmt_matrix(m: np.ndarray) -> str:
    return "\n".join(" ".join(f"{v:.6f}" for v in row) for row in m) + "\n"


def _metadata(align: np.ndarray, n: int) -> str:
    rows = {
        "axisAlignment": " ".join(f"{v:.6f}" for v in align.reshape(-1)),
        "colorHeight": COLOR_SIZE[1], "colorWidth": COLOR_SIZE[0],
        "depthHeight": DEPTH_SIZE[1], "depthWidth": DEPTH_SIZE[0],
        "fx_color": f"{COLOR_K[0]:.6f}", "fx_depth": f"{DEPTH_K[0]:.6f}",
        "fy_color": f"{COLOR_K[1]:.6f}", "fy_depth": f"{DEPTH_K[1]:.6f}",
        "mx_color": f"{COLOR_K[2]:.6f}", "mx_depth": f"{DEPTH_K[2]:.6f}",
        "my_color": f"{COLOR_K[3]:.6f}", "my_depth": f"{DEPTH_K[3]:.6f}",
        "numColorFrames": n, "numDepthFrames": n, "sceneType": "Synthetic (tab_sim procedural room)",
    }
    return "".join(f"{k} = {v}\n" for k, v in rows.items())


def ground_truth_objects(room: Room, renderer: Renderer, scene_id: str) -> GroundTruth:
    objects = []
    for obj in room.objects:
        lo, hi = renderer.boxes[obj.id]
        attrs = {"color": obj.color} if obj.structural else {"color": obj.color, "size": obj.size_word}
        objects.append(GTObject(id=obj.id, label=obj.label, attributes=attrs, center=((lo + hi) / 2).tolist(),
                                size=(hi - lo).tolist(), parent_id=obj.parent_id, structural=obj.structural))
    return GroundTruth(scene_id=scene_id, objects=objects)


def _write(path: Path, ext: str, img: np.ndarray, params: list[int]) -> None:
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise OSError(f"cannot encode {path.name}")
    path.write_bytes(buf.tobytes())


def _render_frame(renderer: Renderer, pose: np.ndarray, cfg: SensorConfig, rng: np.random.Generator,
                  dark_geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(colour BGR uint8, depth uint16 mm, instances uint16 id+1) of one frame from the true aligned pose.

    One cast at colour resolution with a small border (so every depth pixel's colour neighbour exists);
    a misregistered colour camera is the same camera with its principal point shifted.
    """
    mx, my = cfg.misregistration_px
    pad = 2 + int(np.ceil(max(abs(mx), abs(my))))
    w, h = COLOR_SIZE
    padded = (COLOR_K[0], COLOR_K[1], COLOR_K[2] + mx + pad, COLOR_K[3] + my + pad)
    cast = renderer.cast(padded, w + 2 * pad, h + 2 * pad, pose)
    rgb = degrade_color(shade(cast, renderer)[pad : pad + h, pad : pad + w], cfg, rng)
    geom = cast.geom.reshape(h + 2 * pad, w + 2 * pad)[pad : pad + h, pad : pad + w]
    instances = (renderer.geom_obj[geom] + 1).astype(np.uint16)
    index = nearest_color_index(padded, DEPTH_K, DEPTH_SIZE, w + 2 * pad)
    dark = dark_geoms[cast.geom[index]] if cfg.dark_dropout_prob > 0 else np.zeros(index.shape, dtype=bool)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), degrade_depth(cast.depth[index], dark, cfg, rng), instances


def generate_scene(out_dir: Path, scene_id: str, *, seed: int, num_frames: int = 300,
                   sensor: SensorConfig | None = None, progress: bool = False) -> Path:
    """Write `<out_dir>/<scene_id>/` (TAB layout + gt/) and return it; same arguments -> identical files."""
    cfg = sensor or SensorConfig.clean()
    room_rng, traj_rng, align_rng, query_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
    room = generate_room(room_rng)
    renderer = Renderer(room)
    poses = scan_trajectory(traj_rng, room.width, room.depth, num_frames)
    align = random_axis_alignment(align_rng)
    raw_from_aligned = np.linalg.inv(align)
    dark_by_obj = {o.id: o.dark or o.glossy for o in room.objects}
    dark_geoms = np.array([dark_by_obj.get(int(i), False) for i in renderer.geom_obj])
    final = out_dir / scene_id
    work = out_dir / f".{scene_id}.tmp-{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    (work / "gt" / "instances").mkdir(parents=True)
    visible: dict[str, list[int]] = {}
    pending: deque[Future[None]] = deque()
    with ThreadPoolExecutor(max_workers=2) as pool:
        for i in tqdm(range(num_frames), desc=scene_id, unit="frame", disable=not progress):
            frng = np.random.default_rng([seed, 7, i])
            bgr, depth_mm, instances = _render_frame(renderer, poses[i], cfg, frng, dark_geoms)
            counts = np.bincount(instances.reshape(-1), minlength=len(room.objects) + 1)
            visible[str(i)] = [int(k) - 1 for k in np.nonzero(counts[1:] >= MIN_VISIBLE_PIXELS)[0] + 1]
            name = f"{i:05d}"
            written = jitter_pose(raw_from_aligned @ poses[i], cfg, frng)
            (work / f"{name}.txt").write_text(_fmt_matrix(written))
            pending.append(pool.submit(_write, work / f"{name}.jpg", ".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 92]))
            pending.append(pool.submit(_write, work / f"{name}.png", ".png", depth_mm, _PNG_FAST))
            pending.append(pool.submit(_write, work / "gt" / "instances" / f"{name}.png", ".png", instances, _PNG_FAST))
            while len(pending) > 9:
                pending.popleft().result()
        for fut in pending:
            fut.result()
    (work / "intrinsic.txt").write_text(_fmt_matrix(np.array(
        [[COLOR_K[0], 0, COLOR_K[2], 0], [0, COLOR_K[1], COLOR_K[3], 0], [0, 0, 1, 0], [0, 0, 0, 1]])))
    (work / f"{scene_id}.txt").write_text(_metadata(align, num_frames))
    gt = ground_truth_objects(room, renderer, scene_id)
    (work / "gt" / "objects.json").write_text(gt.model_dump_json(indent=1))
    (work / "gt" / "visible.json").write_text(json.dumps(visible))
    queries = generate_queries(gt, query_rng)
    (work / "gt" / "queries.json").write_text(json.dumps([q.model_dump() for q in queries], indent=1))
    (work / "gt" / "generator.json").write_text(json.dumps(
        {"generator_version": GENERATOR_VERSION, "seed": seed, "num_frames": num_frames, "sensor": cfg.model_dump()},
        indent=1))
    shutil.rmtree(final, ignore_errors=True)
    work.rename(final)
    return final


__all__ = ["COLOR_K", "COLOR_SIZE", "DEPTH_K", "DEPTH_SIZE", "generate_scene", "random_axis_alignment"]
