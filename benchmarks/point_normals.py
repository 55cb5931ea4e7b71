"""Accuracy of the prepared point normals against the normals of a mesh of the image's depth ->
results/bench/point_normals.{json,md}.

``data prepare`` estimates each fragment point's normal with open3d (PCA of a hybrid radius/kNN
neighbourhood, oriented towards the fragment's first camera; ``mincd_bench/data/prepare.py``). The
reference here is independent of it: the pair's own depth frame, area-averaged over blocks of
``--mesh-stride`` pixels (a block with an invalid pixel is invalid; at stride 4 the vertices are
about 1 cm apart at 1.5 m, the prepared voxel), triangulated on its pixel grid (two triangles per
2x2 block of valid pixels, none across a depth jump of more than
``mincd_bench.data.normals.DEPTH_JUMP`` of the depth), its vertex normals from open3d's
``compute_vertex_normals`` (area-weighted face normals). Each fragment point is moved into the
image's camera frame and matched to its nearest mesh vertex; points farther than ``--max-distance``
from every vertex (outside the frame's view, or in a hole) are left out.

Beside the stored normals, each row holds:

- ``reference_self``: the same PCA estimator run on the mesh's own vertices against the mesh
  normals, the reference's noise floor (a perfect point estimator cannot score far below it);
- ``max_nn <k>`` (``--max-nn``): the fragment's normals estimated again with a cap of k neighbours
  (same radius), to show what the cap costs.

Reported, pooled over the points of every pair and per pair: the angle between the two normals as
lines (``acos |n . m|``, in degrees: an estimator that fits the right plane but faces the other way
is counted by the share below, not as a 180 degree error), and the share of points whose two
normals point to opposite sides (``n . m < 0``).

Usage: python benchmarks/point_normals.py --data PREPARED [--splits train,val,test] [--limit 0]
       [--mesh-stride 4] [--max-distance 0.01] [--max-nn 64,128] [--out results/bench/point_normals]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench" / "point_normals"


def block_depth(
    depth: np.ndarray, intrinsics: np.ndarray, stride: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(depth (H // s, W // s), its intrinsics)``: the mean of each ``stride``-square block, 0
    where a block holds an invalid pixel."""
    import cv2

    if stride == 1:
        return depth, intrinsics
    h, w = depth.shape[0] // stride, depth.shape[1] // stride
    total = cv2.resize(depth, (w, h), interpolation=cv2.INTER_AREA)
    full = cv2.resize((depth > 0).astype(np.float64), (w, h), interpolation=cv2.INTER_AREA)
    k = np.asarray(intrinsics, np.float64).copy()
    k[:2, :2] /= stride
    k[:2, 2] = (k[:2, 2] + 0.5) / stride - 0.5
    return np.where(full > 1.0 - 1e-9, total / np.where(full > 0, full, 1.0), 0.0), k


def depth_mesh_normals(depth: np.ndarray, intrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (M, 3), unit vertex normals (M, 3))`` in the camera frame of a depth map
    ``(H, W)`` m (0 = invalid): the grid mesh of its valid pixels without triangles across depth
    jumps, normals turned towards the camera; vertices of no triangle are dropped."""
    import open3d as o3d

    from mincd_bench.data.normals import DEPTH_JUMP, pixel_rays

    h, w = depth.shape
    points = (pixel_rays(depth.shape, intrinsics) * depth[..., None]).reshape(-1, 3)
    index = np.arange(h * w).reshape(h, w)
    a, b, c, d = (
        index[:-1, :-1],
        index[:-1, 1:],
        index[1:, :-1],
        index[1:, 1:],
    )  # 2x2 block: a b / c d
    z = depth.ravel()
    tris = []
    for tri in ((a, c, b), (b, c, d)):
        tri = np.stack([t.ravel() for t in tri], 1)
        zt = z[tri]
        ok = (zt > 0).all(1) & ((zt.max(1) - zt.min(1)) <= DEPTH_JUMP * zt.min(1))
        tris.append(tri[ok])
    tris = np.concatenate(tris)
    used = np.unique(tris)
    remap = np.full(h * w, -1, np.int64)
    remap[used] = np.arange(len(used))
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(points[used]),
        o3d.utility.Vector3iVector(remap[tris].astype(np.int32)),
    )
    mesh.compute_vertex_normals()
    vertices = np.asarray(mesh.vertices)
    normals = np.asarray(mesh.vertex_normals)
    flip = (normals * vertices).sum(1) > 0
    normals[flip] *= -1.0
    return vertices, normals


def line_angles(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(acos |a . b| in degrees, a . b < 0)`` of unit normals row for row."""
    cos = (a * b).sum(1)
    return np.degrees(np.arccos(np.clip(np.abs(cos), 0.0, 1.0))), cos < 0


def pair_angles(
    pair, max_distance: float, stride: int, voxel: float, max_nn: list[int]
) -> dict[str, tuple]:
    """``{"stored" | "reference_self" | "max_nn <k>": (line angles, opposite sides)}`` of one pair:
    of its fragment points within ``max_distance`` of a vertex of its depth mesh
    (``reference_self``: of the mesh vertices)."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    from mincd_bench.data.io import read_depth
    from mincd_bench.data.prepare import NORMAL_MAX_NN, NORMAL_RADIUS_VOXELS

    cloud = np.load(pair.cloud_file).astype(np.float64)
    rot, t = pair.cloud_to_camera[:3, :3], pair.cloud_to_camera[:3, 3]
    points = cloud @ rot.T + t
    vertices, mesh_normals = depth_mesh_normals(
        *block_depth(read_depth(pair.depth_file).astype(np.float64), pair.intrinsics, stride)
    )
    dist, nearest = cKDTree(vertices).query(points, distance_upper_bound=max_distance)
    keep = np.isfinite(dist)
    reference = mesh_normals[nearest[keep]]
    out = {
        "stored": line_angles(
            np.load(pair.cloud_normal_file).astype(np.float64)[keep] @ rot.T, reference
        )
    }
    self_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vertices))
    self_pcd.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(
            radius=NORMAL_RADIUS_VOXELS * voxel, max_nn=NORMAL_MAX_NN
        )
    )
    self_pcd.orient_normals_towards_camera_location(np.zeros(3))  # the mesh's camera
    out["reference_self"] = line_angles(np.asarray(self_pcd.normals), mesh_normals)
    for k in max_nn:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        pcd.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS_VOXELS * voxel, max_nn=k)
        )
        pcd.orient_normals_towards_camera_location(
            np.zeros(3)
        )  # as data prepare: the fragment's first camera
        out[f"max_nn {k}"] = line_angles(np.asarray(pcd.normals)[keep] @ rot.T, reference)
    return out


def summarise(angles: np.ndarray, opposite: np.ndarray) -> dict:
    return {
        "points": int(len(angles)),
        "mean_deg": round(float(angles.mean()), 2),
        "median_deg": round(float(np.median(angles)), 2),
        "q90_deg": round(float(np.quantile(angles, 0.9)), 2),
        "within_10deg": round(float((angles <= 10.0).mean()), 4),
        "opposite_share": round(float(opposite.mean()), 4),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        required=True,
        help="a prepared folder (format 2), e.g. the real mini set prepared",
    )
    parser.add_argument("--splits", default="train,val,test")
    parser.add_argument(
        "--limit",
        type=int,
        default=0,
        help="at most this many pairs per split, evenly spread (0: all)",
    )
    parser.add_argument(
        "--mesh-stride", type=int, default=4, help="depth pixels per mesh vertex, each way"
    )
    parser.add_argument(
        "--max-distance", type=float, default=0.01, help="m from the nearest mesh vertex"
    )
    parser.add_argument(
        "--max-nn", default="64,128", help="neighbour caps to estimate again with (comma list)"
    )
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)

    from mincd_bench.data.prepare import NORMAL_MAX_NN, NORMAL_RADIUS_VOXELS
    from mincd_bench.data.prepared import load_pairs, require_point_attributes

    data = Path(args.data)
    voxel = float(json.loads((data / "prepare.json").read_text()).get("voxel") or 0.01)
    pairs = []
    for split in args.splits.split(","):
        got = load_pairs(data, split)
        if args.limit and len(got) > args.limit:
            got = [got[i] for i in np.linspace(0, len(got) - 1, args.limit).round().astype(int)]
        pairs += got
    require_point_attributes(pairs, data, "the point-normal benchmark")
    caps = [int(k) for k in args.max_nn.split(",") if k]
    pooled: dict[str, list] = {}
    rows = []
    for pair in pairs:
        got = pair_angles(pair, args.max_distance, args.mesh_stride, voxel, caps)
        for key, value in got.items():
            pooled.setdefault(key, []).append(value)
        rows.append({"pair": pair.pair_id, **{k: summarise(*v) for k, v in got.items()}})
        print(
            f"[point-normals] {pair.pair_id}: {rows[-1]['stored']['points']} points, stored mean "
            f"{rows[-1]['stored']['mean_deg']} deg, reference self "
            f"{rows[-1]['reference_self']['mean_deg']} deg",
            flush=True,
        )
    summary = {
        k: summarise(np.concatenate([a for a, _ in v]), np.concatenate([o for _, o in v]))
        for k, v in pooled.items()
    }
    record = {
        "data": data.name,
        "pairs": len(rows),
        "voxel_m": voxel,
        "mesh_stride": args.mesh_stride,
        "max_distance_m": args.max_distance,
        "radius_m": NORMAL_RADIUS_VOXELS * voxel,
        "prepared_max_nn": NORMAL_MAX_NN,
        "pooled": summary,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out_name = (
        args.out.resolve().relative_to(ROOT)
        if args.out.resolve().is_relative_to(ROOT)
        else args.out.name
    )
    limit = f" --splits {args.splits} --limit {args.limit}" if args.limit else ""
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    md = [
        f"# Prepared point normals against a depth mesh's normals ({data.name}, {len(rows)} pairs)",
        "",
        f"`python benchmarks/point_normals.py --data <{data.name}> --mesh-stride "
        f"{args.mesh_stride} --max-distance {args.max_distance}{limit} --out {out_name}` (method "
        f"in its docstring): the angle, as lines, between each fragment point's normal and the "
        f"vertex normal of the nearest vertex of a grid mesh of the pair's own depth frame (blocks "
        f"of {args.mesh_stride}x{args.mesh_stride} pixels), within {args.max_distance} m. PCA "
        f"radius {NORMAL_RADIUS_VOXELS * voxel:.3f} m; `data prepare` caps it at {NORMAL_MAX_NN} "
        f"neighbours (`stored`). `opposite`: share of points whose two normals face opposite "
        f"sides.",
        "",
        "| normals | points | mean deg | median deg | q90 deg | within 10 deg | opposite |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, row in summary.items():
        md.append(
            f"| {key} | {row['points']} | {row['mean_deg']} | {row['median_deg']} | "
            f"{row['q90_deg']} | {row['within_10deg']} | {row['opposite_share']} |"
        )
    args.out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print(f"[point-normals] wrote {args.out.with_suffix('.json')} and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
