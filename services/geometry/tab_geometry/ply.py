"""Point-cloud files (PLY, through open3d's io), written atomically so readers never see half a file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import open3d as o3d

from tab_geometry.camera import check_shape


class CloudReadError(ValueError):
    """The file is not a readable point cloud."""


def write_ply(path: Path, points: np.ndarray) -> None:
    """Write (N, 3) `points` (metres) as a binary PLY at `path`, via a temporary file and a rename."""
    check_shape(points, ("N", 3), "points")
    path.parent.mkdir(parents=True, exist_ok=True)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp.ply")
    os.close(fd)
    try:
        if not o3d.io.write_point_cloud(Path(tmp), cloud, write_ascii=False, compressed=False, print_progress=False):
            raise OSError(f"open3d could not write {path}")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_ply(path: Path) -> np.ndarray:
    """(N, 3) float64 points of the point-cloud file at `path`; raises `CloudReadError` if it is not one."""
    if path.suffix.lower() != ".ply":
        raise CloudReadError(f"not a .ply file: {path.name}")
    if not _is_ply(path):
        raise CloudReadError(f"not a PLY point cloud: {path.name}")
    cloud = o3d.io.read_point_cloud(path, format="ply", print_progress=False)
    points = np.asarray(cloud.points, dtype=np.float64)
    if not np.isfinite(points).all():
        raise CloudReadError(f"cloud has non-finite coordinates: {path.name}")
    return points


def _is_ply(path: Path) -> bool:
    with path.open("rb") as fh:
        return fh.read(3) == b"ply"


__all__ = ["CloudReadError", "read_ply", "write_ply"]
