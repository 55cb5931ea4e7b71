"""Model inputs (``model.inputs``): MATR's grey image and ones, or the paper's RGB and normals.

- ``matr`` (2D3D-MATR): the image is grey in [0, 1] minus its mean (1 channel); every point's
  feature is the constant 1.
- ``paper`` (MinCD-PnP's implementation paragraph: "an RGB image with surface normals and RGB point
  cloud with surface normals"): the image has 6 channels, R, G, B and the camera-frame normal
  (x, y, z; 0 where none, source ``data.image_normals``, :mod:`mincd_bench.data.normals`); the
  points have 7 features, MATR's constant 1, then R, G, B in [0, 1] and the unit normal in the cloud
  frame (estimated by ``data prepare``). The constant one stays first so that the trunk's point
  weights carry over (below); KPConv's "positive" neighbour count reads that channel (a colour and a
  signed normal could sum to <= 0 and drop a neighbour from the count).

The RGB channels are ``(c + g - L) / 255`` minus their own mean, where ``g`` is the grey image MATR
reads and ``L = 0.299 R + 0.587 G + 0.114 B``: their luminance is exactly MATR's grey minus its mean
(``g`` is ``L`` rounded to uint8, or a JPEG decoder's own luma; the shift is at most a few grey
levels). Hence ``expand_trunk``: a ``paper`` model started from the grey/ones trunk has the
first image convolution's RGB weights = the grey weights x (0.299, 0.587, 0.114), its normal
weights 0, the point stem's weights on the one = the trunk's, on colour and normal 0, and gives the
trunk's outputs at step 0 (``tests/models/test_inputs.py``). :func:`expand_trunk` is in
:mod:`mincd_bench.models.inputs`; this module holds the config and the samples' side.

``model.inputs: null`` is the method's (:data:`METHOD_INPUTS`); :func:`resolve_inputs` writes the
value in use into the config (and the widths it implies), so a run's id and record name it.
"""

from __future__ import annotations

import copy

import numpy as np

from mincd_bench.errors import InputError

INPUTS = ("matr", "paper")
METHOD_INPUTS = {"mincd": "paper", "matr_sn": "paper"}  # every other method: matr
IMAGE_CHANNELS = {"matr": 1, "paper": 6}
POINT_CHANNELS = {"matr": 1, "paper": 7}
LUMINANCE = (0.299, 0.587, 0.114)  # ITU-R BT.601, as OpenCV's RGB -> grey
# data.image_normals: null with paper inputs (the one source every dataset has here)
PAPER_NORMALS = "depth"


def resolve_inputs(cfg: dict, method: str) -> dict:
    """``cfg`` (a copy) with ``model.inputs`` and ``data.image_normals`` resolved for ``method``
    (null: :data:`METHOD_INPUTS`; the image normals of paper inputs: :data:`PAPER_NORMALS`) and, for
    paper inputs, ``model.image.in_channels`` = 6 and ``model.point.in_channels`` = 7. MATR's inputs
    leave the nulls as they are (a run's id stays what it was before the keys existed). A config
    without a ``model`` section is returned as it is."""
    from mincd_bench.data.normals import SOURCES

    model = cfg.get("model")
    if not isinstance(model, dict):
        return cfg
    out = copy.deepcopy(dict(cfg))
    inputs = model.get("inputs")
    if inputs is not None and inputs not in INPUTS:
        raise InputError(
            "config model.inputs", f"expected one of {', '.join(INPUTS)} or null, found {inputs!r}"
        )
    normals = (cfg.get("data") or {}).get("image_normals")
    if normals is not None and normals not in SOURCES:
        raise InputError(
            "config data.image_normals",
            f"expected one of {', '.join(SOURCES)} or null, found {normals!r}",
        )
    inputs = inputs or METHOD_INPUTS.get(method)
    if inputs == "paper":
        out["model"]["inputs"] = "paper"
        out["model"]["image"]["in_channels"] = IMAGE_CHANNELS["paper"]
        out["model"]["point"]["in_channels"] = POINT_CHANNELS["paper"]
        out.setdefault("data", {})["image_normals"] = normals or PAPER_NORMALS
    return out


def inputs_of(cfg) -> str:
    """``matr`` or ``paper``: the inputs a (resolved) config feeds the model."""
    return str((cfg.get("model") or {}).get("inputs") or "matr")


def normals_source(cfg) -> str:
    """The image normals' source a (resolved) config reads: ``none`` with MATR's inputs."""
    if inputs_of(cfg) != "paper":
        return "none"
    return str((cfg.get("data") or {}).get("image_normals") or PAPER_NORMALS)


def inputs_record(cfg) -> dict[str, str]:
    """What a run record keeps of its inputs:
    ``{"model": matr | paper, "image_normals": source, "line": :func:`describe`}``."""
    return {"model": inputs_of(cfg), "image_normals": normals_source(cfg), "line": describe(cfg)}


def describe(cfg) -> str:
    """One line for a run's start and record: the inputs and where their normals come from."""
    if inputs_of(cfg) != "paper":
        return "inputs matr (grey image minus its mean, constant-one point features)"
    return (
        f"inputs paper (RGB + image normals from {normals_source(cfg)}; points RGB + normals "
        f"estimated by data prepare, after MATR's constant one)"
    )


# ----------------------------------------------------------------------------- the samples


def paper_image(rgb: np.ndarray, gray: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
    """``(6, H, W)`` float32: the RGB channels (module docstring: their luminance is MATR's input
    ``gray / 255 - mean``) and the normal channels (0 where none or when ``normals`` is None).

    Args: rgb ``(H, W, 3)`` uint8; gray ``(H, W)`` uint8 (what MATR reads); normals
    ``(H, W, 3)``."""
    c = rgb.astype(np.float64)
    lum = c @ np.asarray(LUMINANCE, np.float64)
    c = (c + (gray.astype(np.float64) - lum)[..., None]) / 255.0
    c -= c.reshape(-1, 3).mean(0)
    n = np.zeros_like(c) if normals is None else np.asarray(normals, np.float64)
    return np.concatenate([c, n], axis=-1).transpose(2, 0, 1).astype(np.float32)


def paper_point_feats(colors: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(N, 7)`` float32: 1, R, G, B in [0, 1], the unit normal (cloud frame)."""
    ones = np.ones((len(colors), 1))
    return np.concatenate(
        [ones, np.asarray(colors, np.float64) / 255.0, np.asarray(normals, np.float64)], axis=1
    ).astype(np.float32)
