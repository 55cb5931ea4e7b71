"""``data prepare``: raw RGB-D sequences -> image/fragment pairs in the prepared layout.

Protocol (2D3D-MATR, DESIGN section 4), with the choices this implementation makes:

- **Fragments**: ``fragment_frames`` (25) consecutive frames of one sequence, starting every
  ``fragment_stride`` frames (default = ``fragment_frames``: non-overlapping, as the release);
  incomplete tail frames are dropped, except that a sequence shorter than ``fragment_frames``
  makes one shorter fragment (e.g. the one-frame sequences of a pose-less RGB-D folder).
- **Fusion** (chosen: back-projection + voxel centroids, no TSDF): every valid depth pixel of every
  frame is back-projected with its intrinsics, moved into the fragment's *first* camera frame
  with ``inv(camera_to_world[first]) @ camera_to_world[i]``, and the points are reduced to the
  centroid of each ``voxel``-sized cell (default 0.01 m; 0 keeps every point). Memory is bounded
  by reducing frame by frame, then merging exactly (sums and counts per cell).
- **Colours** are fused with the points: each valid depth pixel carries its RGB (the same validity
  mask as the depth; a colour of another size than the depth is resized to it, a separate colour
  camera registered first), and a cell's colour is the mean of its pixels' colours.
- **Normals**: open3d ``estimate_normals`` on the fused cloud with a hybrid search
  (``NORMAL_RADIUS_VOXELS`` x ``voxel`` radius, at most ``NORMAL_MAX_NN`` neighbours; voxel 0 uses
  ``NORMAL_VOXEL_FALLBACK``), oriented towards the fragment's first camera (the cloud frame's
  origin).
- **Checks**: every frame passes ``data check``'s per-frame checks (pose rigid, colour and depth
  readable and of one size, intrinsics sane) before it is fused; the first failure stops prepare.
- **Image**: one per fragment, frame ``image_offset`` of it (``middle`` = index N // 2, default,
  so the GT is not the identity; ``first``; or an integer index).
  ``cloud_to_camera = inv(camera_to_world[image]) @ camera_to_world[first]``.
- **Poses**: every raw ``camera_to_world`` is projected onto SE(3) before use, and so is the
  composed ``cloud_to_camera`` written as ``cloud_to_image`` (rigid to ~1e-15): raw poses pass the
  reader's check up to 1e-3 off SO(3), but two of them composed can exceed it, and a prepared
  folder must pass its own ``data check``.
- **Overlap**: share of fragment points visible in the image by the depth-consistent rule of
  :mod:`mincd_bench.geometry.visibility` (z > 0, nearest pixel inside the image on valid depth,
  ``|z - depth| < depth_tolerance``, 0.05 m). Pairs with overlap >= ``overlap_threshold`` are kept
  (default: ``overlap_threshold`` of ``SRC/dataset.json`` if it has one, else the format's: 0.5
  for 7-Scenes, 0.3 for RGB-D V2).
- **Splits**: a sequence's split as its reader gives it (``split_by_index`` cuts every sequence,
  first part train, rest test); of each train sequence, fragment number k (0-based, before the
  overlap filter) with ``k % val_every == val_every - 1`` goes to ``val`` (0 = no val). With a
  stride smaller than the fragment, val fragments share frames with their train neighbours.
- **Files**: ``DST/data/<scene>/<seq>/`` holds the image (hard link, or copy, of the source file;
  registered to the depth camera first when the frame has ``color_intrinsics``), the depth
  (hard link when it is already mm uint16 with 0/65535 invalid and 6 m range, else rewritten so),
  a precomputed image normal map ``frame-<id>.normal.png`` beside the colour frame when there is one
  (hard link; layout in :mod:`mincd_bench.data.normals`), ``cloud-<first frame>.npy`` (float32
  (N, 3)), ``cloud-<first frame>.color.npy`` (uint8 (N, 3) RGB) and
  ``cloud-<first frame>.normal.npy`` (float32 (N, 3) unit normals in the cloud frame), row for row;
  ``DST/data/<scene>/camera-intrinsics.txt``; ``DST/metadata/{train,val,test}.pkl`` (2D3D-MATR
  keys + ours) and ``DST/summary.json``.
- **Resumable**: every fragment's outcome (kept or not) is recorded atomically in
  ``DST/index/<scene>/<seq>/<first frame>.json`` after its files are in place; a rerun skips
  recorded fragments (redoing one whose files have gone missing). The metadata and summary are
  rebuilt from the records at the end, and also when an error stops the run, so every finished
  pair stays usable. ``DST/prepare.json`` holds the parameters; a rerun with other parameters
  into the same DST is refused.
- **Format**: ``PREPARED_FORMAT`` (3: point colours and normals, the normals from up to 128
  neighbours) is in ``DST/prepare.json`` (``format_version``) and in every metadata entry; a folder
  of an older format is read by MATR's inputs alone, and a rerun of ``data prepare`` into it
  upgrades it in place: format 1 (points only) prepares every fragment again (the same points, now
  with colours and normals); format 2 (normals from 16 neighbours) estimates the normals again from
  each stored cloud (:func:`_upgrade_normals`), points and colours untouched.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mincd_bench.atomic import atomic_write_bytes
from mincd_bench.data.check import check_frame
from mincd_bench.data.frames import Frame, RawSequence
from mincd_bench.data.io import nearest_rigid, read_color
from mincd_bench.data.readers import Format, read_raw
from mincd_bench.data.summary import PrepareProvenance, PrepareSummary, Stats
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, depth_to_points, inverse_transform
from mincd_bench.geometry.visibility import visible_mask

SPLITS = ("train", "val", "test")
# 1: points only; 2: + point colours and normals (cloud-*.color.npy, cloud-*.normal.npy);
# 3: the normals with up to NORMAL_MAX_NN = 128 neighbours (2 had 16)
PREPARED_FORMAT = 3
# normal estimation radius in voxels (as KPConv's 2.5; 2 cm voxels: 5 cm, ~20 cells of a plane)
NORMAL_RADIUS_VOXELS = 2.5
# at most this many neighbours within the radius (accuracy against 16 and 64: docs/inputs.md)
NORMAL_MAX_NN = 128
NORMAL_VOXEL_FALLBACK = 0.01  # m: the nominal voxel of a cloud kept unreduced (voxel 0)
CLOUD_FILES = ("cloud_file", "cloud_color_file", "cloud_normal_file")
RELEASE_DEPTH_INVALID = {0, 65535}
RELEASE_MAX_DEPTH = 6.0


@dataclass(frozen=True)
class PrepareOptions:
    """Parameters of ``data prepare`` (see the module docstring). ``None`` = the format's
    default."""

    fragment_frames: int = 25
    fragment_stride: int | None = None
    image_offset: str = "middle"
    overlap_threshold: float | None = None
    voxel: float = 0.01
    depth_tolerance: float = 0.05
    split_by_index: float | None = None
    val_every: int = 10
    format: str = "auto"

    def validated(self) -> PrepareOptions:
        if self.fragment_frames < 1:
            raise InputError(
                "--fragment-frames", f"expected an integer >= 1, found {self.fragment_frames}"
            )
        if self.fragment_stride is not None and self.fragment_stride < 1:
            raise InputError(
                "--fragment-stride", f"expected an integer >= 1, found {self.fragment_stride}"
            )
        if self.overlap_threshold is not None and not 0.0 <= self.overlap_threshold <= 1.0:
            raise InputError(
                "--overlap-threshold", f"expected a share in [0, 1], found {self.overlap_threshold}"
            )
        if self.voxel < 0:
            raise InputError("--voxel", f"expected a cell size >= 0 m, found {self.voxel}")
        if self.depth_tolerance <= 0:
            raise InputError(
                "--depth-tolerance", f"expected a tolerance > 0 m, found {self.depth_tolerance}"
            )
        if self.val_every < 0:
            raise InputError("--val-every", f"expected an integer >= 0, found {self.val_every}")
        if self.split_by_index is not None and not 0.0 < self.split_by_index < 1.0:
            raise InputError(
                "--split-by-index", f"expected a fraction in (0, 1), found {self.split_by_index}"
            )
        image_index(self.image_offset, self.fragment_frames)
        return self


# ----------------------------------------------------------------------------- geometry


def fragment_starts(num_frames: int, size: int, stride: int) -> list[int]:
    """Start indices of the fragments of a sequence of ``num_frames`` frames (see module doc)."""
    if num_frames <= 0:
        return []
    if num_frames < size:
        return [0]
    return list(range(0, num_frames - size + 1, stride))


def image_index(offset: str | int, size: int) -> int:
    """Index of the image frame inside a fragment of ``size`` frames (``middle`` = size // 2)."""
    text = str(offset).strip().lower()
    if text == "middle":
        return size // 2
    if text == "first":
        return 0
    try:
        index = int(text)
    except ValueError:
        raise InputError(
            "--image-offset", f"expected middle, first or a frame index, found {offset!r}"
        ) from None
    if not 0 <= index < size:
        raise InputError(
            "--image-offset",
            f"expected an index in [0, {size - 1}] (fragment of {size} frames), found {index}",
        )
    return index


def factorize(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(inverse, unique)`` of integer ``keys`` with the unique values in order of first appearance
    (what ``pandas.factorize`` returns), so voxel centroids keep the order of their first point."""
    unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.ravel()], unique[order]


class VoxelCentroids:
    """Exact voxel-centroid reduction of points added in chunks (memory ~ occupied cells).

    ``voxel <= 0`` keeps every point. Cells are ``floor(p / voxel)``; the result is the mean of
    the points of each cell, in order of first appearance (deterministic for the same input).
    Points may carry extra columns (colours), averaged per cell the same way (:meth:`extras`).
    """

    _BITS = 21
    _OFFSET = 1 << 20

    def __init__(self, voxel: float):
        self.voxel = float(voxel)
        self._keys: list[np.ndarray] = []
        self._sums: list[np.ndarray] = []
        self._counts: list[np.ndarray] = []

    def _reduce(self, keys, sums, counts):
        inverse, unique = factorize(keys)
        out = np.stack(
            [
                np.bincount(inverse, weights=sums[:, j], minlength=len(unique))
                for j in range(sums.shape[1])
            ],
            axis=1,
        )
        return unique, out, np.bincount(inverse, weights=counts, minlength=len(unique))

    def add(
        self, points: np.ndarray, where: str = "fragment", extra: np.ndarray | None = None
    ) -> None:
        """Adds ``(M, 3)`` points (metres, float64), with ``extra (M, E)`` columns (the same E every
        call)."""
        if len(points) == 0:
            return
        rows = (
            points
            if extra is None
            else np.concatenate([points, np.asarray(extra, np.float64)], axis=1)
        )
        if self.voxel <= 0:
            self._sums.append(rows)
            return
        cells = np.floor(points / self.voxel).astype(np.int64)
        if np.abs(cells).max() >= self._OFFSET:
            raise InputError(
                where,
                f"expected points within {self._OFFSET * self.voxel:.0f} m of the first camera "
                f"(voxel {self.voxel} m), found {np.abs(points).max():.3g} m; check the poses",
            )
        cells += self._OFFSET
        keys = (cells[:, 0] << (2 * self._BITS)) | (cells[:, 1] << self._BITS) | cells[:, 2]
        keys, sums, counts = self._reduce(keys, rows, np.ones(len(points)))
        self._keys.append(keys)
        self._sums.append(sums)
        self._counts.append(counts)

    def _means(self) -> np.ndarray:
        if not self._sums:
            return np.zeros((0, 3), np.float64)
        if self.voxel <= 0:
            return np.concatenate(self._sums)
        keys, sums, counts = self._reduce(
            np.concatenate(self._keys), np.concatenate(self._sums), np.concatenate(self._counts)
        )
        return sums / counts[:, None]

    def result(self) -> np.ndarray:
        """``(K, 3)`` float32 centroids (or every point when ``voxel <= 0``)."""
        return self._means()[:, :3].astype(np.float32)

    def extras(self) -> tuple[np.ndarray, np.ndarray]:
        """``(centroids (K, 3) float32, mean extra columns (K, E) float64)`` of the same cells."""
        means = self._means()
        return means[:, :3].astype(np.float32), means[:, 3:]


def fuse_fragment(
    depths: list[np.ndarray],
    intrinsics: list[np.ndarray],
    frame_to_first: list[np.ndarray],
    voxel: float,
    where: str = "fragment",
    colors: list[np.ndarray] | None = None,
):
    """Depth maps ``(H, W)`` m of a fragment -> ``(K, 3)`` float32 cloud in the first camera's
    frame.

    Args:
        intrinsics: ``(3, 3)`` per frame; frame_to_first: ``(4, 4)`` camera i -> first camera.
        voxel: cell size (m) of the centroid reduction; 0 keeps every point.
        colors: ``(H, W, 3)`` uint8 RGB per frame, at its depth's size: then returns
            ``(cloud, colours (K, 3) uint8)``, each cell's colour the mean of its valid pixels'.
    """
    acc = VoxelCentroids(voxel)
    for i, (depth, k, transform) in enumerate(
        zip(depths, intrinsics, frame_to_first, strict=False)
    ):
        points, pixels = depth_to_points(depth, k)
        extra = None if colors is None else colors[i][pixels[:, 1], pixels[:, 0]]
        acc.add(apply_transform(points, transform), where, extra)
    if colors is None:
        return acc.result()
    cloud, mean_colors = acc.extras()
    if len(cloud) == 0:
        mean_colors = np.zeros((0, 3))
    return cloud, np.clip(np.round(mean_colors), 0, 255).astype(np.uint8)


def estimate_normals(
    points: np.ndarray, voxel: float, camera: np.ndarray | None = None
) -> np.ndarray:
    """Unit normals ``(N, 3)`` float32 of a cloud ``(N, 3)``: open3d ``estimate_normals`` (PCA of a
    hybrid neighbourhood: radius ``NORMAL_RADIUS_VOXELS * voxel``, at most ``NORMAL_MAX_NN``), each
    turned to face ``camera`` (default the origin: the fragment's first camera)."""
    import open3d as o3d

    if len(points) == 0:
        return np.zeros((0, 3), np.float32)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    radius = NORMAL_RADIUS_VOXELS * (voxel if voxel > 0 else NORMAL_VOXEL_FALLBACK)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=NORMAL_MAX_NN))
    pcd.orient_normals_towards_camera_location(
        np.zeros(3) if camera is None else np.asarray(camera, np.float64)
    )
    normals = np.asarray(pcd.normals, np.float64)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(norm > 0, norm, 1.0)).astype(np.float32)


def fragment_overlap(
    points: np.ndarray,
    cloud_to_camera: np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    tolerance: float = 0.05,
) -> float:
    """Share of fragment points visible in the image with consistent depth (see
    :func:`visible_mask`)."""
    if len(points) == 0:
        return 0.0
    return float(visible_mask(points, cloud_to_camera, depth, intrinsics, tolerance).mean())


# ----------------------------------------------------------------------------- files


def _atomic_link(src: Path, dst: Path) -> None:
    """Hard-links ``src`` to ``dst`` (a copy across file systems), atomically; keeps an existing
    dst."""
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.parent / f".{dst.name}.{os.getpid()}.tmp"
    tmp.unlink(missing_ok=True)
    try:
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _encode_png(image: np.ndarray, where: Path) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise InputError(where, "could not encode the image as PNG")
    return buf.tobytes()


def _npy_bytes(array: np.ndarray) -> bytes:
    import io as _io

    buf = _io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _is_release_depth(frame: Frame) -> bool:
    return (
        float(frame.depth_scale) == 1000.0
        and set(frame.depth_invalid) <= RELEASE_DEPTH_INVALID
        and float(frame.max_depth) == RELEASE_MAX_DEPTH
    )


# ----------------------------------------------------------------------------- prepare


class _DepthCache:
    """Depth maps of the frames of the current window (bounded: evicts frames behind it), each
    frame checked as ``data check`` does (:func:`~mincd_bench.data.check.check_frame`) when read:
    a depth of another size than its colour, or bad intrinsics, is an error, never fused."""

    def __init__(self):
        self._maps: dict[Path, np.ndarray] = {}
        self._colors: dict[Path, np.ndarray] = {}

    def get(self, frame: Frame) -> np.ndarray:
        if frame.depth_file not in self._maps:
            self._maps[frame.depth_file] = check_frame(frame)
        return self._maps[frame.depth_file]

    def color(self, frame: Frame) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB of the frame at its depth's size (registered to the depth camera
        first when the frame has ``color_intrinsics``)."""
        if frame.color_file not in self._colors:
            depth = self.get(frame)
            rgb = read_color(frame.color_file)
            if frame.color_intrinsics is not None:
                from mincd_bench.data.scannet import register_color_to_depth

                rgb = register_color_to_depth(
                    rgb, frame.color_intrinsics, frame.intrinsics, depth.shape
                )
            elif rgb.shape[:2] != depth.shape:
                rgb = cv2.resize(rgb, depth.shape[::-1], interpolation=cv2.INTER_AREA)
            self._colors[frame.color_file] = rgb
        return self._colors[frame.color_file]

    def keep(self, frames: list[Frame]) -> None:
        wanted = {f.depth_file for f in frames}
        for key in [k for k in self._maps if k not in wanted]:
            del self._maps[key]
        colors = {f.color_file for f in frames}
        for key in [k for k in self._colors if k not in colors]:
            del self._colors[key]


def _record_path(dst: Path, seq: RawSequence, first: Frame) -> Path:
    return dst / "index" / seq.scene / seq.name / f"{first.frame_id}.json"


def _image_file(dst: Path, seq: RawSequence, frame: Frame, depth: np.ndarray) -> str:
    """Puts the pair's image under DST/data; returns its path relative to DST/data."""
    rel_dir = Path(seq.scene) / seq.name
    if frame.color_intrinsics is not None:
        from mincd_bench.data.scannet import register_color_to_depth

        rel = rel_dir / f"frame-{frame.frame_id}.color.png"
        if not (dst / "data" / rel).exists():
            rgb = register_color_to_depth(
                read_color(frame.color_file), frame.color_intrinsics, frame.intrinsics, depth.shape
            )
            atomic_write_bytes(
                dst / "data" / rel,
                _encode_png(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), frame.color_file),
            )
        return str(rel)
    rel = rel_dir / f"frame-{frame.frame_id}.color{frame.color_file.suffix.lower()}"
    _atomic_link(frame.color_file, dst / "data" / rel)
    return str(rel)


def _normal_map_file(dst: Path, seq: RawSequence, frame: Frame) -> str | None:
    """Links a precomputed image normal map beside the colour frame (``frame-<id>.normal.png``,
    :mod:`mincd_bench.data.normals`) into DST/data; its path relative to DST/data, None without
    one."""
    from mincd_bench.data.normals import normal_map_path

    source = normal_map_path(frame.color_file)
    if not source.is_file():
        return None
    rel = Path(seq.scene) / seq.name / source.name
    _atomic_link(source, dst / "data" / rel)
    return str(rel)


def _depth_file(dst: Path, seq: RawSequence, frame: Frame, depth: np.ndarray) -> str:
    rel = Path(seq.scene) / seq.name / f"frame-{frame.frame_id}.depth.png"
    target = dst / "data" / rel
    if _is_release_depth(frame):
        _atomic_link(frame.depth_file, target)
    elif not target.exists():
        mm = np.clip(np.round(depth * 1000.0), 0, 65534).astype(np.uint16)
        atomic_write_bytes(target, _encode_png(mm, frame.depth_file))
    return str(rel)


def _prepare_fragment(
    dst: Path,
    seq: RawSequence,
    frames: list[Frame],
    img_idx: int,
    split: str,
    start: int,
    opts: PrepareOptions,
    threshold: float,
    depths: _DepthCache,
) -> dict:
    first, image = frames[0], frames[img_idx]
    where = f"{first.depth_file.parent} frames {first.frame_id}..{frames[-1].frame_id}"
    poses = [nearest_rigid(f.camera_to_world) for f in frames]  # raw poses are only nearly rigid
    world_to_first = inverse_transform(poses[0])
    maps = [depths.get(f) for f in frames]
    cloud, colors = fuse_fragment(
        maps,
        [f.intrinsics for f in frames],
        [world_to_first @ p for p in poses],
        opts.voxel,
        where,
        colors=[depths.color(f) for f in frames],
    )
    if len(cloud) == 0:
        raise InputError(
            where,
            "expected valid depth in the fragment's frames, found an empty fragment (no depth)",
        )
    cloud_to_camera = nearest_rigid(inverse_transform(poses[img_idx]) @ poses[0])
    image_depth = maps[img_idx]
    overlap = fragment_overlap(
        cloud, cloud_to_camera, image_depth, image.intrinsics, opts.depth_tolerance
    )
    record: dict[str, Any] = {
        "scene": seq.scene,
        "seq_name": seq.name,
        "split": split,
        "start": start,
        "dataset": seq.dataset,
        "overlap": overlap,
        "num_points": int(len(cloud)),
        "kept": overlap >= threshold,
        "entry": None,
    }
    if record["kept"]:
        rel_cloud = Path(seq.scene) / seq.name / f"cloud-{first.frame_id}.npy"
        rel_color, rel_normal = (
            rel_cloud.with_suffix(".color.npy"),
            rel_cloud.with_suffix(".normal.npy"),
        )
        entry = {
            "image_file": _image_file(dst, seq, image, image_depth),
            "depth_file": _depth_file(dst, seq, image, image_depth),
            "cloud_file": str(rel_cloud),
            "cloud_color_file": str(rel_color),
            "cloud_normal_file": str(rel_normal),
            "format_version": PREPARED_FORMAT,
            "cloud_to_image": cloud_to_camera.tolist(),
            "overlap": overlap,
            "scene_name": seq.scene,
            "intrinsics": np.asarray(image.intrinsics, np.float64).tolist(),
            "dataset": seq.dataset,
            "pair_id": f"{seq.scene}/{seq.name}/{first.frame_id}",
            "frame_ids": [f.frame_id for f in frames],
            "image_frame": image.frame_id,
            "seq_name": seq.name,
        }
        normal_map = _normal_map_file(dst, seq, image)
        if normal_map is not None:
            entry["image_normal_file"] = normal_map
        atomic_write_bytes(dst / "data" / rel_color, _npy_bytes(colors))
        atomic_write_bytes(
            dst / "data" / rel_normal, _npy_bytes(estimate_normals(cloud, opts.voxel))
        )
        atomic_write_bytes(
            dst / "data" / rel_cloud, _npy_bytes(cloud)
        )  # last: _done looks for all three
        record["entry"] = entry
    return record


def _done(dst: Path, record_path: Path) -> bool:
    """True if the fragment's record exists and, when kept, its three files are in place."""
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError):
        return False
    entry = record.get("entry") or {}
    if record.get("kept") and entry.get("format_version", 1) < PREPARED_FORMAT:
        return False  # an older format: upgraded (_upgrade_normals) or prepared again
    return not record.get("kept") or all(
        (dst / "data" / entry.get(k, "")).is_file()
        for k in ("image_file", "depth_file", *CLOUD_FILES)
    )


def _upgrade_normals(dst: Path, record_path: Path, voxel: float) -> bool:
    """A kept fragment of format 2 whose files are all there: its normals estimated again from its
    stored cloud (:func:`estimate_normals`), its record moved to ``PREPARED_FORMAT``; True if done
    (False: not such a fragment, to be prepared in full)."""
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError):
        return False
    entry = record.get("entry") or {}
    if (
        not record.get("kept")
        or entry.get("format_version", 1) != 2
        or PREPARED_FORMAT != 3
        or not all(
            (dst / "data" / entry.get(k, "")).is_file()
            for k in ("image_file", "depth_file", *CLOUD_FILES)
        )
    ):
        return False
    cloud = np.load(dst / "data" / entry["cloud_file"])
    atomic_write_bytes(
        dst / "data" / entry["cloud_normal_file"], _npy_bytes(estimate_normals(cloud, voxel))
    )
    record["entry"] = {**entry, "format_version": PREPARED_FORMAT}
    atomic_write_bytes(record_path, json.dumps(record, sort_keys=True).encode())
    return True


def _records(dst: Path) -> list[dict]:
    out = []
    for path in sorted((dst / "index").glob("*/*/*.json")):
        try:
            out.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue  # an unreadable record is redone by the next run
    return out


def _entry_for_pickle(entry: dict) -> dict:
    e = dict(entry)
    e["cloud_to_image"] = np.asarray(e["cloud_to_image"], np.float64)
    e["intrinsics"] = np.asarray(e["intrinsics"], np.float64)
    return e


def write_metadata(dst: str | Path) -> dict[str, int]:
    """Rebuilds ``DST/metadata/{train,val,test}.pkl`` from the fragment records; returns pairs per
    split."""
    dst = Path(dst)
    by_split: dict[str, list[dict]] = {s: [] for s in SPLITS}
    for rec in sorted(_records(dst), key=lambda r: (r["scene"], r["seq_name"], r["start"])):
        entry = rec.get("entry")
        if not rec.get("kept") or not entry:
            continue
        if not all(
            (dst / "data" / entry[k]).is_file() for k in ("image_file", "depth_file", "cloud_file")
        ):
            continue
        if entry.get("format_version", 1) >= 2 and not all(
            (dst / "data" / entry[k]).is_file() for k in CLOUD_FILES
        ):
            continue
        by_split[rec["split"]].append(_entry_for_pickle(entry))
    for scene in sorted({e["scene_name"] for es in by_split.values() for e in es}):
        first = next(e for s in SPLITS for e in by_split[s] if e["scene_name"] == scene)
        target = dst / "data" / scene / "camera-intrinsics.txt"
        if not target.exists():
            text = (
                "\n".join(" ".join(f"{x:.10g}" for x in row) for row in first["intrinsics"]) + "\n"
            )
            atomic_write_bytes(target, text.encode())
    for split, entries in by_split.items():
        atomic_write_bytes(dst / "metadata" / f"{split}.pkl", pickle.dumps(entries, protocol=4))
    return {s: len(v) for s, v in by_split.items()}


def _stats(values: list[float]) -> Stats:
    if not values:
        return Stats(0)
    a = np.asarray(values, np.float64)
    return Stats(int(a.size), float(a.min()), float(np.median(a)), float(a.mean()), float(a.max()))


def build_summary(dst: Path, provenance: PrepareProvenance, complete: bool) -> PrepareSummary:
    """Summary of everything recorded in DST: pairs per scene and split, overlap stats,
    provenance."""
    records = _records(dst)
    scenes: dict[str, dict[str, dict[str, int]]] = {}
    for rec in records:
        cell = scenes.setdefault(rec["scene"], {}).setdefault(
            rec["split"], {"fragments": 0, "pairs": 0}
        )
        cell["fragments"] += 1
        cell["pairs"] += int(bool(rec.get("kept")))
    kept = [r["overlap"] for r in records if r.get("kept")]
    return PrepareSummary(
        dataset=provenance.dataset,
        synthetic=provenance.synthetic,
        complete=complete,
        pairs={s: sum(c.get(s, {}).get("pairs", 0) for c in scenes.values()) for s in SPLITS},
        fragments={
            s: sum(c.get(s, {}).get("fragments", 0) for c in scenes.values()) for s in SPLITS
        },
        scenes=scenes,
        overlap_kept=_stats(kept),
        overlap_all=_stats([r["overlap"] for r in records]),
        points_kept=_stats([r["num_points"] for r in records if r.get("kept")]),
        provenance=provenance,
        written=datetime.now(timezone.utc).isoformat(timespec="seconds"),
    )


def _params(src: Path, fmt: Format, opts: PrepareOptions, threshold: float, stride: int) -> dict:
    params = asdict(opts)
    params.update(
        source=str(src.resolve()),
        format=fmt.name,
        overlap_threshold=threshold,
        fragment_stride=stride,
        image_offset=str(opts.image_offset),
        format_version=PREPARED_FORMAT,
    )
    return params


def _check_params(dst: Path, params: dict) -> bool:
    """Refuses a rerun into ``dst`` with other parameters; writes ``prepare.json`` for a new folder.
    True: ``dst`` is of an older prepared format, upgraded by this run (its ``prepare.json`` is
    rewritten once the run completes, so that a run cut short leaves it naming the older format)."""
    path = dst / "prepare.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            raise InputError(
                path, "expected the parameters of the earlier run (JSON); delete DST to start over"
            ) from None
        older = (
            old.get("format_version", 1) < PREPARED_FORMAT
        )  # upgraded in place: same pairs, more per point
        diff = [
            f"{k} {old.get(k)!r} -> {v!r}"
            for k, v in params.items()
            if old.get(k) != v and not (older and k == "format_version")
        ]
        if diff:
            raise InputError(
                path,
                f"expected the parameters of the earlier run into this folder, found "
                f"{'; '.join(diff)} (use another --out or delete it)",
            )
        return older
    elif (dst / "metadata").exists() and not (dst / "index").exists():
        raise InputError(
            dst,
            "expected an empty folder or one written by data prepare, found prepared data "
            "from elsewhere (e.g. the 2D3D-MATR release); use another --out",
        )
    else:
        atomic_write_bytes(path, json.dumps(params, indent=2, sort_keys=True).encode())
    return False


def prepare_dataset(
    src: str | Path,
    dst: str | Path,
    opts: PrepareOptions = PrepareOptions(),
    scenes: list[str] | None = None,
    progress: bool = False,
    reader_options: dict | None = None,
    on_summary: Callable[[PrepareSummary], None] | None = None,
    sequences: list[str] | None = None,
) -> PrepareSummary:
    """Prepares pairs from the raw dataset ``src`` into ``dst`` (see the module docstring).

    ``DST/summary.json`` is a :class:`~mincd_bench.data.summary.PrepareSummary`: ``dataset`` and
    ``synthetic`` (from ``SRC/dataset.json``), ``complete``, pairs / fragments per split and per
    scene, overlap and point-count stats, and the provenance (source, format, parameters).

    Args:
        scenes: only these scenes (unknown -> InputError listing the present ones).
        progress: show a rich progress bar.
        reader_options: format-specific reader keywords (passed when the reader takes them).
        sequences: only these ``scene/seq-XX`` (7-Scenes layout; the metadata holds every pair
            prepared so far into DST, so preparing the rest later completes it).
    Returns:
        the summary (also written to ``DST/summary.json``), written even when an error stops the
        run (``"complete": false``) before the error is re-raised.
    """
    from mincd_bench.data.sevenscenes import dataset_info

    opts = opts.validated()
    src, dst = Path(src), Path(dst)
    only = {} if sequences is None else {"sequences": sorted(sequences)}
    fmt, sequences = read_raw(
        src,
        opts.format,
        scenes=scenes,
        split_by_index_fraction=opts.split_by_index,
        **(reader_options or {}),
        **only,
    )
    if only and not fmt.accepts("sequences"):
        raise InputError(
            src,
            f"expected a format that can read a subset of sequences (7scenes), found {fmt.name}",
        )
    if not sequences:
        raise InputError(src, "expected at least one sequence with frames, found none")
    info = dataset_info(src) if (src / "dataset.json").is_file() else {}
    threshold = next(
        float(t)
        for t in (
            opts.overlap_threshold,
            info.get("overlap_threshold"),
            fmt.defaults.get("overlap_threshold"),
            0.5,
        )
        if t is not None
    )
    stride = opts.fragment_stride or opts.fragment_frames
    params = _params(src, fmt, opts, threshold, stride)
    provenance = PrepareProvenance(
        source=str(src.resolve()),
        format=fmt.name,
        dataset=",".join(sorted({s.dataset for s in sequences})),
        synthetic=bool(info.get("synthetic", False)),
        source_info=info,
        parameters=params,
    )
    dst.mkdir(parents=True, exist_ok=True)
    upgrade = _check_params(dst, params)

    jobs = []
    for seq in sequences:
        size = min(opts.fragment_frames, len(seq.frames))
        img_idx = (
            image_index(opts.image_offset, opts.fragment_frames)
            if size == opts.fragment_frames
            else min(image_index(opts.image_offset, opts.fragment_frames), size - 1)
        )
        for k, start in enumerate(fragment_starts(len(seq.frames), opts.fragment_frames, stride)):
            split = seq.split
            if split == "train" and opts.val_every and k % opts.val_every == opts.val_every - 1:
                split = "val"
            jobs.append((seq, start, size, img_idx, split))

    complete = False
    try:
        _run_jobs(dst, jobs, opts, threshold, progress)
        complete = True
        if upgrade:
            atomic_write_bytes(
                dst / "prepare.json", json.dumps(params, indent=2, sort_keys=True).encode()
            )
    finally:
        write_metadata(dst)
        summary = build_summary(dst, provenance, complete)
        summary.write(dst)
        if on_summary is not None:
            on_summary(summary)
    return summary


def _prepare_sequence(dst: Path, jobs: list, opts: PrepareOptions, threshold: float) -> int:
    """Prepares the fragments ``jobs`` of one sequence (in order, sharing its depth maps); returns
    their count."""
    depths = _DepthCache()
    for seq, start, size, img_idx, split in jobs:
        if _orphaned():
            raise SystemExit(
                1
            )  # the prepare that started this worker is gone: nobody reads its results
        frames = seq.frames[start : start + size]
        path = _record_path(dst, seq, frames[0])
        if not _done(dst, path) and not _upgrade_normals(dst, path, opts.voxel):
            depths.keep(frames)
            record = _prepare_fragment(
                dst, seq, frames, img_idx, split, start, opts, threshold, depths
            )
            atomic_write_bytes(path, json.dumps(record, sort_keys=True).encode())
    return len(jobs)


_PARENT: int | None = None  # in a worker process: the pid of the prepare that started it


def _orphaned() -> bool:
    """In a worker: whether the process that started it has gone (killed), so the worker stops at
    the next fragment instead of preparing the rest of its sequence for nobody."""
    return _PARENT is not None and os.getppid() != _PARENT


def _worker_init() -> None:
    import cv2

    global _PARENT
    _PARENT = os.getppid()
    cv2.setNumThreads(1)


def _run_jobs(
    dst: Path,
    jobs: list,
    opts: PrepareOptions,
    threshold: float,
    progress: bool,
    workers: int | None = None,
) -> None:
    """Runs the fragment jobs, one sequence per task, in ``workers`` processes (default: every core,
    at most one per sequence); 1 runs them in this process. Each fragment's record is written when
    it is done, so an interrupted prepare resumes."""
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from mincd_bench.processes import one_thread_per_process

    by_seq: dict[tuple[str, str], list] = {}
    for job in jobs:
        by_seq.setdefault((job[0].scene, job[0].name), []).append(job)
    groups = list(by_seq.values())
    workers = max(1, min(workers or os.cpu_count() or 1, len(groups)))
    columns = (
        TextColumn("[bold]prepare[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task("fragments", total=len(jobs))
        if workers == 1:
            for group in groups:
                bar.update(task, description=f"{group[0][0].scene}/{group[0][0].name}")
                bar.advance(task, _prepare_sequence(dst, group, opts, threshold))
            return
        bar.update(task, description=f"{len(groups)} sequences, {workers} processes")
        with (
            one_thread_per_process(),
            ProcessPoolExecutor(
                workers, mp_context=get_context("spawn"), initializer=_worker_init
            ) as pool,
        ):
            futures = [
                pool.submit(_prepare_sequence, dst, group, opts, threshold) for group in groups
            ]
            try:
                for future in as_completed(futures):
                    bar.advance(task, future.result())
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
