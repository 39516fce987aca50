"""Cloud cleaning as the reference: seeded subsample, statistical outlier removal, largest DBSCAN cluster (open3d).

Beyond the reference, the clustering can also keep clusters of comparable size to the largest (see `main_clusters`).

Every step returns indices into its input so callers can count what each stage kept. The reference subsampled with
the process-global np.random (boxes depended on query order); here the generator is seeded per call.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from tab_geometry.camera import check_shape


def _o3d_cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))


def seeded_subsample(n: int, max_points: int, seed: int) -> np.ndarray:
    """Sorted indices of at most `max_points` of `n` points, drawn without replacement by a generator seeded `seed`."""
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))


def statistical_inliers(
    points: np.ndarray, neighbors: int, std_ratio: float, voxel_m: float | None = None
) -> np.ndarray:
    """Indices of (N, 3) `points` whose mean distance to `neighbors` neighbours is within `std_ratio` std of the mean.

    Open3D's `remove_statistical_outlier`; the reference uses (35, 1.5). With `voxel_m` the test runs on voxel
    centroids and a point stays if its voxel does: raw density grows where many views overlap and falls on thin parts
    (chair legs), which SOR on raw points mistakes for outliers; voxel centroids have an even density.
    """
    check_shape(points, ("N", 3), "points")
    if voxel_m is not None:
        centres, inverse = voxel_groups(np.asarray(points, dtype=np.float64), voxel_m)
        keep = np.zeros(len(centres), dtype=bool)
        keep[statistical_inliers(centres, neighbors, std_ratio)] = True
        return np.nonzero(keep[inverse])[0]
    if len(points) <= neighbors:
        return np.arange(len(points))
    _, kept = _o3d_cloud(points).remove_statistical_outlier(nb_neighbors=neighbors, std_ratio=std_ratio)
    return np.sort(np.asarray(kept, dtype=np.int64))


def voxel_groups(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel centroids (V, 3) of (N, 3) `points` and the (N,) voxel index of each point."""
    keys = np.floor(points / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0) if len(keys) else 0
    span = keys.max(axis=0) + 1 if len(keys) else np.ones(3, np.int64)
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int64 per voxel: 1D unique is ~10x faster
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None], inverse


def surface_thickness(points: np.ndarray, voxel_m: float = 0.01, neighbors: int = 16, samples: int = 512) -> float:
    """Median over sampled 1 cm voxel centroids of the local surface's RMS thickness (m): the square root of the
    smallest eigenvalue of the covariance of the `neighbors` nearest centroids. ~0.5 mm for a clean sensor, ~5-10 mm
    for real and noisy scans (depth noise plus pose error); 0 when too few points to tell. Seeded: deterministic."""
    check_shape(points, ("N", 3), "points")
    centres, _ = voxel_groups(np.asarray(points, dtype=np.float64), voxel_m)
    if len(centres) <= neighbors:
        return 0.0
    pick = seeded_subsample(len(centres), samples, 0)
    _, idx = cKDTree(centres).query(centres[pick], k=neighbors)
    local = centres[idx] - centres[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("sni,snj->sij", local, local) / neighbors
    return float(np.median(np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, 0], 0.0))))


def smooth_surface(points: np.ndarray, radius_m: float, voxel_m: float = 0.01) -> np.ndarray:
    """(V, 3) float32: the voxel centroids of (N, 3) `points`, each moved to the point-weighted mean of the centroids
    within `radius_m`.

    Depth noise and per-frame pose error spread a fused surface into a slab a few centimetres thick, and the box (the
    cloud's extremes) grows by the slab's tails on every side. Averaging over a neighbourhood puts each face at the
    slab's middle, as a TSDF would; faces keep their position, only edges and thin tips pull in by a fraction of the
    radius.
    """
    check_shape(points, ("N", 3), "points")
    if len(points) == 0:
        return np.zeros((0, 3), np.float32)
    centres, inverse = voxel_groups(np.asarray(points, dtype=np.float64), voxel_m)
    weights = np.bincount(inverse, minlength=len(centres)).astype(np.float64)
    pairs = cKDTree(centres).query_pairs(radius_m, output_type="ndarray")
    rows = np.concatenate([np.arange(len(centres)), pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([np.arange(len(centres)), pairs[:, 1], pairs[:, 0]])
    w = weights[cols]
    total = np.bincount(rows, weights=w, minlength=len(centres))
    sums = np.stack([np.bincount(rows, weights=w * centres[cols, k], minlength=len(centres)) for k in range(3)], 1)
    return (sums / total[:, None]).astype(np.float32)


def main_clusters(
    points: np.ndarray,
    eps_m: float,
    min_points: int,
    voxel_m: float | None = None,
    keep_fraction: float | None = None,
) -> np.ndarray:
    """Indices of the points of the largest DBSCAN cluster (by point count), and of every cluster with at least
    `keep_fraction` of its points; all points if no cluster forms.

    Args:
        points: (N, 3) metres.
        eps_m, min_points: DBSCAN parameters (reference: 0.075 m, 15).
        voxel_m: cluster voxel centroids instead of points and give each point its voxel's label. Open3D's DBSCAN on
            100k dense points takes ~2 s here; 2 cm voxels take ~30 ms and split the same structures at eps 7.5 cm.
        keep_fraction: None keeps the largest cluster only (reference). Objects split into big parts where a thin
            link is too sparse to connect them (a plant's pot and foliage, a lamp's shade and base), while spill and
            stray fragments are tiny next to the target: a few % of the largest separates the two.
    Returns:
        (M,) sorted int64 indices into `points`.
    """
    check_shape(points, ("N", 3), "points")
    if len(points) == 0:
        return np.arange(0)
    if voxel_m is not None:
        centres, inverse = voxel_groups(np.asarray(points, dtype=np.float64), voxel_m)
        labels = np.asarray(_o3d_cloud(centres).cluster_dbscan(eps=eps_m, min_points=min_points))[inverse]
    else:
        labels = np.asarray(_o3d_cloud(points).cluster_dbscan(eps=eps_m, min_points=min_points))
    clustered = labels[labels >= 0]
    if clustered.size == 0:
        return np.arange(len(points))
    counts = np.bincount(clustered)
    if keep_fraction is None:
        return np.nonzero(labels == counts.argmax())[0]
    kept = counts >= keep_fraction * counts.max()
    return np.nonzero((labels >= 0) & kept[np.maximum(labels, 0)])[0]


__all__ = [
    "main_clusters",
    "seeded_subsample",
    "smooth_surface",
    "statistical_inliers",
    "surface_thickness",
    "voxel_groups",
]
