"""The KPConv neighbour pyramid of one fragment, on the CPU: voxel-centroid levels + radius graphs.

As 2D3D-MATR's collate (vision3d ``build_grid_and_radius_graph_pyramid``): level 0 is the input
cloud as given (no subsampling); level ``l >= 1`` is the voxel-centroid subsampling of level
``l - 1`` with voxel ``voxel_size * 2**l`` (0.05, 0.1, 0.2 m for the paper's 0.025). Level ``l``
searches radius ``r_l = radius * 2**l`` (radius = 2.5 x voxel): ``neighbors[l]`` (level l in
level l) and ``subsampling[l]`` (level l+1 in level l) within ``r_l``, capped at
``neighbor_limits[l]``; ``upsampling[l]`` (level l in level l+1) within ``2 r_l``, capped at
``neighbor_limits[l+1]``. Rows are sorted nearest first and padded with the support size
(the shadow index). Radius search: scipy ``cKDTree.query(k=limit, distance_upper_bound=r)``, one
tree per level, the queries split over threads (``workers``; each query's answer, ties included,
does not depend on the split: the indices are those of the one-thread search).

Neighbour limits are calibrated on the train set as vision3d's ``calibrate_neighbors_pack_mode``
does (:func:`calibrate_neighbor_limits`) and cached in a JSON file.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from mincd_bench.atomic import atomic_write_text
from mincd_bench.errors import InputError
from mincd_bench.processes import loader_threads

CACHE_VERSION = 1


@dataclass
class PointPyramid:
    """Neighbour pyramid of one cloud (``L`` levels).

    Attributes:
        points: L tensors ``(N_l, 3)`` float32; level 0 = the input cloud.
        neighbors: L tensors ``(N_l, K_l)`` int64, radius neighbours within level l, padded with
            N_l.
        subsampling: L-1 tensors ``(N_{l+1}, K_l)`` int64, neighbours in level l of each level-(l+1)
            point, padded with N_l.
        upsampling: L-1 tensors ``(N_l, K_{l+1})`` int64, level-(l+1) points within ``2 r_l`` of
            each level-l point, nearest first (column 0 = the nearest), padded with N_{l+1}.
        voxel_sizes: L floats, the voxel of each level (level 0: the nominal base voxel).
        radii: L floats, the search radius ``r_l`` of each level (m).
    """

    points: list[Tensor]
    neighbors: list[Tensor]
    subsampling: list[Tensor]
    upsampling: list[Tensor]
    voxel_sizes: tuple[float, ...] = ()
    radii: tuple[float, ...] = ()

    @property
    def num_levels(self) -> int:
        return len(self.points)

    def to(self, device) -> PointPyramid:
        """A copy with every tensor on ``device``."""
        return PointPyramid(
            points=[t.to(device) for t in self.points],
            neighbors=[t.to(device) for t in self.neighbors],
            subsampling=[t.to(device) for t in self.subsampling],
            upsampling=[t.to(device) for t in self.upsampling],
            voxel_sizes=self.voxel_sizes,
            radii=self.radii,
        )


def _as_points(points: Any, where: str) -> np.ndarray:
    if isinstance(points, Tensor):
        points = points.detach().cpu().numpy()
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or not np.issubdtype(points.dtype, np.number):
        raise InputError(
            where, f"expected numeric points of shape (N, 3), found {points.dtype} {points.shape}"
        )
    if len(points) == 0:
        raise InputError(where, "expected a non-empty cloud, found 0 points")
    points = np.ascontiguousarray(points, dtype=np.float32)
    if not np.isfinite(points).all():
        raise InputError(where, "expected finite coordinates, found NaN or inf")
    return points


def _check_params(num_stages: int, voxel_size: float, radius: float, where: str) -> None:
    if int(num_stages) != num_stages or num_stages < 1:
        raise InputError(f"{where}: num_stages", f"expected an integer >= 1, found {num_stages}")
    if not voxel_size > 0 or not radius > 0:
        raise InputError(
            f"{where}: voxel_size/radius", f"expected > 0, found {voxel_size} / {radius}"
        )


def grid_subsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Voxel centroids ``(M, 3)`` float32 of ``points (N, 3)``: voxels ``floor(p / voxel_size)``,
    one centroid per occupied voxel, ordered by voxel (x fastest, then y, then z)."""
    pts = np.asarray(points, dtype=np.float64)
    cells = np.floor(pts / voxel_size).astype(np.int64)
    cells -= cells.min(0)
    dims = cells.max(0) + 1
    keys = cells[:, 0] + dims[0] * (cells[:, 1] + dims[1] * cells[:, 2])
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack(
        [np.bincount(inverse, weights=pts[:, d], minlength=len(counts)) for d in range(3)], 1
    )
    return (sums / counts[:, None]).astype(np.float32)


def radius_neighbors(
    queries: np.ndarray, tree: cKDTree, radius: float, limit: int, workers: int = 1
) -> np.ndarray:
    """``(Nq, limit)`` int64: the ``limit`` nearest support points within ``radius`` of each query,
    nearest first, padded with the support size ``tree.n``; ``workers`` threads split the
    queries."""
    _, idx = tree.query(queries, k=int(limit), distance_upper_bound=radius, workers=int(workers))
    return np.asarray(idx, dtype=np.int64).reshape(len(queries), int(limit))


def level_points(points: np.ndarray, num_stages: int, voxel_size: float) -> list[np.ndarray]:
    """The L level clouds: level 0 = ``points``, level l = centroids at voxel
    ``voxel_size * 2**l``."""
    levels = [points]
    for level in range(1, num_stages):
        levels.append(grid_subsample(levels[-1], voxel_size * 2**level))
    return levels


def build_pyramid(
    points: np.ndarray | Tensor,
    num_stages: int,
    voxel_size: float,
    radius: float,
    neighbor_limits: list[int],
    workers: int | None = None,
) -> PointPyramid:
    """The neighbour pyramid of one cloud (see the module docstring).

    Args:
        points: ``(N, 3)`` cloud (numpy or tensor; any float dtype, used as float32).
        num_stages: number of levels L (4 in the paper).
        voxel_size: base voxel (m, 0.025 in the paper); level l uses ``voxel_size * 2**l``.
        radius: level-0 search radius (m, 2.5 x voxel); level l uses ``radius * 2**l``.
        neighbor_limits: L ints, the neighbour cap per level (from
            :func:`calibrate_neighbor_limits`).
        workers: threads of the radius searches (``None``:
            :func:`~mincd_bench.processes.loader_threads`); the result does not depend on it.
    """
    _check_params(num_stages, voxel_size, radius, "build_pyramid")
    workers = loader_threads() if workers is None else max(1, int(workers))
    limits = [int(k) for k in neighbor_limits]
    if len(limits) != num_stages or min(limits) < 1:
        raise InputError(
            "build_pyramid: neighbor_limits",
            f"expected {num_stages} integers >= 1, found {list(neighbor_limits)}",
        )
    levels = level_points(_as_points(points, "build_pyramid: points"), num_stages, voxel_size)
    trees = [cKDTree(p) for p in levels]
    radii = [radius * 2**level for level in range(num_stages)]
    neighbors, subsampling, upsampling = [], [], []
    for level in range(num_stages):
        neighbors.append(
            radius_neighbors(levels[level], trees[level], radii[level], limits[level], workers)
        )
        if level + 1 < num_stages:
            subsampling.append(
                radius_neighbors(
                    levels[level + 1], trees[level], radii[level], limits[level], workers
                )
            )
            upsampling.append(
                radius_neighbors(
                    levels[level], trees[level + 1], 2 * radii[level], limits[level + 1], workers
                )
            )
    as_t = torch.from_numpy
    return PointPyramid(
        points=[as_t(p) for p in levels],
        neighbors=[as_t(n) for n in neighbors],
        subsampling=[as_t(s) for s in subsampling],
        upsampling=[as_t(u) for u in upsampling],
        voxel_sizes=tuple(voxel_size * 2**level for level in range(num_stages)),
        radii=tuple(radii),
    )


def histogram_size(voxel_size: float, radius: float) -> int:
    """vision3d's bound on a neighbourhood's size: ``ceil(4/3 pi (radius / voxel + 1)^3)``."""
    return int(math.ceil(4.0 / 3.0 * math.pi * (radius / voxel_size + 1) ** 3))


def neighbor_count_histogram(
    points: np.ndarray | Tensor, num_stages: int, voxel_size: float, radius: float
) -> np.ndarray:
    """``(L, hist_n)`` int64 histogram of per-point neighbour counts (self included) within ``r_l``
    on each level, counts capped at ``hist_n`` and those reaching it dropped, as vision3d does."""
    hist_n = histogram_size(voxel_size, radius)
    levels = level_points(
        _as_points(points, "calibrate_neighbor_limits: point cloud"), num_stages, voxel_size
    )
    hist = np.zeros((num_stages, hist_n), dtype=np.int64)
    for level, pts in enumerate(levels):
        strict = np.nextafter(radius * 2**level, 0.0)  # d < r, as the pyramid's search
        counts = cKDTree(pts).query_ball_point(pts, strict, return_length=True)
        counts = np.minimum(np.asarray(counts, dtype=np.int64), hist_n)
        hist[level] = np.bincount(counts, minlength=hist_n + 1)[:hist_n]
    return hist


def limits_from_histogram(hist: np.ndarray, percentile: float) -> list[int]:
    """Per level, the smallest count c with ``cumsum[c] >= percentile * total`` (vision3d's
    rule)."""
    cum = np.cumsum(hist, axis=1)
    return [
        max(1, int(np.sum(cum[level] < percentile * cum[level, -1]))) for level in range(len(hist))
    ]


def _fingerprint(clouds: list[np.ndarray]) -> str:
    digest = hashlib.sha256()
    for cloud in clouds:
        digest.update(str(cloud.shape).encode())
        digest.update(cloud.tobytes())
    return digest.hexdigest()[:16]


def _read_cache(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(
            path, f"expected a JSON neighbour-limit cache (delete it to recompute): {err}"
        ) from err
    if not isinstance(data, dict):
        raise InputError(
            path, "expected a JSON object mapping keys to neighbour limits (delete it to recompute)"
        )
    return data


def calibrate_neighbor_limits(
    point_clouds: Iterable[np.ndarray | Tensor],
    num_stages: int,
    voxel_size: float,
    radius: float,
    percentile: float = 0.8,
    cache: Path | str | None = None,
    *,
    fingerprint: str | None = None,
    sample_threshold: int | None = 2000,
) -> list[int]:
    """Neighbour limits per level: the ``percentile`` of neighbour counts over training clouds.

    The rule of vision3d ``calibrate_neighbors_pack_mode``: a histogram of neighbour counts per
    level (bins ``0 .. hist_n - 1``, see :func:`neighbor_count_histogram`), accumulated cloud by
    cloud until every level holds more than ``sample_threshold`` points (official: 2000;
    ``None`` = every cloud), then per level the smallest count reaching ``percentile`` of the mass.

    Args:
        point_clouds: training clouds ``(N, 3)`` in order (as the DataModule yields them).
        num_stages, voxel_size, radius: as :func:`build_pyramid`.
        percentile: kept share in (0, 1] (0.8 in the paper).
        cache: JSON file of limits keyed by (fingerprint, parameters); a hit returns without
            touching ``point_clouds``. Written atomically; several keys share one file.
        fingerprint: a name for the dataset (e.g. its split's pair ids hashed). ``None`` = hash
            of the clouds themselves (all of them are read first).
        sample_threshold: see above.
    """
    _check_params(num_stages, voxel_size, radius, "calibrate_neighbor_limits")
    if not 0.0 < percentile <= 1.0:
        raise InputError(
            "calibrate_neighbor_limits: percentile", f"expected in (0, 1], found {percentile}"
        )
    params = {
        "version": CACHE_VERSION,
        "num_stages": int(num_stages),
        "voxel_size": float(voxel_size),
        "radius": float(radius),
        "percentile": float(percentile),
        "sample_threshold": sample_threshold,
    }
    clouds: Iterable = point_clouds
    key = None
    if cache is not None:
        cache = Path(cache)
        if fingerprint is None:
            clouds = [_as_points(c, "calibrate_neighbor_limits: point cloud") for c in point_clouds]
            fingerprint = _fingerprint(clouds)
        key = hashlib.sha256(
            json.dumps({"fingerprint": fingerprint, **params}, sort_keys=True).encode()
        ).hexdigest()[:16]
        entry = _read_cache(cache).get(key)
        if isinstance(entry, dict) and isinstance(entry.get("neighbor_limits"), list):
            return [int(k) for k in entry["neighbor_limits"]]

    hist, used = None, 0
    for cloud in clouds:
        h = neighbor_count_histogram(cloud, num_stages, voxel_size, radius)
        hist = h if hist is None else hist + h
        used += 1
        if sample_threshold is not None and hist.sum(1).min() > sample_threshold:
            break
    if hist is None:
        raise InputError(
            "calibrate_neighbor_limits: point_clouds",
            "expected at least one training cloud, found none",
        )
    limits = limits_from_histogram(hist, percentile)

    if cache is not None:
        data = _read_cache(cache)
        data[key] = {
            "neighbor_limits": limits,
            "fingerprint": fingerprint,
            "params": params,
            "clouds_used": used,
        }
        atomic_write_text(cache, json.dumps(data, indent=1, sort_keys=True) + "\n")
    return limits


class PyramidTransform:
    """Per-sample preprocessing for the DataModule's collate (picklable; runs in the workers):
    sets ``sample.extras[key] = build_pyramid(sample.points, ...)``.

    Args:
        num_stages, voxel_size, radius, neighbor_limits: as :func:`build_pyramid`.
        key: the extras key (``"pyramid"``).
    """

    def __init__(
        self,
        num_stages: int,
        voxel_size: float,
        radius: float,
        neighbor_limits: list[int],
        key: str = "pyramid",
    ):
        _check_params(num_stages, voxel_size, radius, "PyramidTransform")
        self.num_stages, self.voxel_size, self.radius = (
            int(num_stages),
            float(voxel_size),
            float(radius),
        )
        self.neighbor_limits = [int(k) for k in neighbor_limits]
        self.key = key

    @classmethod
    def from_config(cls, cfg_point, neighbor_limits: list[int]) -> PyramidTransform:
        """From the ``model.point`` config section (radius = ``kpconv_radius`` x ``voxel_size``)."""
        num_stages, voxel_size, radius = pyramid_params(cfg_point)
        return cls(num_stages, voxel_size, radius, neighbor_limits)

    def __call__(self, sample):
        sample.extras[self.key] = build_pyramid(
            sample.points, self.num_stages, self.voxel_size, self.radius, self.neighbor_limits
        )
        return sample

    def __repr__(self) -> str:
        return (
            f"PyramidTransform(num_stages={self.num_stages}, voxel_size={self.voxel_size:g}, "
            f"radius={self.radius:g}, neighbor_limits={self.neighbor_limits})"
        )


def pyramid_params(cfg_point) -> tuple[int, float, float]:
    """``(num_stages, voxel_size, radius)`` from the ``model.point`` config section."""
    try:
        return (
            int(cfg_point["num_stages"]),
            float(cfg_point["voxel_size"]),
            float(cfg_point["voxel_size"]) * float(cfg_point["kpconv_radius"]),
        )
    except KeyError as err:
        raise InputError(
            f"config model.point.{err.args[0]}", "missing (needed for the neighbour pyramid)"
        ) from err
