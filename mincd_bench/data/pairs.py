"""The torch Dataset of image/fragment pairs: loading, resizing, sampling, augmentation, GT pairs.

Follows 2D3D-MATR's pipeline (DESIGN 4): grey image in [0, 1] minus its mean; cloud features =
ones; training augmentation about the cloud centroid with the GT updated; GT pixel-point pairs by
mutual 3D nearest neighbours within ``matching_radius_3d`` (m) and ``matching_radius_2d`` (px).
With ``inputs="paper"`` (``model.inputs``, :mod:`mincd_bench.models.inputs`) the image is RGB +
normals (6 channels, normals from ``data.image_normals``) and the point features 1 + RGB + normals
(the augmentation's rotation turns the normals too).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np
import torch
from scipy.spatial import cKDTree
from torch.utils.data import Dataset

from mincd_bench.data.batch import Batch, PairSample, collate
from mincd_bench.data.io import nearest_rigid, read_color, read_depth, read_gray, resize_depth
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import (
    apply_transform,
    depth_to_points,
    make_transform,
    project,
    scale_intrinsics,
)
from mincd_bench.geometry.pixel_point_pairs import is_gt_pair
from mincd_bench.processes import loader_threads


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: unit ``axis (3,)``, ``angle`` rad -> ``(3, 3)``."""
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def random_small_transform(
    rng: np.random.Generator, center: np.ndarray, max_angle: float, translation_std: float
) -> np.ndarray:
    """``(4, 4)``: rotation by ``U(-max_angle, max_angle)`` about a random axis through ``center``,
    then a translation ``N(0, translation_std^2)`` per axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis) + 1e-12
    rot = axis_angle_matrix(axis, rng.uniform(-max_angle, max_angle))
    trans = center - rot @ center + rng.normal(0.0, translation_std, size=3)
    return make_transform(rot, trans)


def nearest_neighbor(
    data: np.ndarray, queries: np.ndarray, workers: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """``cKDTree(data).query(queries, k=1)``: distances ``(Nq,)`` and indices ``(Nq,)``, ties
    included, for about half its build time. An unbalanced tree (sliding midpoint) answers every
    query whose nearest point is unique (any exact search finds that one, at the same computed
    distance); the queries with two points at exactly the nearest distance, whose answer depends
    on the tree's layout, are answered by the balanced tree, as before."""
    dist, idx = cKDTree(data, balanced_tree=False).query(queries, k=2, workers=workers)
    dist, idx = dist.reshape(-1, 2), idx.reshape(-1, 2)
    nearest_d, nearest_i = dist[:, 0].copy(), idx[:, 0].copy()
    tied = np.flatnonzero(dist[:, 0] == dist[:, 1])
    if len(tied):
        nearest_d[tied], nearest_i[tied] = cKDTree(data).query(queries[tied], k=1, workers=workers)
    return nearest_d, nearest_i


def gt_correspondences(
    depth: np.ndarray,
    intrinsics: np.ndarray,
    points: np.ndarray,
    cloud_to_camera: np.ndarray,
    radius_3d: float,
    radius_2d: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Mutual 3D nearest neighbours between back-projected pixels and GT-transformed points.

    Args: depth ``(H, W)`` m; intrinsics ``(3, 3)``; points ``(N, 3)`` cloud frame; cloud_to_camera
    ``(4, 4)``. Returns ``(pixels (M, 2) int64 (u, v), point_indices (M,) int64)``: the mutual pairs
    that pass the GT pair rule (:func:`mincd_bench.geometry.pixel_point_pairs.is_gt_pair`: 3D
    distance < ``radius_3d``, the point's projection within ``radius_2d`` px of the pixel, both
    depths positive).
    """
    img_points, img_pixels = depth_to_points(depth, intrinsics)
    empty = (np.zeros((0, 2), np.int64), np.zeros((0,), np.int64))
    if len(img_points) == 0 or len(points) == 0:
        return empty
    cam_points = apply_transform(points.astype(np.float64), cloud_to_camera.astype(np.float64))
    workers = loader_threads()
    d_pi, pix_of_point = nearest_neighbor(img_points, cam_points, workers)
    # mutual: the point nearest the pixel nearest each point is that point; only the pixels some
    # point chose are searched (each query's answer does not depend on the others)
    _, point_of_pix = cKDTree(cam_points).query(img_points[pix_of_point], k=1, workers=workers)
    idx = np.arange(len(points))
    mutual = point_of_pix == idx
    cand = np.flatnonzero(
        mutual & (d_pi < radius_3d)
    )  # the rule's 3D test first: only these are projected
    proj, z = project(cam_points[cand], intrinsics.astype(np.float64))
    d2 = np.linalg.norm(proj - img_pixels[pix_of_point[cand]], axis=1)
    sel = cand[
        is_gt_pair(d_pi[cand], d2, radius_3d, radius_2d, img_points[pix_of_point[cand], 2], z)
    ]
    return img_pixels[pix_of_point[sel]].astype(np.int64), sel.astype(np.int64)


class PairDataset(Dataset):
    """Pairs of a prepared dataset as :class:`PairSample`.

    Args:
        pairs: pair metadata (``mincd_bench.data.prepared.PairMeta``).
        data_cfg: the ``data`` section of the config (image_size, max_points, radii, augment).
        train: random point subset + augmentation (fresh every epoch); else a fixed subset per pair.
        seed: base seed of the fixed evaluation subsets.

    The decoded, resized frames (grey image, depth, intrinsics: the same every epoch) are kept in
    memory, up to ``frame_cache_bytes`` per dataset object (per loader worker; not pickled), so
    later epochs skip the PNG decoding.
    ``inputs``: ``matr`` or ``paper`` (the model's inputs,
    :func:`mincd_bench.models.inputs.inputs_of`).
    """

    frame_cache_bytes = (
        128 * 2**20
    )  # 128 MiB: the cpu profile's frames of ~1300 pairs, the paper's of ~85

    def __init__(
        self,
        pairs: Sequence[Any],
        data_cfg,
        train: bool = False,
        seed: int = 0,
        inputs: str = "matr",
    ):
        self.pairs = list(pairs)
        self.cfg = data_cfg
        self.train = train
        self.seed = seed
        self.inputs = inputs
        self._frames: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._colors: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._frame_bytes = 0

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_frames"], state["_colors"], state["_frame_bytes"] = {}, {}, 0
        return state

    def __len__(self) -> int:
        return len(self.pairs)

    def _rng(self, index: int) -> np.random.Generator:
        if (
            self.train
        ):  # drawn from torch's RNG: seeded by Lightning, advances per epoch and per worker
            return np.random.default_rng([int(torch.randint(0, 2**62, (1,))), index])
        # keyed by the pair, not its position: a pair is the same whichever test set it is in
        return np.random.default_rng([self.seed, zlib.crc32(self.pairs[index].pair_id.encode())])

    def load_cloud(self, index: int) -> np.ndarray:
        """Fragment points ``(N, 3)`` float32, checked."""
        meta = self.pairs[index]
        try:
            points = np.load(meta.cloud_file)
        except (OSError, ValueError) as err:
            raise InputError(
                meta.cloud_file, f"expected a .npy array of fragment points ({err})"
            ) from err
        if points.ndim != 2 or points.shape[1] != 3 or not np.issubdtype(points.dtype, np.floating):
            raise InputError(
                meta.cloud_file,
                f"expected float points of shape (N, 3), found {points.dtype} {points.shape}",
            )
        if len(points) == 0:
            raise InputError(meta.cloud_file, "expected a non-empty fragment, found 0 points")
        return points.astype(np.float32)

    def load_point_attributes(self, index: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(colours (n, 3) uint8, normals (n, 3) float32)`` of pair ``index``'s ``n`` points
        (prepared format 2), checked."""
        meta = self.pairs[index]
        out = []
        for path, what in (
            (meta.cloud_color_file, "uint8 RGB"),
            (meta.cloud_normal_file, "float unit normals"),
        ):
            if path is None:
                raise InputError(
                    meta.cloud_file,
                    f"expected point colours and normals beside it (prepared format 2+) "
                    f"for model.inputs=paper, found a pair of format {meta.format_version}; "
                    "rerun `mincd-bench data prepare` into its folder",
                )
            try:
                values = np.load(path)
            except (OSError, ValueError) as err:
                raise InputError(
                    path, f"expected a .npy array of {what} per point ({err})"
                ) from err
            if values.shape != (n, 3):
                raise InputError(
                    path,
                    f"expected {what} of shape ({n}, 3) (one per point of {meta.cloud_file.name}), "
                    f"found {values.shape}",
                )
            out.append(values)
        return out[0].astype(np.uint8), out[1].astype(np.float32)

    def image_normals(
        self, index: int, depth: np.ndarray, intrinsics: np.ndarray
    ) -> np.ndarray | None:
        """``(H, W, 3)`` camera-frame normals of pair ``index``'s image at ``image_size`` from
        ``data.image_normals`` (None for ``none``)."""
        from mincd_bench.data.normals import depth_normals, read_normal_map, resize_normals

        source = str(self.cfg.get("image_normals") or "depth")
        if source == "none":
            return None
        if source == "depth":
            return depth_normals(depth, intrinsics)
        meta = self.pairs[index]
        if meta.image_normal_file is None:
            from mincd_bench.data.normals import normal_map_path

            raise InputError(
                normal_map_path(meta.image_file),
                f"expected a normal map for data.image_normals={source} "
                "(frame-XXXXXX.normal.png beside the frame when it was "
                "prepared, docs/inputs.md), found none in the metadata",
            )
        normals = read_normal_map(meta.image_normal_file)
        return resize_normals(normals, depth.shape)

    def paper_frames(self, index: int) -> tuple[np.ndarray, np.ndarray | None]:
        """``(rgb (H, W, 3) uint8, image normals (H, W, 3) or None)`` at ``image_size``, cached as
        :meth:`frames`."""
        cached = self._colors.get(index)
        if cached is None:
            gray, depth, intrinsics = self.frames(index)
            rgb = read_color(self.pairs[index].image_file)
            if rgb.shape[:2] != gray.shape:
                rgb = cv2.resize(rgb, gray.shape[::-1], interpolation=cv2.INTER_AREA)
            cached = (rgb, self.image_normals(index, depth, intrinsics))
            nbytes = sum(a.nbytes for a in cached if a is not None)
            if self._frame_bytes + nbytes <= self.frame_cache_bytes:
                self._colors[index] = cached
                self._frame_bytes += nbytes
        return tuple(None if a is None else a.copy() for a in cached)

    def __getitem__(self, index: int) -> PairSample:
        return self.sample(index, self._rng(index))

    def frames(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(gray (H, W) uint8, depth (H, W) float32 m, intrinsics (3, 3) float64)`` of pair
        ``index`` at ``image_size``: read and resized once, then copies of the cached arrays."""
        cached = self._frames.get(index)
        if cached is None:
            meta = self.pairs[index]
            height, width = self.cfg.image_size
            gray = read_gray(meta.image_file)
            depth = read_depth(meta.depth_file, max_depth=float(self.cfg.max_depth))
            if gray.shape != depth.shape:
                raise InputError(
                    meta.depth_file,
                    f"expected the size of {meta.image_file} {gray.shape[::-1]} (w, h), "
                    f"found {depth.shape[::-1]}",
                )
            h0, w0 = gray.shape
            intrinsics = scale_intrinsics(
                np.asarray(meta.intrinsics, np.float64), width / w0, height / h0
            )
            if (h0, w0) != (height, width):
                gray = cv2.resize(gray, (width, height), interpolation=cv2.INTER_AREA)
                depth = resize_depth(depth, (height, width))
            cached = (gray, depth, intrinsics)
            nbytes = sum(a.nbytes for a in cached)
            if self._frame_bytes + nbytes <= self.frame_cache_bytes:
                self._frames[index] = cached
                self._frame_bytes += nbytes
        return tuple(a.copy() for a in cached)

    def sample(self, index: int, rng: np.random.Generator) -> PairSample:
        """Pair ``index`` with its random point subset (and, for train, augmentation) drawn from
        ``rng``."""
        meta = self.pairs[index]
        gray, depth, intrinsics = self.frames(index)
        points = self.load_cloud(index)
        paper = self.inputs == "paper"
        if paper:
            colors, normals = self.load_point_attributes(index, len(points))
        if self.cfg.max_points and len(points) > self.cfg.max_points:
            keep = rng.choice(len(points), self.cfg.max_points, replace=False)
            points = points[keep]
            if paper:
                colors, normals = colors[keep], normals[keep]
        transform = nearest_rigid(np.asarray(meta.cloud_to_camera, np.float64))
        if self.train:
            aug = self.cfg.augment
            moved = random_small_transform(
                rng, points.mean(0).astype(np.float64), aug.rotation, aug.translation_std
            )
            points = apply_transform(points.astype(np.float64), moved)
            if paper:
                normals = (normals.astype(np.float64) @ moved[:3, :3].T).astype(np.float32)
            transform = transform @ np.linalg.inv(moved)
            points = (points + rng.uniform(-aug.jitter, aug.jitter, points.shape)).astype(
                np.float32
            )

        corr_pixels, corr_indices = gt_correspondences(
            depth,
            intrinsics,
            points,
            transform,
            self.cfg.matching_radius_3d,
            self.cfg.matching_radius_2d,
        )
        if paper:
            from mincd_bench.data.inputs import paper_image, paper_point_feats

            rgb, image_normals = self.paper_frames(index)
            image = torch.from_numpy(paper_image(rgb, gray, image_normals))
            feats = torch.from_numpy(paper_point_feats(colors, normals))
        else:
            grey = gray.astype(np.float32) / 255.0
            grey -= grey.mean()
            image, feats = torch.from_numpy(grey)[None], torch.ones(len(points), 1)
        return PairSample(
            image=image,
            image_u8=torch.from_numpy(gray),
            depth=torch.from_numpy(depth),
            points=torch.from_numpy(points.astype(np.float32)),
            feats=feats,
            intrinsics=torch.from_numpy(intrinsics.astype(np.float32)),
            cloud_to_camera=torch.from_numpy(transform.astype(np.float32)),
            corr_pixels=torch.from_numpy(corr_pixels),
            corr_indices=torch.from_numpy(corr_indices),
            scene=meta.scene,
            dataset=meta.dataset,
            pair_id=meta.pair_id,
            overlap=float(meta.overlap),
        )


class Collate:
    """Picklable collate: applies the model's per-sample preprocessing (in the worker), then
    stacks."""

    def __init__(self, sample_transform: Callable[[PairSample], PairSample] | None = None):
        self.sample_transform = sample_transform

    def __call__(self, samples: list[PairSample]) -> Batch:
        if self.sample_transform is not None:
            samples = [self.sample_transform(s) for s in samples]
        return collate(samples)
