"""A handheld-like scanning path: a slow loop around the room, the view swinging between walls and middle.

Poses are camera-to-world in the aligned frame (camera x right, y down, z forward). Everything is a smooth
function of the path parameter plus seeded low-amplitude wobble, so consecutive frames overlap strongly.
"""

from __future__ import annotations

import numpy as np

LOOPS = 1.3


def look_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation looking along `yaw` (about +z from +x), `pitch` (up positive), `roll`."""
    fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    c, s = np.cos(roll), np.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    return np.stack([right, down, fwd], axis=1)


def _wobble(rng: np.random.Generator, s: np.ndarray, amplitude: float) -> np.ndarray:
    """Sum of a few seeded sines: smooth, bounded hand shake."""
    out = np.zeros_like(s)
    for freq in (7.0, 13.0, 29.0):
        out += amplitude / 3 * np.sin(2 * np.pi * freq * s + rng.uniform(0, 2 * np.pi))
    return out


def scan_trajectory(rng: np.random.Generator, width: float, depth: float, num_frames: int) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses (aligned frame) for a room of `width` x `depth` centred on the origin."""
    s = np.linspace(0.0, 1.0, num_frames)
    a, b = max(width / 2 - 1.05, 0.6), max(depth / 2 - 1.05, 0.6)
    theta = rng.uniform(0, 2 * np.pi) + 2 * np.pi * LOOPS * s
    radial = 1 + 0.08 * np.sin(3 * theta + rng.uniform(0, 2 * np.pi))
    x, y = a * radial * np.cos(theta) + _wobble(rng, s, 0.03), b * radial * np.sin(theta) + _wobble(rng, s, 0.03)
    z = 1.6 + 0.1 * np.sin(2 * np.pi * 2.3 * s + rng.uniform(0, 2 * np.pi)) + _wobble(rng, s, 0.015)
    swing = 1.35 * np.sin(2 * np.pi * 4.0 * s + rng.uniform(0, 2 * np.pi))
    yaw = theta + np.pi / 2 + swing + _wobble(rng, s, 0.03)
    pitch = -np.deg2rad(26) + np.deg2rad(14) * np.sin(2 * np.pi * 3.1 * s + rng.uniform(0, 2 * np.pi))
    pitch += _wobble(rng, s, 0.02)
    roll = _wobble(rng, s, np.deg2rad(2.0))
    poses = np.tile(np.eye(4), (num_frames, 1, 1))
    for i in range(num_frames):
        poses[i, :3, :3] = look_rotation(yaw[i], pitch[i], roll[i])
        poses[i, :3, 3] = (x[i], y[i], z[i])
    return poses


__all__ = ["look_rotation", "scan_trajectory"]
