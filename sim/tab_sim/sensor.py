"""Configurable RGB-D sensor imperfections; every effect is off in `SensorConfig.clean()`.

Depth noise grows with z^2 (structured-light sensors), holes are blobs of missing depth, flying pixels
are interpolated depths at discontinuities, dark and glossy surfaces drop out, written poses carry jitter
(the images stay rendered from the true pose) and the colour camera can be offset from the depth camera
by a few pixels that the written intrinsics do not mention.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class SensorConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    depth_noise: float = Field(default=0.0, ge=0, description="Depth noise sigma = depth_noise * z^2 (1/m).")
    hole_fraction: float = Field(default=0.0, ge=0, le=0.5, description="Fraction of depth pixels in holes.")
    flying_pixel_prob: float = Field(default=0.0, ge=0, le=1, description="Chance a depth-edge pixel flies.")
    dark_dropout_prob: float = Field(default=0.0, ge=0, le=1, description="Dropout chance on dark/glossy pixels.")
    pose_jitter_m: float = Field(default=0.0, ge=0, description="Std of translation jitter of written poses.")
    pose_jitter_deg: float = Field(default=0.0, ge=0, description="Std of rotation jitter of written poses.")
    misregistration_px: tuple[float, float] = Field(
        default=(0.0, 0.0), description="Colour image offset (colour pixels) not reflected in the intrinsics."
    )
    color_noise: float = Field(default=0.0, ge=0, description="Std of per-pixel colour noise (0..1 scale).")
    max_depth_m: float = Field(default=8.0, gt=0, description="Readings beyond this are missing.")

    @classmethod
    def clean(cls) -> SensorConfig:
        return cls()

    @classmethod
    def noisy(cls) -> SensorConfig:
        """Roughly a ScanNet-era structured-light sensor with a SLAM-estimated trajectory."""
        return cls(depth_noise=0.0025, hole_fraction=0.03, flying_pixel_prob=0.5, dark_dropout_prob=0.5,
                   pose_jitter_m=0.01, pose_jitter_deg=0.4, misregistration_px=(2.0, 1.0), color_noise=0.015)


def degrade_depth(depth: np.ndarray, dark: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float z-depth in metres (inf = miss) -> uint16 millimetres with the configured defects."""
    z = np.where(np.isfinite(depth) & (depth <= cfg.max_depth_m), depth, 0.0).astype(np.float64)
    valid = z > 0
    if cfg.flying_pixel_prob > 0:
        far = z.copy()
        for dst, src in (((slice(1, None),), (slice(None, -1),)), ((slice(None, -1),), (slice(1, None),)),
                         ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                         ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
            np.maximum(far[dst], z[src], out=far[dst])
        edge = valid & (far - z > 0.1) & (rng.random(z.shape) < cfg.flying_pixel_prob)
        t = rng.uniform(0.2, 0.8, size=z.shape)
        z = np.where(edge, z + t * (far - z), z)
    if cfg.depth_noise > 0:
        z = z + rng.standard_normal(z.shape) * cfg.depth_noise * z**2
    drop = np.zeros(z.shape, dtype=bool)
    if cfg.hole_fraction > 0:
        field = rng.random((z.shape[0] // 16 + 1, z.shape[1] // 16 + 1)).astype(np.float32)
        field = cv2.resize(field, (z.shape[1], z.shape[0]), interpolation=cv2.INTER_CUBIC)
        drop |= field > np.quantile(field, 1 - cfg.hole_fraction)
    if cfg.dark_dropout_prob > 0:
        drop |= dark & (rng.random(z.shape) < cfg.dark_dropout_prob)
    z[drop | ~valid] = 0
    return np.clip(np.round(z * 1000.0), 0, 65535).astype(np.uint16)


def degrade_color(rgb: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    if cfg.color_noise <= 0:
        return rgb
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * (cfg.color_noise * 255)
    return np.clip(rgb + noise, 0, 255).astype(np.uint8)


def jitter_pose(pose: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """`pose` composed with a small random rigid motion (in the camera frame)."""
    if cfg.pose_jitter_m <= 0 and cfg.pose_jitter_deg <= 0:
        return pose
    angles = np.deg2rad(rng.normal(0, cfg.pose_jitter_deg, 3)) if cfg.pose_jitter_deg > 0 else np.zeros(3)
    delta = np.eye(4)
    delta[:3, :3] = cv2.Rodrigues(angles.reshape(3, 1))[0]
    delta[:3, 3] = rng.normal(0, cfg.pose_jitter_m, 3) if cfg.pose_jitter_m > 0 else 0.0
    return pose @ delta


__all__ = ["SensorConfig", "degrade_color", "degrade_depth", "jitter_pose"]
