"""Cloud preparation: voxel downsampling, outlier removal and normals.

Shapes: points are ``(N, 3)`` float64 arrays, metres.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import open3d


def voxel_downsample(points: ArrayLike, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroid of the points in each ``voxel``-sized cube.

    Returns ``(centroids (M, 3), inverse (N,))`` where ``inverse[i]`` is the voxel of point i.
    """
    points = np.asarray(points, dtype=float)
    keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((counts.size, 3))
    for axis in range(3):
        sums[:, axis] = np.bincount(inverse, weights=points[:, axis], minlength=counts.size)
    return sums / counts[:, None], inverse


def to_o3d(points: ArrayLike) -> open3d.geometry.PointCloud:
    """An ``open3d.geometry.PointCloud`` of ``(N, 3)`` points."""
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))


def outlier_mask(points: ArrayLike, *, neighbours: int = 12, std_ratio: float = 2.5) -> np.ndarray:
    """``(N,)`` bool, True for points kept by open3d's statistical outlier removal."""
    points = np.asarray(points, dtype=float)
    if points.shape[0] <= neighbours:
        return np.ones(points.shape[0], bool)
    _, kept = to_o3d(points).remove_statistical_outlier(neighbours, std_ratio)
    mask = np.zeros(points.shape[0], bool)
    mask[np.asarray(kept, dtype=np.int64)] = True
    return mask


def normals(points: ArrayLike, radius: float, max_nn: int = 16) -> np.ndarray:
    """``(N, 3)`` unit surface normals (sign arbitrary) from local PCA within ``radius`` m."""
    import open3d as o3d

    cloud = to_o3d(points)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    return np.asarray(cloud.normals, dtype=float)
