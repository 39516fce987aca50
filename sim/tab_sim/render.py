"""Ray casting of a room with open3d's CPU `RaycastingScene`, and the shading and sampling built on one cast.

Convention: camera frame x right, y down, z forward (OpenCV/ScanNet); pixel (u, v) has its centre at
integer coordinates; ray directions have camera-z 1, so the hit distance *is* the z-depth. Only the
colour-resolution image is cast; the depth image samples it at the colour pixel nearest to each depth
pixel's `K_color K_depth^-1` mapping, the same nearest-pixel rule by which downstream code reads colour
masks at depth pixels, so depth and instance masks agree exactly under that rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import open3d as o3d

from tab_sim.assets import PartKind
from tab_sim.room import Room

LIGHT = (np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])).astype(np.float32)
Pinhole = tuple[float, float, float, float]


@cache
def _unit(kind: PartKind) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (centred, unit extent) and triangles of a primitive."""
    if kind == "box":
        mesh = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
        mesh.translate((-0.5, -0.5, -0.5))
    elif kind == "cylinder":
        mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=0.5, height=1.0, resolution=32, split=1)
    else:
        mesh = o3d.geometry.TriangleMesh.create_sphere(radius=0.5, resolution=16)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.uint32)


@cache
def camera_rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(H*W, 3) float32 camera-frame directions K^-1 [u, v, 1] of every pixel centre, and their inverse norms."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    dirs = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    return dirs.astype(np.float32), (1.0 / np.linalg.norm(dirs, axis=1)).astype(np.float32)


@dataclass
class Cast:
    """One cast of a W x H image: flat arrays, z-depth (inf = miss) and geometry index (last = miss)."""

    width: int
    height: int
    depth: np.ndarray
    geom: np.ndarray
    ndotl: np.ndarray
    ndotv: np.ndarray


class Renderer:
    """One room's ray-casting scene plus per-geometry object ids and materials."""

    def __init__(self, room: Room) -> None:
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=0)
        obj_ids, colors, glossy = [], [], []
        self.boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for obj in room.objects:
            lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
            for part in obj.parts:
                verts, tris = _unit(part.kind)
                world = verts * np.asarray(part.size) + np.asarray(part.center)
                lo, hi = np.minimum(lo, world.min(axis=0)), np.maximum(hi, world.max(axis=0))
                gid = self.scene.add_triangles(o3d.core.Tensor(world.astype(np.float32)), o3d.core.Tensor(tris))
                if gid != len(obj_ids):
                    raise RuntimeError("open3d returned unexpected geometry ids")
                obj_ids.append(obj.id)
                colors.append(part.color)
                glossy.append(part.glossy)
            self.boxes[obj.id] = (lo, hi)
        self.geom_obj = np.array([*obj_ids, -1], dtype=np.int32)
        self.geom_rgb = np.array([*colors, (0.0, 0.0, 0.0)], dtype=np.float32)
        self.geom_glossy = np.array([*glossy, False])

    def cast(self, intr: Pinhole, width: int, height: int, c2w: np.ndarray) -> Cast:
        """Cast one ray per pixel from a camera with pose `c2w` (4x4, aligned frame).

        open3d builds the rays in C++ with pixel centres at +0.5, hence the half-pixel shift of the principal point.
        """
        fx, fy, cx, cy = intr
        k = o3d.core.Tensor(np.array([[fx, 0, cx + 0.5], [0, fy, cy + 0.5], [0, 0, 1]]))
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            k, o3d.core.Tensor(np.linalg.inv(c2w)), width, height)
        out = self.scene.cast_rays(rays)
        t_hit = out["t_hit"].numpy().reshape(-1)
        geom = out["geometry_ids"].numpy().reshape(-1).astype(np.int32)
        geom[~np.isfinite(t_hit)] = len(self.geom_obj) - 1
        n = out["primitive_normals"].numpy().reshape(-1, 3)
        d = rays.numpy().reshape(-1, 6)
        _, inv_norm = camera_rays(*intr, width, height)
        ndotv = (n[:, 0] * d[:, 3] + n[:, 1] * d[:, 4] + n[:, 2] * d[:, 5]) * inv_norm
        ndotl = n[:, 0] * LIGHT[0] + n[:, 1] * LIGHT[1] + n[:, 2] * LIGHT[2]
        ndotl *= -np.sign(ndotv)
        return Cast(width, height, t_hit, geom, ndotl, np.abs(ndotv))


def shade(cast: Cast, renderer: Renderer) -> np.ndarray:
    """(H, W, 3) uint8 RGB: Lambert from one key light plus a headlight and ambient term, misses black."""
    light = 0.25 + 0.45 * np.clip(cast.ndotl, 0, None) + 0.35 * cast.ndotv
    glossy = renderer.geom_glossy[cast.geom]
    spec = np.zeros_like(light)
    spec[glossy] = cast.ndotv[glossy] ** 40 * 0.6
    channels = []
    for c in range(3):
        ch = np.take(renderer.geom_rgb[:, c], cast.geom) * light + spec
        channels.append(np.clip(ch * 255 + 0.5, 0, 255).astype(np.uint8).reshape(cast.height, cast.width))
    return cv2.merge(channels)


@cache
def nearest_color_index(color: Pinhole, depth: Pinhole, depth_size: tuple[int, int],
                        padded_width: int) -> np.ndarray:
    """(H_d, W_d) flat index into a colour cast of the colour pixel nearest each depth pixel's mapping."""
    u, v = np.meshgrid(np.arange(depth_size[0], dtype=np.float64), np.arange(depth_size[1], dtype=np.float64))
    uc = np.rint((u - depth[2]) / depth[0] * color[0] + color[2]).astype(np.int64)
    vc = np.rint((v - depth[3]) / depth[1] * color[1] + color[3]).astype(np.int64)
    return vc * padded_width + uc


__all__ = ["Cast", "Renderer", "camera_rays", "nearest_color_index", "shade"]
