"""2D keypoint detectors on a synthetic checkerboard: count, spread, in-bounds; SuperPoint needs
weights."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from mincd_bench.errors import InputError
from mincd_bench.models.keypoints import (
    DETECTORS,
    KeypointDetector,
    SuperPointNet,
    auto_min_distance,
    spread,
    uniform_grid,
)

H, W, SQUARE = 120, 160, 20


@pytest.fixture(scope="module")
def board() -> np.ndarray:
    """A 6 x 8 checkerboard of 20 px squares, slightly blurred and noisy (unique corner maxima)."""
    rng = np.random.default_rng(0)
    base = (
        ((np.arange(H)[:, None] // SQUARE + np.arange(W)[None] // SQUARE) % 2) * 180 + 40
    ).astype(np.float64)
    return np.clip(
        cv2.GaussianBlur(base, (0, 0), 1.0) + rng.normal(0, 1.0, base.shape), 0, 255
    ).astype(np.uint8)


def _min_pairwise(points: np.ndarray) -> float:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    d[np.arange(len(points)), np.arange(len(points))] = np.inf
    return float(d.min())


@pytest.mark.parametrize("method", ["shi-tomasi", "fast", "sift", "uniform"])
def test_detector_count_bounds_spread(board, method):
    det = KeypointDetector(method, 64, min_distance=12.0, cache=False)
    pts = det(board)
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 2
    assert 10 <= len(pts) <= 64
    assert (
        (pts[:, 0] >= 0).all()
        and (pts[:, 0] <= W - 1).all()
        and (pts[:, 1] >= 0).all()
        and (pts[:, 1] <= H - 1).all()
    )
    if method != "uniform":
        assert _min_pairwise(pts) >= 12.0 - 1e-4
    # spread over the whole image: every quadrant holds keypoints
    for right in (False, True):
        for bottom in (False, True):
            inside = ((pts[:, 0] >= W / 2) == right) & ((pts[:, 1] >= H / 2) == bottom)
            assert inside.sum() >= 2, (method, right, bottom)


def test_corner_detectors_find_the_board_corners(board):
    corners = np.stack(
        np.meshgrid(
            np.arange(1, W // SQUARE) * SQUARE - 0.5, np.arange(1, H // SQUARE) * SQUARE - 0.5
        ),
        -1,
    ).reshape(-1, 2)  # 35 inner corners, pixel-centre convention
    for method in ("shi-tomasi", "fast"):
        pts = KeypointDetector(method, 35, min_distance=12.0, cache=False)(board)
        d = np.linalg.norm(pts[:, None] - corners[None], axis=-1).min(1)
        assert np.median(d) < 3.0, method  # FAST fires ~1.5 px off an X-junction


def test_num_limit_and_auto_spacing(board):
    pts = KeypointDetector("shi-tomasi", 8, cache=False)(board)
    assert len(pts) == 8
    assert auto_min_distance(120, 160, 64) == pytest.approx(0.5 * np.sqrt(120 * 160 / 64))


def test_uniform_grid_is_regular():
    pts = uniform_grid(120, 160, 48)  # 6 x 8 cells of 20 px
    assert pts.shape == (48, 2)
    np.testing.assert_allclose(np.unique(pts[:, 0]), np.arange(8) * 20 + 9.5)
    np.testing.assert_allclose(np.unique(pts[:, 1]), np.arange(6) * 20 + 9.5)


def test_spread_keeps_strongest_first():
    pts = np.array([[0, 0], [1, 0], [5, 0], [5.5, 0]], np.float32)
    out = spread(pts, np.array([1.0, 2.0, 0.5, 3.0]), 10, 2.0)
    np.testing.assert_allclose(out, [[5.5, 0], [1, 0]])


def test_flat_image_gives_no_keypoints():
    flat = np.full((48, 64), 128, np.uint8)
    for method in ("shi-tomasi", "fast", "sift"):
        assert KeypointDetector(method, 16, cache=False)(flat).shape == (0, 2)


def test_cache_returns_the_same_and_is_keyed_by_content(board, monkeypatch):
    det = KeypointDetector("shi-tomasi", 32)
    calls = []
    real = det._detect
    monkeypatch.setattr(det, "_detect", lambda image: calls.append(1) or real(image))
    fresh = KeypointDetector("shi-tomasi", 32, cache=False)(board)
    a = det(board)
    assert np.array_equal(a, fresh)
    a[:] = -1  # callers get copies
    b = det(board)
    assert np.array_equal(b, fresh) and len(calls) == 1  # the second call came from the cache
    other = det(np.ascontiguousarray(board[::-1]))
    assert len(calls) == 2 and not np.array_equal(np.sort(other, 0), np.sort(b, 0))


def test_bad_configuration_is_an_input_error(board):
    with pytest.raises(InputError, match="mincd.detector"):
        KeypointDetector("orb", 10)
    with pytest.raises(InputError, match="superpoint_weights"):
        KeypointDetector("superpoint", 10)
    with pytest.raises(InputError, match="uint8"):
        KeypointDetector("uniform", 10)(board.astype(np.float32))
    assert set(DETECTORS) == {"shi-tomasi", "fast", "sift", "superpoint", "uniform"}


def test_superpoint_weights_load_and_detect(tmp_path, board):
    torch.manual_seed(0)
    path = tmp_path / "superpoint_v1.pth"
    torch.save(SuperPointNet().state_dict(), path)
    det = KeypointDetector(
        "superpoint", 32, superpoint_weights=str(path), superpoint_threshold=0.0, cache=False
    )
    pts = det(board[:-1, :-3])  # not multiples of 8: padded inside
    assert 1 <= len(pts) <= 32
    assert (pts[:, 0] >= 4).all() and (pts[:, 0] <= W - 4 - 4).all() and (pts[:, 1] >= 4).all()
    heat = det.superpoint.heatmap(torch.rand(1, 1, 16, 24))
    assert heat.shape == (1, 16, 24) and (heat >= 0).all() and (heat <= 1).all()

    bad = tmp_path / "bad.pth"
    torch.save({"conv1a.weight": torch.zeros(3)}, bad)
    with pytest.raises(InputError, match="bad.pth"):
        KeypointDetector("superpoint", 8, superpoint_weights=str(bad))
    with pytest.raises(InputError, match="missing.pth"):
        KeypointDetector("superpoint", 8, superpoint_weights=str(tmp_path / "missing.pth"))
