"""Prepared format 3: every pair's cloud has its colours (the frames' own, fused with the depth's
validity mask) and unit normals facing the first camera, row for row; a format-1 set read with the
paper's inputs is one error line that names the prepare to rerun; a format-2 set (normals from 16
neighbours) is upgraded in place by that rerun, its normals estimated again and nothing else redone.
(The normals' accuracy on dense clouds: tests/data/test_normals.py; this 64 x 48 room is ~4 cm per
pixel, coarser than their radius.)"""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from mincd_bench.cli import main
from mincd_bench.data import prepare
from mincd_bench.data.io import read_color, read_depth
from mincd_bench.data.prepared import load_pairs
from mincd_bench.geometry.camera import depth_to_points
from tests.data.box_room import K, make_dataset

SMALL = prepare.PrepareOptions(
    fragment_frames=4, voxel=0.0, val_every=0
)  # voxel 0: one point per valid pixel


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> tuple[Path, Path]:
    raw = make_dataset(tmp_path_factory.mktemp("raw") / "boxroom", scenes=("chess",), frames=8)
    dst = tmp_path_factory.mktemp("prep") / "out"
    prepare.prepare_dataset(raw, dst, SMALL)
    return raw, dst


def test_format_2_clouds_carry_the_frames_colours_and_normals(prepared):
    raw, dst = prepared
    pairs = load_pairs(dst, "train") + load_pairs(dst, "test")
    entries = pickle.loads((dst / "metadata" / "train.pkl").read_bytes())
    assert entries[0]["format_version"] == prepare.PREPARED_FORMAT == 3
    assert len(pairs) == 4
    for pair in pairs:
        assert (
            pair.format_version == 3 and pair.image_normal_file is None
        )  # the box room has no normal maps
        cloud, colors, normals = (
            np.load(p) for p in (pair.cloud_file, pair.cloud_color_file, pair.cloud_normal_file)
        )
        assert pair.cloud_color_file.name == pair.cloud_file.name.replace(".npy", ".color.npy")
        assert pair.cloud_normal_file.name == pair.cloud_file.name.replace(".npy", ".normal.npy")
        assert (
            colors.dtype == np.uint8
            and normals.dtype == np.float32
            and colors.shape == normals.shape == cloud.shape
        )
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6, rtol=0)
        assert np.all(
            (normals.astype(np.float64) * cloud).sum(1) <= 1e-6
        )  # facing the first camera (the origin)
        # voxel 0: the rows are the fragment's valid pixels, frame by frame; each has its frame's
        # colour
        first = 0
        for frame in _fragment_frames(raw, dst, pair):
            depth = read_depth(frame.with_name(frame.name.replace(".color.png", ".depth.png")))
            rgb = read_color(frame)
            _, pixels = depth_to_points(depth, K)
            rows = slice(first, first + len(pixels))
            np.testing.assert_array_equal(colors[rows], rgb[pixels[:, 1], pixels[:, 0]])
            first += len(pixels)
        assert first == len(cloud)


def _paper_run_error(data: Path, capsys) -> str:
    """The stderr of a smoke +MinCD-Net run (paper inputs) on ``data``, which must exit 2."""
    argv = ["run", "--method", "mincd", "--train", "chess", "--test", "chess", "--data", str(data)]
    assert main(argv + ["--profile", "smoke", "--accelerator", "cpu"]) == 2
    return capsys.readouterr().err.strip()


def _fragment_frames(raw: Path, dst: Path, pair) -> list[Path]:
    """The raw colour files of ``pair``'s fragment frames, in order (from its metadata entry)."""
    for split in ("train", "val", "test"):
        for entry in pickle.loads((dst / "metadata" / f"{split}.pkl").read_bytes()):
            if entry["pair_id"] == pair.pair_id:
                seq = raw / pair.scene / entry["seq_name"]
                return [seq / f"frame-{i}.color.png" for i in entry["frame_ids"]]
    raise AssertionError(f"no entry for {pair.pair_id}")


def test_a_format_1_set_read_with_the_papers_inputs_is_one_error_naming_the_prepare_to_rerun(
    prepared, tmp_path, results_dir, capsys
):
    _, dst = prepared
    old = tmp_path / "old"
    shutil.copytree(dst, old)
    for split in ("train", "val", "test"):
        path = old / "metadata" / f"{split}.pkl"
        entries = pickle.loads(path.read_bytes())
        for e in entries:
            for key in ("format_version", "cloud_color_file", "cloud_normal_file"):
                e.pop(key, None)
        path.write_bytes(pickle.dumps(entries))
    assert {p.format_version for p in load_pairs(old, "train")} == {1}
    err = _paper_run_error(old, capsys)
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith(
        f"error: {old}: expected prepared pairs with point colours and normals (prepared format 3) "
        f"for model.inputs=paper, found 2 of 2 pairs of format 1 (points only); rerun "
        f"`mincd-bench data prepare "
    )
    assert err.endswith(f" --out {old}` (it adds them in place) or use model.inputs=matr")


def _as_format_2(dst: Path) -> None:
    """``dst`` made to look prepared at format 2: every record, entry and prepare.json says 2, and
    each normal file holds zeros (so that an upgrade that skipped one shows)."""
    for record_path in (dst / "index").rglob("*.json"):
        record = json.loads(record_path.read_text())
        if record.get("entry"):
            record["entry"]["format_version"] = 2
            np.save(
                dst / "data" / record["entry"]["cloud_normal_file"],
                np.zeros_like(np.load(dst / "data" / record["entry"]["cloud_normal_file"])),
            )
        record_path.write_text(json.dumps(record, sort_keys=True))
    for split in ("train", "val", "test"):
        path = dst / "metadata" / f"{split}.pkl"
        entries = pickle.loads(path.read_bytes())
        for e in entries:
            e["format_version"] = 2
        path.write_bytes(pickle.dumps(entries))
    params = json.loads((dst / "prepare.json").read_text())
    (dst / "prepare.json").write_text(json.dumps({**params, "format_version": 2}))


def test_a_format_2_set_is_refused_for_the_papers_inputs_then_upgraded_in_place_normals_only(
    prepared, tmp_path, results_dir, capsys
):
    raw, dst = prepared
    old = tmp_path / "old"
    shutil.copytree(dst, old)
    _as_format_2(old)
    err = _paper_run_error(old, capsys)
    assert "\n" not in err and err.startswith(
        f"error: {old}: expected prepared pairs with point colours and normals (prepared format 3) "
        f"for model.inputs=paper, found 2 of 2 pairs of format 2 (normals from 16 neighbours); "
        "rerun `mincd-bench data prepare "
    )
    assert err.endswith(
        f" --out {old}` (it estimates the normals again in place) or use model.inputs=matr"
    )
    # the parameter check of a rerun: an upgrade, prepare.json left naming format 2 until the run
    # completes
    params = json.loads((old / "prepare.json").read_text())
    assert prepare._check_params(old, {**params, "format_version": 3}) is True
    assert json.loads((old / "prepare.json").read_text())["format_version"] == 2
    clouds = sorted((old / "data").rglob("cloud-*[0-9].npy"))
    kept = {
        p: (p.stat().st_mtime_ns, p.read_bytes(), p.with_suffix(".color.npy").read_bytes())
        for p in clouds
    }
    prepare.prepare_dataset(raw, old, SMALL)
    pairs = load_pairs(old, "train") + load_pairs(old, "test")
    assert {p.format_version for p in pairs} == {3}
    assert json.loads((old / "prepare.json").read_text())["format_version"] == 3
    for p, (mtime, cloud, colors) in kept.items():  # the points and colours were not fused again
        assert (p.stat().st_mtime_ns, p.read_bytes(), p.with_suffix(".color.npy").read_bytes()) == (
            mtime,
            cloud,
            colors,
        )
    for pair in pairs:  # the normals: those of a fresh format-3 prepare, bit for bit
        fresh = dst / "data" / pair.cloud_normal_file.relative_to(old / "data")
        assert np.load(pair.cloud_normal_file).tobytes() == np.load(fresh).tobytes()
        np.testing.assert_array_equal(
            np.load(pair.cloud_normal_file),
            prepare.estimate_normals(np.load(pair.cloud_file), SMALL.voxel),
        )
