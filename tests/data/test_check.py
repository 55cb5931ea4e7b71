"""data check: raw and prepared folders pass; each kind of damage is reported (first, or all with
--all)."""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from mincd_bench.cli import main
from mincd_bench.data import prepare
from mincd_bench.data.check import check_dataset
from mincd_bench.errors import InputError
from tests.data.box_room import make_dataset

MINI = Path(__file__).resolve().parents[3] / "shared" / "data" / "7scenes-redkitchen-mini"


@pytest.fixture()
def raw(tmp_path) -> Path:
    return make_dataset(tmp_path / "raw", scenes=("chess",), seqs=2, frames=8)


def test_clean_raw_and_prepared_pass(raw, tmp_path, capsys):
    report = check_dataset(raw)
    assert report.kind == "raw" and report.format == "7scenes" and not report.problems
    assert report.counts["frames"] == {"train": 8, "test": 8} and report.counts["scenes"] == [
        "chess"
    ]
    prepare.prepare_dataset(
        raw, tmp_path / "out", prepare.PrepareOptions(fragment_frames=4, voxel=0.0)
    )
    report = check_dataset(tmp_path / "out", residual_pairs=2)
    assert report.kind == "prepared" and report.counts["pairs"] == {"train": 2, "val": 0, "test": 2}
    assert len(report.residuals) == 4 and all(0 < r < 0.03 for r in report.residuals)
    assert main(["data", "check", str(tmp_path / "out")]) == 0
    assert "ok" in capsys.readouterr().out


def test_raw_damage_first_problem_or_all(raw, capsys):
    seq = raw / "chess" / "seq-01"
    np.savetxt(seq / "frame-000003.pose.txt", np.diag([1.0, 1.0, 1.0, 2.0]))
    (seq / "frame-000005.depth.png").write_bytes(b"nope")
    cv2.imwrite(
        str(raw / "chess" / "seq-02" / "frame-000001.color.png"), np.zeros((10, 10, 3), np.uint8)
    )
    assert main(["data", "check", str(raw)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "frame-000003.pose.txt: expected a rigid 4x4 transform" in err
    assert main(["data", "check", str(raw), "--all"]) == 2
    err = capsys.readouterr().err
    assert "frame-000003.pose.txt" in err and "frame-000005.depth.png" in err
    assert "frame-000001.color.png: expected the size of its depth" in err
    assert "found 3 problem(s)" in err and "Traceback" not in err


def test_a_sequence_without_any_depth_is_reported(raw, capsys):
    seq = raw / "chess" / "seq-02"
    for depth in sorted(seq.glob("*.depth.png")):
        cv2.imwrite(str(depth), np.zeros((48, 64), np.uint16))
    assert main(["data", "check", str(raw)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {seq}: expected valid depth in some frame, found none in any of its 8 depth "
        f"frames (all zero or invalid)"
    ]


def test_prepared_damage_is_reported(raw, tmp_path, capsys):
    out = tmp_path / "out"
    prepare.prepare_dataset(raw, out, prepare.PrepareOptions(fragment_frames=4, voxel=0.0))
    entries = pickle.loads((out / "metadata" / "train.pkl").read_bytes())
    entries[1]["cloud_to_image"] = np.diag([2.0, 1.0, 1.0, 1.0])
    (out / "metadata" / "train.pkl").write_bytes(pickle.dumps(entries))
    test_entries = pickle.loads((out / "metadata" / "test.pkl").read_bytes())
    (out / "data" / test_entries[0]["cloud_file"]).unlink()
    np.save(out / "data" / test_entries[1]["cloud_file"], np.zeros((0, 3), np.float32))
    with pytest.raises(InputError, match=r"train\.pkl\[1\]\.cloud_to_image: expected a rigid"):
        check_dataset(out)
    report = check_dataset(out, collect=True)
    assert len(report.problems) == 3
    assert any(
        "cloud-000000.npy: expected the pair's .npy cloud (file), found nothing" in p
        for p in report.problems
    )
    assert any("expected a non-empty fragment" in p for p in report.problems)
    assert main(["data", "check", str(out), "--all"]) == 2
    assert "found 3 problem(s)" in capsys.readouterr().err


def test_not_a_dataset(tmp_path, capsys):
    (tmp_path / "stuff").mkdir()
    assert main(["data", "check", str(tmp_path / "stuff")]) == 2
    assert "recognised none" in capsys.readouterr().err
    assert main(["data", "check", str(tmp_path / "missing")]) == 2
    assert "missing: expected a dataset folder" in capsys.readouterr().err


@pytest.mark.skipif(not MINI.is_dir(), reason=f"real 7-Scenes mini data not found at {MINI}")
def test_real_mini_raw_folder_is_clean():
    report = check_dataset(MINI)
    assert (
        report.format == "7scenes"
        and not report.problems
        and report.counts["frames"] == {"train": 200}
    )


def test_normal_maps_are_checked_raw_and_prepared(raw, tmp_path, capsys):
    from mincd_bench.data.io import read_depth, read_intrinsics
    from mincd_bench.data.normals import (
        depth_normals,
        normal_map_path,
        read_normal_map,
        write_normal_map,
    )

    k = read_intrinsics(raw / "chess" / "camera-intrinsics.txt")
    colors = sorted(raw.glob("chess/seq-*/frame-*.color.png"))
    for color in colors:
        write_normal_map(
            normal_map_path(color),
            depth_normals(read_depth(color.with_name(color.name.replace("color", "depth"))), k),
        )
    assert not check_dataset(raw).problems
    out = tmp_path / "out"
    prepare.prepare_dataset(raw, out, prepare.PrepareOptions(fragment_frames=4, voxel=0.0))
    report = check_dataset(out, residual_pairs=1)
    assert not report.problems and report.counts["pairs"] == {"train": 2, "val": 0, "test": 2}
    # raw: a map of the wrong size, and one turned away from the camera
    small = normal_map_path(colors[1])
    write_normal_map(small, np.zeros((10, 12, 3), np.float32) + np.float32([0, 0, -1]))
    away = normal_map_path(colors[2])
    write_normal_map(away, -read_normal_map(away))
    report = check_dataset(raw, collect=True)
    assert sorted(report.problems) == sorted(
        [
            f"{small}: expected a normal map of the image's size (64, 48) (w, h), found (12, 10)",
            next(
                p
                for p in report.problems
                if p.startswith(f"{away}: expected normals facing the camera")
            ),
        ]
    )
    # prepared: the pair's linked map not unit length
    entries = pickle.loads((out / "metadata" / "test.pkl").read_bytes())
    linked = out / "data" / entries[0]["image_normal_file"]
    linked.unlink()  # a hard link: replace it, the raw map stays
    cv2.imwrite(str(linked), np.full((48, 64, 3), 40000, np.uint16))
    assert main(["data", "check", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {linked}: expected unit normals (|length - 1| <= 0.002), found one off by 0.618"
    )  # 1 - sqrt(3) * (40000 / 65535 * 2 - 1)
