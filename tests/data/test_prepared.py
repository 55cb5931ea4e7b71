"""Prepared-layout reader on a hand-made 2D3D-MATR-style release (required keys only) and on our
extras."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from mincd_bench.data import prepared
from mincd_bench.errors import InputError
from tests.data.box_room import yaw_pose


def _release(root: Path, entries: dict[str, list[dict]]) -> Path:
    (root / "metadata").mkdir(parents=True)
    for split, items in entries.items():
        (root / "metadata" / f"{split}.pkl").write_bytes(pickle.dumps(items))
    return root


def _entry(scene: str, i: int, transform=None) -> dict:
    return {
        "image_file": f"{scene}/seq-01/frame-{i:06d}.color.png",
        "depth_file": f"{scene}/seq-01/frame-{i:06d}.depth.png",
        "cloud_file": f"{scene}/seq-01/cloud-{i:06d}.npy",
        "cloud_to_image": yaw_pose(0.1 * i, [0.1, 0.0, 0.2]) if transform is None else transform,
        "overlap": 0.5 + 0.01 * i,
        "scene_name": scene,
    }


def test_release_entries_map_to_pairmeta(tmp_path):
    root = _release(
        tmp_path / "7Scenes",
        {"train": [_entry("chess", 0), _entry("fire", 1)], "test": [_entry("heads", 2)]},
    )
    k_fire = np.array([[500.0, 0, 300], [0, 510, 250], [0, 0, 1]])
    (root / "data" / "fire").mkdir(parents=True)
    np.savetxt(root / "data" / "fire" / "camera-intrinsics.txt", k_fire)
    pairs = prepared.load_pairs(root, "train")
    assert [p.scene for p in pairs] == ["chess", "fire"]
    chess, fire = pairs
    assert chess.image_file == root / "data" / "chess/seq-01/frame-000000.color.png"
    assert chess.cloud_file.is_absolute() and chess.split == "train"
    np.testing.assert_allclose(chess.cloud_to_camera, yaw_pose(0.0, [0.1, 0.0, 0.2]))
    np.testing.assert_allclose(
        chess.intrinsics, prepared.DEFAULT_INTRINSICS
    )  # no file -> 585/585/320/240
    np.testing.assert_allclose(fire.intrinsics, k_fire)
    assert (
        fire.overlap == pytest.approx(0.51) and fire.dataset == "7Scenes"
    )  # no summary.json: folder name
    assert fire.pair_id == "fire/seq-01/cloud-000001"
    assert prepared.available_scenes(root) == {"train": ["chess", "fire"], "test": ["heads"]}
    assert [p.scene for p in prepared.load_pairs(root, "train", ["fire"])] == ["fire"]


def test_our_extra_keys_win(tmp_path):
    e = _entry("chess", 3)
    e.update(
        intrinsics=np.diag([100.0, 100.0, 1.0]) + np.array([[0, 0, 32], [0, 0, 24], [0, 0, 0]]),
        dataset="synthetic-7scenes",
        pair_id="chess/seq-01/000075",
        frame_ids=["000075", "000076"],
        seq_name="seq-01",
    )
    root = _release(tmp_path, {"val": [e]})
    (pair,) = prepared.load_pairs(root, "val")
    assert pair.dataset == "synthetic-7scenes" and pair.pair_id == "chess/seq-01/000075"
    assert (
        pair.intrinsics[0, 0] == 100.0
        and pair.frame_ids == ("000075", "000076")
        and pair.seq_name == "seq-01"
    )


def test_bad_metadata_is_an_input_error(tmp_path):
    bad_pose = np.eye(4)
    bad_pose[:3, :3] *= 2.0
    root = _release(tmp_path, {"train": [_entry("chess", 0), _entry("chess", 1, bad_pose)]})
    with pytest.raises(InputError, match=r"train\.pkl\[1\]\.cloud_to_image: expected a rigid"):
        prepared.load_pairs(root, "train")
    with pytest.raises(InputError, match=r"test\.pkl: expected the test metadata .*present: train"):
        prepared.load_pairs(root, "test")
    with pytest.raises(
        InputError,
        match=r"expected scenes of the train split \(chess\), found unknown scene 'office'",
    ):
        prepared.load_pairs(root, "train", ["office"])
    with pytest.raises(InputError, match="expected one of train, val, test"):
        prepared.load_pairs(root, "training")
    e = _entry("chess", 0)
    del e["cloud_file"]
    (root / "metadata" / "val.pkl").write_bytes(pickle.dumps([e]))
    with pytest.raises(
        InputError, match=r"val\.pkl\[0\]: expected a dict with keys .* missing cloud_file"
    ):
        prepared.load_pairs(root, "val")
    (root / "metadata" / "val.pkl").write_bytes(b"not a pickle")
    with pytest.raises(InputError, match="pickled list"):
        prepared.load_pairs(root, "val")
