"""A test run's per-pair correspondences, saved beside its record (``correspondences.npz``).

Everything the metrics of a pair are computed from is kept, so that ``mincd-bench rescore``
recomputes them with other RANSAC settings without running the model, and reproduces the record's
metrics exactly with the record's own settings: the correspondence points and pixels in the dtype
the test scored them in (float32 when that is lossless, else float64), the depth read at each match
pixel (IR), the fragment's mean and covariance (RMSE, :class:`~mincd_bench.metrics.registration.
FragmentMoments`), intrinsics, GT pose, PIR and, when the method predicts one itself, its pose. For
pictures (``mincd-bench figure``) each pair also keeps its grey image (at most ``THUMBNAIL_PX`` on
its long side, stored as a JPEG), the fine matching scores (float16) and an evenly strided sample
of the fragment (float16, ``PREVIEW_POINTS``) to project; the test-time pose is kept too (NaN where
it failed). On the ``cpu`` profile a pair takes about 12 kB.

The file is one ``np.savez_compressed`` of ragged arrays (one concatenation per field plus
offsets) and a JSON ``meta`` string; it loads with ``allow_pickle=False``.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mincd_bench.atomic import atomic_path
from mincd_bench.errors import InputError
from mincd_bench.metrics.registration import (
    FragmentMoments,
    PairMetrics,
    _np,
    pixel_depth,
    score_correspondences,
)

FILE_NAME = "correspondences.npz"
FORMAT = 1
THUMBNAIL_PX = 160
PREVIEW_POINTS = 1024
JPEG_QUALITY = 90  # the thumbnail is stored as a JPEG: for looking at, not for measuring


def compact(x) -> np.ndarray:
    """``x`` as float32 when that loses nothing (what the model emits), else float64."""
    a = _np(x)
    single = a.astype(np.float32)
    return single if np.array_equal(single.astype(np.float64), a, equal_nan=True) else a


def thumbnail(image_u8) -> np.ndarray:
    """The grey ``(H, W)`` uint8 image, shrunk (area) so that its long side is at most
    ``THUMBNAIL_PX``."""
    import cv2

    img = np.asarray(
        image_u8.cpu().numpy() if hasattr(image_u8, "cpu") else image_u8, dtype=np.uint8
    )
    h, w = img.shape
    scale = THUMBNAIL_PX / max(h, w)
    if scale >= 1:
        return img.copy()
    return cv2.resize(
        img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA
    )


def encode_image(image: np.ndarray) -> np.ndarray:
    """A grey uint8 image as JPEG bytes (``JPEG_QUALITY``), a uint8 array."""
    import cv2

    ok, buf = cv2.imencode(
        ".jpg",
        np.ascontiguousarray(image, dtype=np.uint8),
        [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY],
    )
    if not ok:
        raise ValueError("the thumbnail could not be encoded")
    return buf.reshape(-1)


def decode_image(buf: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """:func:`encode_image` undone; ValueError when the bytes are not a grey image of ``shape``."""
    import cv2

    image = cv2.imdecode(np.ascontiguousarray(buf, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if image is None or image.shape != tuple(int(v) for v in shape):
        raise ValueError(f"a thumbnail is not a {shape[0]}x{shape[1]} JPEG")
    return image


def preview(fragment) -> np.ndarray:
    """Up to ``PREVIEW_POINTS`` evenly strided fragment points, float16 (for drawing only)."""
    pts = _np(fragment).reshape(-1, 3)
    step = max(1, int(np.ceil(len(pts) / PREVIEW_POINTS)))
    return pts[::step].astype(np.float16)


@dataclass
class PairCorrespondences:
    """One test pair as scored. ``K`` matches; shapes as in DESIGN 3.

    Attributes:
        points ``(K, 3)`` cloud frame, pixels ``(K, 2)`` (u, v) at the image size, scores ``(K,)``
        (float16, drawing only), pixel_z ``(K,)`` depth (m) at each pixel's nearest pixel (0 =
            none);
        intrinsics ``(3, 3)``, cloud_to_camera ``(4, 4)`` GT; moments: the fragment's (RMSE);
        pir: patch inlier ratio (NaN without patches); own_pose: the method's own ``(4, 4)`` pose
        (e.g. a pose head; None = RANSAC-PnP scores the pair); estimate: the pose the test scored
        (NaN where it failed); image: the grey thumbnail; image_size ``(H, W)`` the pixels refer to;
        preview ``(P, 3)`` float16 fragment sample.
    """

    pair_id: str
    scene: str
    dataset: str
    points: np.ndarray
    pixels: np.ndarray
    scores: np.ndarray
    pixel_z: np.ndarray
    intrinsics: np.ndarray
    cloud_to_camera: np.ndarray
    moments: FragmentMoments
    pir: float
    own_pose: np.ndarray | None
    estimate: np.ndarray
    image: np.ndarray
    image_size: tuple[int, int]
    preview: np.ndarray

    @classmethod
    def capture(
        cls,
        corr_points,
        corr_pixels,
        corr_scores,
        fragment,
        depth,
        image_u8,
        intrinsics,
        cloud_to_camera,
        *,
        pair_id: str,
        scene: str,
        dataset: str,
        pir: float = float("nan"),
        own_pose=None,
    ) -> PairCorrespondences:
        """What a test step keeps of one pair (``estimate`` is filled by :meth:`score`)."""
        pixels = compact(corr_pixels).reshape(-1, 2)
        depth_np = _np(depth)
        return cls(
            pair_id=str(pair_id),
            scene=str(scene),
            dataset=str(dataset),
            points=compact(corr_points).reshape(-1, 3),
            pixels=pixels,
            scores=(
                _np(corr_scores).reshape(-1) if corr_scores is not None else np.ones(len(pixels))
            ).astype(np.float16),
            pixel_z=compact(pixel_depth(pixels.astype(np.float64), depth_np)),
            intrinsics=_np(intrinsics).reshape(3, 3),
            cloud_to_camera=_np(cloud_to_camera).reshape(4, 4),
            moments=FragmentMoments.of(fragment),
            pir=float(pir),
            own_pose=None if own_pose is None else _np(own_pose).reshape(4, 4),
            estimate=np.full((4, 4), np.nan),
            image=thumbnail(image_u8),
            image_size=(int(depth_np.shape[0]), int(depth_np.shape[1])),
            preview=preview(fragment),
        )

    def score(self, settings: ScoreSettings) -> PairMetrics:
        """The pair's metrics (:func:`~mincd_bench.metrics.registration.score_correspondences`);
        ``estimate`` becomes the pose they were scored with (NaN when none was found)."""
        pm, estimate = score_correspondences(
            self.points,
            self.pixels,
            self.pixel_z,
            self.moments,
            self.intrinsics,
            self.cloud_to_camera,
            scene=self.scene,
            pair_id=self.pair_id,
            ir_threshold=settings.ir_threshold,
            pir=self.pir,
            estimate=self.own_pose,
            **settings.ransac(),
        )
        self.estimate = estimate if estimate is not None else np.full((4, 4), np.nan)
        return pm


EVAL_KEYS = (
    "ir_threshold",
    "ransac_iterations",
    "ransac_reprojection_px",
    "ransac_seed",
    "fmr_threshold",
    "rr_thresholds",
    "pir_acceptance_overlap",
)


def eval_settings(ev) -> dict[str, Any]:
    """The ``eval`` config values the saved metrics depend on, as plain JSON types (the file's
    ``meta``)."""
    return json.loads(json.dumps({k: ev[k] for k in EVAL_KEYS}))


@dataclass(frozen=True)
class ScoreSettings:
    """The eval settings a pair's metrics depend on (the record's ``config.eval``, or a
    rescore's)."""

    ir_threshold: float
    ransac_iterations: int
    ransac_reprojection_px: float
    ransac_seed: int
    fmr_threshold: float
    rr_thresholds: tuple[float, ...]

    @classmethod
    def from_eval(cls, ev) -> ScoreSettings:
        return cls(
            float(ev["ir_threshold"]),
            int(ev["ransac_iterations"]),
            float(ev["ransac_reprojection_px"]),
            int(ev["ransac_seed"]),
            float(ev["fmr_threshold"]),
            tuple(float(t) for t in ev["rr_thresholds"]),
        )

    def ransac(self) -> dict[str, Any]:
        return {
            "ransac_iterations": self.ransac_iterations,
            "ransac_reprojection_px": self.ransac_reprojection_px,
            "ransac_seed": self.ransac_seed,
        }


@dataclass
class RunCorrespondences:
    """Every test pair of a run, in the order the test metric counted them (the order the means
    were summed in: rescoring in the same order reproduces them bit for bit).

    ``meta``: ``run_id``, ``method``, ``eval`` (the settings the test scored with), ``format``.
    """

    pairs: list[PairCorrespondences]
    meta: dict[str, Any] = field(default_factory=dict)

    def pair(self, pair_id: str) -> PairCorrespondences | None:
        return next((p for p in self.pairs if p.pair_id == pair_id), None)

    def save(self, path: str | Path) -> Path:
        """Writes the compressed file atomically."""
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self._arrays())
        return path

    def _arrays(self) -> dict[str, np.ndarray]:
        ps = self.pairs

        def cat(name, width, dtype):
            parts = [np.asarray(getattr(p, name), dtype=dtype).reshape(-1, *width) for p in ps]
            return np.concatenate(parts) if parts else np.zeros((0, *width), dtype)

        def one_dtype(
            name,
        ):  # the widest dtype any pair used (float32 unless a pair needed float64)
            return (
                np.float64 if any(getattr(p, name).dtype == np.float64 for p in ps) else np.float32
            )

        counts = [len(p.points) for p in ps]
        jpegs = [encode_image(p.image) for p in ps]
        own = np.array([p.own_pose is not None for p in ps], dtype=bool)
        return {
            "meta": np.array(json.dumps({**self.meta, "format": FORMAT}, sort_keys=True)),
            "pair_id": np.array([p.pair_id for p in ps], dtype=str),
            "scene": np.array([p.scene for p in ps], dtype=str),
            "dataset": np.array([p.dataset for p in ps], dtype=str),
            "corr_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            "points": cat("points", (3,), one_dtype("points")),
            "pixels": cat("pixels", (2,), one_dtype("pixels")),
            "pixel_z": cat("pixel_z", (), one_dtype("pixel_z")),
            "scores": cat("scores", (), np.float16),
            "intrinsics": np.array([p.intrinsics for p in ps], dtype=np.float64).reshape(-1, 3, 3),
            "cloud_to_camera": np.array([p.cloud_to_camera for p in ps], dtype=np.float64).reshape(
                -1, 4, 4
            ),
            "fragment_mean": np.array([p.moments.mean for p in ps], dtype=np.float64).reshape(
                -1, 3
            ),
            "fragment_cov": np.array([p.moments.cov for p in ps], dtype=np.float64).reshape(
                -1, 3, 3
            ),
            "pir": np.array([p.pir for p in ps], dtype=np.float64),
            "has_own_pose": own,
            "own_pose": np.array(
                [p.own_pose if p.own_pose is not None else np.full((4, 4), np.nan) for p in ps],
                dtype=np.float64,
            ).reshape(-1, 4, 4),
            "estimate": np.array([p.estimate for p in ps], dtype=np.float64).reshape(-1, 4, 4),
            "image_size": np.array([p.image_size for p in ps], dtype=np.int64).reshape(-1, 2),
            "image_shape": np.array([p.image.shape for p in ps], dtype=np.int64).reshape(-1, 2),
            "image_offsets": np.concatenate([[0], np.cumsum([len(j) for j in jpegs])]).astype(
                np.int64
            ),
            "images": np.concatenate(jpegs) if ps else np.zeros(0, np.uint8),
            "preview_offsets": np.concatenate(
                [[0], np.cumsum([len(p.preview) for p in ps])]
            ).astype(np.int64),
            "preview": cat("preview", (3,), np.float16),
        }

    @classmethod
    def load(cls, path: str | Path) -> RunCorrespondences:
        """Reads a file :meth:`save` wrote; an InputError for a missing, foreign or damaged one."""
        path = Path(path)
        if not path.is_file():
            raise InputError(
                path,
                "expected the run's saved correspondences (a run tested before they were "
                "saved has none: run it again with --force)",
            )
        try:
            with np.load(path, allow_pickle=False) as z:
                a = {k: z[k] for k in z.files}
            meta = json.loads(str(a["meta"]))
            if meta.get("format") != FORMAT:
                raise ValueError(f"format {meta.get('format')}, this version reads {FORMAT}")
            pairs = []
            off, poff = a["corr_offsets"], a["preview_offsets"]
            img_off = a["image_offsets"]
            for i in range(len(a["pair_id"])):
                c = slice(off[i], off[i + 1])
                pairs.append(
                    PairCorrespondences(
                        pair_id=str(a["pair_id"][i]),
                        scene=str(a["scene"][i]),
                        dataset=str(a["dataset"][i]),
                        points=a["points"][c],
                        pixels=a["pixels"][c],
                        scores=a["scores"][c],
                        pixel_z=a["pixel_z"][c],
                        intrinsics=a["intrinsics"][i],
                        cloud_to_camera=a["cloud_to_camera"][i],
                        moments=FragmentMoments(a["fragment_mean"][i], a["fragment_cov"][i]),
                        pir=float(a["pir"][i]),
                        own_pose=a["own_pose"][i] if a["has_own_pose"][i] else None,
                        estimate=a["estimate"][i],
                        image=decode_image(
                            a["images"][img_off[i] : img_off[i + 1]], tuple(a["image_shape"][i])
                        ),
                        image_size=(int(a["image_size"][i][0]), int(a["image_size"][i][1])),
                        preview=a["preview"][poff[i] : poff[i + 1]],
                    )
                )
        except (
            OSError,
            EOFError,
            KeyError,
            ValueError,
            IndexError,
            zipfile.BadZipFile,
            zlib.error,
        ) as err:  # truncated, damaged or foreign
            raise InputError(
                path,
                f"expected a correspondences file of format {FORMAT}: {type(err).__name__}: {err}",
            ) from err
        return cls(pairs, meta)


def first_seen(pairs: list[PairCorrespondences]) -> list[PairCorrespondences]:
    """Each pair id once, first seen first (the distributed sampler repeats pairs to even the
    ranks)."""
    seen, out = set(), []
    for p in pairs:
        if p.pair_id not in seen:
            seen.add(p.pair_id)
            out.append(p)
    return out


def gather(pairs: list[PairCorrespondences]) -> list[PairCorrespondences]:
    """Every rank's pairs in rank order, each once (as the test metric syncs and counts them);
    this process's pairs, each once, without a process group."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        shares: list[list[PairCorrespondences] | None] = [None] * dist.get_world_size()
        dist.all_gather_object(shares, pairs)
        pairs = [p for share in shares for p in (share or [])]
    return first_seen(pairs)
