"""The saved correspondences of a test: exact round trip, lossless dtypes, clean errors, and the
RMSE from the fragment's moments."""

import math

import numpy as np
import pytest

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, make_transform
from mincd_bench.metrics.correspondences import (
    FORMAT,
    PairCorrespondences,
    RunCorrespondences,
    compact,
    decode_image,
    encode_image,
    first_seen,
    preview,
    thumbnail,
)
from mincd_bench.metrics.registration import FragmentMoments, pose_errors
from tests.metrics.test_registration import K, rot_z


def test_rmse_from_moments_is_the_rmse_over_the_points():
    rng = np.random.default_rng(0)
    fragment = rng.normal([1.0, -2.0, 3.0], 0.7, (500, 3))
    gt = make_transform(rot_z(20.0), np.array([0.3, 0.1, -0.2]))
    est = make_transform(rot_z(23.0), np.array([0.32, 0.05, -0.2]))
    diff = apply_transform(fragment, est) - apply_transform(fragment, gt)
    direct = math.sqrt(np.mean(np.sum(diff**2, axis=1)))
    assert pose_errors(est, gt, fragment)[0] == pytest.approx(direct, rel=1e-12)
    assert pose_errors(est, gt, FragmentMoments.of(fragment)) == pose_errors(est, gt, fragment)
    assert FragmentMoments.of(fragment).rmse(gt, gt) == 0.0


def test_compact_keeps_float32_only_when_lossless():
    assert compact(np.array([1.5, 2.25])).dtype == np.float32
    assert compact(np.array([0.1])).dtype == np.float64  # 0.1 is not a float32
    import torch

    assert compact(torch.tensor([0.1], dtype=torch.float32)).dtype == np.float32


def _pair(pid, scene, k, rng, own=False, pixels64=False):
    points = rng.normal(0, 1, (k, 3)).astype(np.float32)
    pixels = rng.uniform(0, 64, (k, 2))
    if not pixels64:
        pixels = np.rint(pixels).astype(np.float32)
    depth = np.where(rng.random((48, 64)) < 0.8, rng.uniform(1, 3, (48, 64)), 0.0).astype(
        np.float32
    )
    image = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    fragment = rng.normal(0, 1, (700, 3)).astype(np.float32)
    pose = make_transform(rot_z(5.0), np.array([0.1, 0, 2.0]))
    pair = PairCorrespondences.capture(
        points,
        pixels,
        rng.random(k),
        fragment,
        depth,
        image,
        K,
        pose,
        pair_id=pid,
        scene=scene,
        dataset="d",
        pir=0.25,
        own_pose=pose if own else None,
    )
    pair.estimate = pose
    return pair


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    pairs = [
        _pair("a/1", "a", 30, rng),
        _pair("b/1", "b", 0, rng, own=True),
        _pair("b/2", "b", 12, rng, pixels64=True),
    ]
    pairs[0].estimate = np.full((4, 4), np.nan)  # a failed pose
    run = RunCorrespondences(
        pairs, {"run_id": "r1", "method": "matr", "eval": {"ir_threshold": 0.05}}
    )
    path = run.save(tmp_path / "c.npz")
    back = RunCorrespondences.load(path)
    assert back.meta == {**run.meta, "format": FORMAT}
    assert [p.pair_id for p in back.pairs] == ["a/1", "b/1", "b/2"]
    for a, b in zip(pairs, back.pairs, strict=False):
        assert (a.pair_id, a.scene, a.dataset, a.pir, a.image_size) == (
            b.pair_id,
            b.scene,
            b.dataset,
            b.pir,
            b.image_size,
        )
        assert np.array_equal(
            b.image, decode_image(encode_image(a.image), a.image.shape)
        )  # a JPEG thumbnail
        for name in (
            "points",
            "pixels",
            "pixel_z",
            "scores",
            "intrinsics",
            "cloud_to_camera",
            "estimate",
            "preview",
        ):
            x, y = getattr(a, name), getattr(b, name)
            assert np.array_equal(
                np.asarray(x, np.float64), np.asarray(y, np.float64), equal_nan=True
            ), name
        assert np.array_equal(a.moments.mean, b.moments.mean) and np.array_equal(
            a.moments.cov, b.moments.cov
        )
        assert (a.own_pose is None) == (b.own_pose is None)
    assert back.pairs[1].own_pose is not None and np.array_equal(
        back.pairs[1].own_pose, pairs[1].own_pose
    )
    assert back.pairs[0].points.dtype == np.float32  # what the model emits, lossless
    assert (
        back.pairs[0].pixels.dtype == np.float64
    )  # one pair needed float64: the field is stored so, exact
    assert back.pairs[0].scores.dtype == np.float16 and back.pairs[0].preview.dtype == np.float16
    assert back.pairs[0].preview.shape == (700, 3) and back.pairs[0].image.shape == (48, 64)
    with np.load(path, allow_pickle=False) as z:  # plain arrays: no pickle needed
        assert z["pair_id"].tolist() == ["a/1", "b/1", "b/2"]


def test_pixel_depth_is_read_at_the_nearest_pixel():
    rng = np.random.default_rng(2)
    depth = np.zeros((48, 64), np.float32)
    depth[10, 20] = 2.5
    pair = PairCorrespondences.capture(
        np.zeros((3, 3), np.float32),
        np.array([[20.2, 9.7], [21, 10], [-3, 10]]),
        None,
        rng.normal(0, 1, (10, 3)),
        depth,
        np.zeros((48, 64), np.uint8),
        K,
        np.eye(4),
        pair_id="p",
        scene="s",
        dataset="d",
    )
    assert pair.pixel_z.tolist() == [2.5, 0.0, 0.0]
    assert pair.scores.tolist() == [1.0, 1.0, 1.0]  # no scores (the oracle): ones


def test_thumbnail_and_preview_sizes():
    assert thumbnail(np.zeros((480, 640), np.uint8)).shape == (120, 160)
    assert thumbnail(np.zeros((48, 64), np.uint8)).shape == (48, 64)
    assert preview(np.zeros((30000, 3))).shape == (1000, 3)  # every 30th point
    assert preview(np.zeros((100, 3))).shape == (100, 3)


def test_first_seen_drops_repeats():
    rng = np.random.default_rng(3)
    a, b, a2 = _pair("a", "s", 5, rng), _pair("b", "s", 5, rng), _pair("a", "s", 5, rng)
    assert first_seen([a, b, a2]) == [a, b] and first_seen([a, b, a2])[0] is a


def test_missing_or_foreign_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="saved correspondences"):
        RunCorrespondences.load(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="expected a correspondences file of format 1"):
        RunCorrespondences.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="KeyError"):
        RunCorrespondences.load(tmp_path / "other.npz")


@pytest.mark.parametrize("cut", [lambda n: 500, lambda n: n // 2, lambda n: n - 22])
def test_a_truncated_file_is_an_input_error(tmp_path, cut):
    """Cut after 500 bytes, at half, or short of its last 22 bytes (the zip's end record)."""
    rng = np.random.default_rng(4)
    run = RunCorrespondences(
        [_pair("a/1", "a", 30, rng), _pair("a/2", "a", 9, rng)], {"run_id": "r"}
    )
    data = run.save(tmp_path / "c.npz").read_bytes()
    (tmp_path / "c.npz").write_bytes(data[: cut(len(data))])
    with pytest.raises(InputError, match=r"c\.npz.*expected a correspondences file of format 1"):
        RunCorrespondences.load(tmp_path / "c.npz")
