"""The synthetic renderer: procedural RGB-D rooms rendered offline in the 7-Scenes raw layout.

A style (:mod:`.styles`) turns a seed into a :class:`~.scene.SceneSpec`: a room furnished
(:mod:`.seven_scenes`, :mod:`.stand_ins`) with primitives (:mod:`.layout`, :mod:`.furniture`)
textured from their local surface coordinates (:mod:`.textures`, :mod:`.pictures`), so a surface
point looks the same in every view. The renderer turns a spec into arrays (:mod:`.runtime`),
moves a camera along a smooth loop per sequence (:mod:`.trajectory`) and renders each frame
(:mod:`.render`): one open3d ray per pixel, Lambertian shading from point lights with ray-traced
shadows, mip-mapped texture lookup, optics blur, vignetting and sensor noise; depth is the ray's
z with Kinect-like noise and holes. :func:`synthesize` (:mod:`.write`) writes datasets of the
catalogue (:mod:`.catalogue`: datasets, scenes, splits, intrinsics) with render jobs
(:mod:`.jobs`) in worker processes; every random stream is keyed by seed and names (:mod:`.seeds`).

Image sizes are ``(H, W)``. Exported here: what the rest of the package tree reads (the
catalogue, :func:`frame_done`, :func:`synthesize`); the rendering parts are imported from their
modules.
"""

from mincd_bench.data.synthetic.catalogue import (
    GENERATOR,
    IMAGE_SIZE,
    SYNTH_DATASETS,
    VERSION,
    dataset_name,
    intrinsics,
    scene_names,
    scene_style,
    sequence_sizes,
    splits,
)
from mincd_bench.data.synthetic.jobs import frame_done
from mincd_bench.data.synthetic.write import synthesize

__all__ = [
    "GENERATOR",
    "IMAGE_SIZE",
    "SYNTH_DATASETS",
    "VERSION",
    "dataset_name",
    "frame_done",
    "intrinsics",
    "scene_names",
    "scene_style",
    "sequence_sizes",
    "splits",
    "synthesize",
]
