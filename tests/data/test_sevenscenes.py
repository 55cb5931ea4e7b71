"""7-Scenes raw reader on generated fixtures and on the real mini data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mincd_bench.data import readers, sevenscenes
from mincd_bench.data.io import read_depth
from mincd_bench.errors import InputError
from tests.data.box_room import K, make_dataset, trajectory, write_sequence

MINI = Path(__file__).resolve().parents[3] / "shared" / "data" / "7scenes-redkitchen-mini"


def test_reads_scenes_sequences_splits_and_intrinsics(tmp_path):
    make_dataset(tmp_path, scenes=("chess", "office"), seqs=2, frames=5)
    seqs = sevenscenes.read_7scenes(tmp_path)
    assert [(s.scene, s.name, s.split, len(s.frames)) for s in seqs] == [
        ("chess", "seq-01", "train", 5),
        ("chess", "seq-02", "test", 5),
        ("office", "seq-01", "train", 5),
        ("office", "seq-02", "test", 5),
    ]
    frame = seqs[0].frames[3]
    assert frame.frame_id == "000003" and frame.color_file.name == "frame-000003.color.png"
    np.testing.assert_allclose(frame.intrinsics, K)
    np.testing.assert_allclose(frame.camera_to_world, trajectory(5, phase=0 + 0.7)[3], atol=1e-12)
    assert frame.depth_invalid == (0, 65535) and frame.max_depth == 6.0
    assert {s.dataset for s in seqs} == {"7scenes"}
    assert sevenscenes.detect(tmp_path) and readers.detect_format(tmp_path).name == "7scenes"


def test_jpg_colour_fallback_intrinsics_no_splits_and_dataset_name(tmp_path):
    write_sequence(tmp_path / "fire" / "seq-03", trajectory(3), color_ext="jpg", invalid=0)
    (tmp_path / "dataset.json").write_text(
        json.dumps({"name": "synthetic-7scenes", "synthetic": True})
    )
    seqs = sevenscenes.read_7scenes(tmp_path)
    assert len(seqs) == 1 and seqs[0].split == "train" and seqs[0].dataset == "synthetic-7scenes"
    assert seqs[0].frames[0].color_file.suffix == ".jpg"
    np.testing.assert_allclose(seqs[0].frames[0].intrinsics, sevenscenes.DEFAULT_INTRINSICS)
    # one scene folder given directly is read as that scene
    one = sevenscenes.read_7scenes(tmp_path / "fire")
    assert one[0].scene == "fire" and len(one[0].frames) == 3


def test_split_by_index_keeps_fragments_apart(tmp_path):
    write_sequence(tmp_path / "heads" / "seq-01", trajectory(10))
    seqs = sevenscenes.read_7scenes(tmp_path, split_by_index=0.8)
    assert [(s.split, len(s.frames)) for s in seqs] == [("train", 8), ("test", 2)]
    assert seqs[1].frames[0].frame_id == "000008"
    with pytest.raises(InputError, match="fraction"):
        sevenscenes.read_7scenes(tmp_path, split_by_index=1.5)


def test_bad_layouts_name_the_file(tmp_path):
    with pytest.raises(InputError, match="no seq-XX folders"):
        sevenscenes.read_7scenes(tmp_path)
    with pytest.raises(InputError, match="found nothing"):
        sevenscenes.read_7scenes(tmp_path / "absent")
    make_dataset(tmp_path, scenes=("chess",), seqs=2, frames=3)
    (tmp_path / "chess" / "seq-02" / "frame-000001.depth.png").unlink()
    with pytest.raises(InputError, match=r"frame-000001\.depth\.png: expected a depth PNG"):
        sevenscenes.read_7scenes(tmp_path)
    (tmp_path / "chess" / "seq-01" / "frame-000002.pose.txt").write_text("1 0 0\n0 1 0\n0 0 1\n")
    problems = []
    seqs = sevenscenes.read_7scenes(tmp_path, problems=problems)
    assert len(problems) == 2 and sum(len(s.frames) for s in seqs) == 4
    assert "frame-000002.pose.txt" in str(problems[0]) and "4x4" in str(problems[0])
    (tmp_path / "chess" / "TestSplit.txt").write_text("sequence2\nsequence7\n")
    with pytest.raises(InputError, match="seq-07"):
        sevenscenes.read_7scenes(tmp_path)
    (tmp_path / "chess" / "TestSplit.txt").write_text("seq2\n")
    with pytest.raises(InputError, match="TestSplit.txt: expected lines like 'sequence1'"):
        sevenscenes.read_7scenes(tmp_path)


def test_unknown_scene_lists_present_ones(tmp_path):
    make_dataset(tmp_path, scenes=("chess", "office"), seqs=1, frames=2)
    fmt, seqs = readers.read_raw(tmp_path, scenes=["office"])
    assert fmt.name == "7scenes" and [s.scene for s in seqs] == ["office"]
    with pytest.raises(
        InputError, match=r"kitchen: expected one of the scenes present \(chess, office\)"
    ):
        readers.read_raw(tmp_path, scenes=["kitchen"])


@pytest.mark.skipif(not MINI.is_dir(), reason=f"real 7-Scenes mini data not found at {MINI}")
def test_real_mini_data():
    seqs = sevenscenes.read_7scenes(MINI)
    assert len(seqs) == 1 and seqs[0].scene == "redkitchen" and seqs[0].split == "train"
    frames = seqs[0].frames
    assert len(frames) == 200 and frames[1].frame_id == "000002"
    np.testing.assert_allclose(frames[0].intrinsics, sevenscenes.DEFAULT_INTRINSICS)
    depth = read_depth(frames[0].depth_file)
    assert (
        depth.shape == (480, 640) and (depth == 0).any() and 0.3 < np.median(depth[depth > 0]) < 4.0
    )
    step = np.linalg.norm(frames[1].camera_to_world[:3, 3] - frames[0].camera_to_world[:3, 3])
    assert step < 0.1  # consecutive frames (every 2nd of the release) move a few cm


def test_dataset_name_from_synth_manifest_key(tmp_path):
    write_sequence(tmp_path / "stairs" / "seq-01", trajectory(2))
    (tmp_path / "dataset.json").write_text(
        json.dumps({"dataset": "synthetic-rgbdv2-like", "synthetic": True})
    )
    assert sevenscenes.read_7scenes(tmp_path)[0].dataset == "synthetic-rgbdv2-like"
    (tmp_path / "dataset.json").write_text("{broken")
    with pytest.raises(InputError, match="dataset.json: expected a JSON object"):
        sevenscenes.read_7scenes(tmp_path)
