"""2D keypoint detectors K_I for MinCD-Net (paper Sec. 3.2.3 and Table 7).

Every detector takes a grey ``uint8`` image ``(H, W)`` and returns at most ``num`` keypoints as
float32 pixels ``(K, 2)`` in ``(u, v)`` = (column, row), inside ``[0, W-1] x [0, H-1]``, strongest
first, no two closer than ``min_distance`` px ("uniformly distributed in the image"):

- ``shi-tomasi`` (paper default): OpenCV ``goodFeaturesToTrack`` (minimum-eigenvalue corners,
  ``quality_level`` relative to the best corner, its own minimum-distance suppression).
- ``fast``: OpenCV FAST-9 (``fast_threshold``, non-maximum suppression); ``sift``: OpenCV SIFT
  (difference-of-Gaussian extrema); ``superpoint``: the SuperPoint detector head (DeTone et al.
  2018, the network of :class:`SuperPointNet`), only from user-supplied weights. These rank their
  candidates by detector response and keep them with the same greedy minimum-distance rule as
  Shi-Tomasi, so that all detectors spread their keypoints alike (the paper says nothing on how
  it spread the other detectors; this choice keeps Table 7 a comparison of detectors only).
- ``uniform``: a regular grid of about ``num`` cell centres ("uniformly sampled scheme").

``min_distance=None`` means ``0.5 * sqrt(H * W / num)``: half the spacing of ``num`` points on a
square grid over the image.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from mincd_bench.errors import InputError

DETECTORS = ("shi-tomasi", "fast", "sift", "superpoint", "uniform")


def auto_min_distance(height: int, width: int, num: int) -> float:
    """Default keypoint spacing (px): half the spacing of ``num`` points on a square grid."""
    return 0.5 * math.sqrt(height * width / max(int(num), 1))


def spread(points: np.ndarray, responses: np.ndarray, num: int, min_distance: float) -> np.ndarray:
    """Greedy minimum-distance selection: strongest first, a candidate is kept when no kept point
    lies within ``min_distance`` px (strictly closer); stops at ``num``. ``points (K, 2)`` ->
    ``(<= num, 2)``."""
    order = np.argsort(-np.asarray(responses, dtype=np.float64), kind="stable")
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 2)[order]
    if min_distance <= 0:
        return pts[:num]
    cell = float(min_distance)
    grid: dict[tuple[int, int], list[int]] = {}
    kept: list[int] = []
    r2 = cell * cell
    for i, (u, v) in enumerate(pts):
        cu, cv_ = int(u // cell), int(v // cell)
        ok = True
        for du in (-1, 0, 1):
            for dv in (-1, 0, 1):
                for j in grid.get((cu + du, cv_ + dv), ()):
                    if (pts[j, 0] - u) ** 2 + (pts[j, 1] - v) ** 2 < r2:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            kept.append(i)
            grid.setdefault((cu, cv_), []).append(i)
            if len(kept) >= num:
                break
    return pts[kept].reshape(-1, 2)


def uniform_grid(height: int, width: int, num: int) -> np.ndarray:
    """About ``num`` cell centres of a ``rows x cols`` grid with square-ish cells, row-major
    ``(K, 2)``."""
    rows = max(1, int(round(math.sqrt(num * height / width))))
    cols = max(1, int(round(num / rows)))
    u = (np.arange(cols) + 0.5) * width / cols - 0.5
    v = (np.arange(rows) + 0.5) * height / rows - 0.5
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float32)


def _cv_keypoints(kps) -> tuple[np.ndarray, np.ndarray]:
    if not kps:
        return np.zeros((0, 2), np.float32), np.zeros(0)
    return (
        np.array([k.pt for k in kps], dtype=np.float32),
        np.array([k.response for k in kps], dtype=np.float64),
    )


class SuperPointNet(nn.Module):
    """SuperPoint (DeTone, Malisiewicz, Rabinovich, 2018): shared VGG-style encoder (64, 64, 128,
    128 channels, three 2x2 max-pools), detector head (256 -> 65 = 8x8 cells + dustbin) and
    descriptor head (256 -> 256). Layer names follow the public release (``conv1a`` ... ``convDb``)
    so its state dict loads as is. Input ``(B, 1, H, W)`` grey in [0, 1], H and W multiples of 8."""

    def __init__(self):
        super().__init__()
        c1, c2, c3, c4, c5 = 64, 64, 128, 128, 256
        conv = lambda i, o, k=3: nn.Conv2d(i, o, k, stride=1, padding=k // 2)  # noqa: E731
        self.conv1a, self.conv1b = conv(1, c1), conv(c1, c1)
        self.conv2a, self.conv2b = conv(c1, c2), conv(c2, c2)
        self.conv3a, self.conv3b = conv(c2, c3), conv(c3, c3)
        self.conv4a, self.conv4b = conv(c3, c4), conv(c4, c4)
        self.convPa, self.convPb = conv(c4, c5), conv(c5, 65, 1)
        self.convDa, self.convDb = conv(c4, c5), conv(c5, 256, 1)
        self.relu = nn.ReLU(inplace=True)
        self.pool = nn.MaxPool2d(2, 2)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (detector logits ``(B, 65, H/8, W/8)``, descriptors ``(B, 256, H/8, W/8)``)."""
        x = self.relu(self.conv1b(self.relu(self.conv1a(image))))
        x = self.relu(self.conv2b(self.relu(self.conv2a(self.pool(x)))))
        x = self.relu(self.conv3b(self.relu(self.conv3a(self.pool(x)))))
        x = self.relu(self.conv4b(self.relu(self.conv4a(self.pool(x)))))
        semi = self.convPb(self.relu(self.convPa(x)))
        desc = self.convDb(self.relu(self.convDa(x)))
        return semi, desc

    def heatmap(self, image: torch.Tensor) -> torch.Tensor:
        """Keypoint probability ``(B, H, W)``: softmax over the 65 channels, dustbin dropped, cells
        unfolded."""
        semi, _ = self(image)
        prob = torch.softmax(semi, dim=1)[:, :-1]
        return torch.pixel_shuffle(prob, 8)[:, 0]


def load_superpoint(path: str | Path | None) -> SuperPointNet:
    """SuperPoint from a user-supplied state dict (``.pth``; a raw state dict or under
    ``state_dict``/``model``)."""
    if not path:
        raise InputError(
            "mincd.superpoint_weights",
            "the superpoint detector needs SuperPoint weights (a .pth path); none are bundled or "
            "downloadable here: set mincd.superpoint_weights=PATH or pick another mincd.detector",
        )
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "expected a SuperPoint weights file (.pth state dict)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is bad user input
        raise InputError(
            path, f"not a readable torch state dict ({err.__class__.__name__})"
        ) from err
    if isinstance(blob, dict) and not any(torch.is_tensor(v) for v in blob.values()):
        blob = blob.get("state_dict", blob.get("model", blob))
    net = SuperPointNet()
    try:
        net.load_state_dict(blob)
    except (RuntimeError, TypeError, AttributeError) as err:
        raise InputError(
            path, f"not SuperPoint weights (conv1a ... convDb expected): {str(err)[:200]}"
        ) from err
    return net.eval()


class KeypointDetector:
    """One configured detector; ``detector(image_u8 (H, W) uint8 numpy) -> (K, 2) float32 (u, v)``.

    Args:
        method: one of :data:`DETECTORS`.
        num: at most this many keypoints.
        quality_level: Shi-Tomasi ``qualityLevel`` (share of the best corner's response).
        min_distance: spacing in px; None = :func:`auto_min_distance`.
        fast_threshold: FAST intensity threshold.
        superpoint_weights: path to SuperPoint weights (required for ``superpoint``).
        superpoint_threshold: minimum SuperPoint heatmap probability.
        cache: remember the keypoints of an image (keyed by a hash of its pixels; at most
            ``CACHE_SIZE`` images, then it starts afresh).
    """

    CACHE_SIZE = 50_000

    def __init__(
        self,
        method: str = "shi-tomasi",
        num: int = 1024,
        *,
        quality_level: float = 0.001,
        min_distance: float | None = None,
        fast_threshold: int = 10,
        superpoint_weights: str | None = None,
        superpoint_threshold: float = 0.015,
        cache: bool = True,
    ):
        if method not in DETECTORS:
            raise InputError(
                "mincd.detector", f"expected one of {', '.join(DETECTORS)}, got {method!r}"
            )
        if int(num) < 1:
            raise InputError("mincd.num_keypoints", f"expected >= 1, got {num}")
        if not 0 < float(quality_level) < 1:
            raise InputError("mincd.quality_level", f"expected in (0, 1), got {quality_level}")
        self.method, self.num = method, int(num)
        self.quality_level, self.min_distance = float(quality_level), min_distance
        self.fast_threshold, self.sp_threshold = int(fast_threshold), float(superpoint_threshold)
        self.superpoint = load_superpoint(superpoint_weights) if method == "superpoint" else None
        self._cache: dict[bytes, np.ndarray] | None = {} if cache else None

    @classmethod
    def from_config(cls, m) -> KeypointDetector:
        """From the ``mincd`` config section."""
        return cls(
            str(m.detector),
            int(m.num_keypoints),
            quality_level=float(m.quality_level),
            min_distance=m.min_distance_px,
            fast_threshold=int(m.fast_threshold),
            superpoint_weights=m.superpoint_weights,
            superpoint_threshold=float(m.superpoint_threshold),
        )

    def __call__(self, image: np.ndarray) -> np.ndarray:
        image = np.ascontiguousarray(image)
        if image.ndim != 2 or image.dtype != np.uint8:
            raise InputError(
                "keypoint detector input",
                f"expected a (H, W) uint8 image, got {image.shape} {image.dtype}",
            )
        key = None
        if self._cache is not None:
            key = hashlib.blake2b(
                image.tobytes(), digest_size=16, person=str(image.shape).encode()[:16]
            ).digest()
            if key in self._cache:
                return self._cache[key].copy()
        out = self._detect(image)
        if key is not None:
            if len(self._cache) >= self.CACHE_SIZE:
                self._cache.clear()
            self._cache[key] = out
        return out.copy()

    def _detect(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape
        dist = (
            float(self.min_distance)
            if self.min_distance is not None
            else auto_min_distance(h, w, self.num)
        )
        if self.method == "uniform":
            pts = uniform_grid(h, w, self.num)
        elif self.method == "shi-tomasi":
            found = cv2.goodFeaturesToTrack(
                image, maxCorners=self.num, qualityLevel=self.quality_level, minDistance=dist
            )
            pts = (
                np.zeros((0, 2), np.float32)
                if found is None
                else found.reshape(-1, 2).astype(np.float32)
            )
        elif self.method == "fast":
            det = cv2.FastFeatureDetector_create(
                threshold=self.fast_threshold, nonmaxSuppression=True
            )
            pts = spread(*_cv_keypoints(det.detect(image, None)), self.num, dist)
        elif self.method == "sift":
            pts = spread(*_cv_keypoints(cv2.SIFT_create().detect(image, None)), self.num, dist)
        else:
            pts = self._superpoint(image, dist)
        pts = pts.reshape(-1, 2)
        inside = (pts[:, 0] >= 0) & (pts[:, 0] <= w - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= h - 1)
        return np.ascontiguousarray(pts[inside][: self.num], dtype=np.float32)

    @torch.no_grad()
    def _superpoint(self, image: np.ndarray, dist: float) -> np.ndarray:
        h, w = image.shape
        ph, pw = -h % 8, -w % 8  # pad to multiples of 8 (bottom/right)
        x = (
            torch.from_numpy(np.pad(image, ((0, ph), (0, pw)), mode="edge")).float()[None, None]
            / 255.0
        )
        heat = self.superpoint.heatmap(x)[0, :h, :w].numpy()
        border = 4  # the release's border removal (px)
        heat[:border], heat[-border:], heat[:, :border], heat[:, -border:] = 0, 0, 0, 0
        v, u = np.nonzero(heat >= self.sp_threshold)
        return spread(np.stack([u, v], 1).astype(np.float32), heat[v, u], self.num, max(dist, 1.0))
