"""Official 2D3D-MATR weights (vision3d layout) <-> our :class:`~mincd_bench.models.matr.Matr`.

The official release (``experiments/2d3dmatr.*/model.py``: ``MATR2D3D`` with ``img_backbone``,
``pcd_backbone``, ``transformer``, ``img_pyramid``; vision3d's ``ConvBlock``, ``KPConvBlock``,
``KPResidualBlock``, ``UnaryBlockPackMode``, ``TransformerLayer``) has the same layers as ours
under other names. Every official tensor is renamed by exactly one rule of :data:`RULES`:

- image side: a ``ConvBlock``'s ``conv`` / ``norm`` -> our ``Sequential`` indices ``0`` / ``1``;
  ``identity`` -> ``shortcut``; ``decoder<k>_1`` -> ``lateral<k>``, ``decoder<k>_2`` ->
  ``decoder<k>``; ``img_pyramid.latent_<k>`` / ``downsample<k>`` -> ``patch_pyramid.latents.<k-1>``
  / ``downsample.<k-1>``;
- point side: ``encoder1_1`` -> ``stem``, ``encoder1_2`` -> ``encoders.0.0``, ``encoder<s>_<j>``
  (s >= 2) -> ``encoders.<s-1>.<j-1>``, ``decoder<d>`` -> ``decoders.<d-1>``; the pack-mode
  GroupNorm wrapper ``norm.norm`` -> ``norm``; the KPConv ``kernel_points`` buffers are copied (the
  weights belong to those kernel positions);
- transformer: ``transformer.<i>.attention.attention.<q|k|v>_token_layer`` ->
  ``layers.<i>.attention.<q|k|v>``, ``attention.linear`` / ``attention.norm`` -> ``attn_out`` /
  ``attn_norm``, ``output.expand`` / ``squeeze`` / ``norm`` -> ``ffn.0`` / ``ffn.2`` / ``ffn_norm``,
  ``<img|pcd>_in_proj`` -> ``<img|pcd>_in``, ``out_proj`` -> ``out``, ``<img|pcd>_emb_proj`` ->
  ``<img|pcd>_pos`` with the input columns permuted: vision3d's Fourier embedding is
  ``[x, sin(2^0 x), cos(2^0 x), sin(2^1 x), ...]`` (per frequency), ours
  ``[x, sin(2^l x) for all l, cos(2^l x) for all l]``.

:func:`from_official` fails (InputError) on any official tensor no rule maps, on a rename to a
name our model does not have, on a shape mismatch, and on any of our tensors left unfilled;
:func:`to_official` inverts it exactly.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor

from mincd_bench.errors import InputError

_WHERE = "convert-weights"


def _conv_block(suffix: str) -> str:
    """A vision3d ``ConvBlock`` (conv, norm) path inside the image side -> our ``Sequential``
    path."""
    suffix = re.sub(r"\bidentity\b", "shortcut", suffix)
    suffix = re.sub(r"\.conv\.(weight|bias)$", r".0.\1", suffix)
    return re.sub(r"\.norm\.(weight|bias)$", r".1.\1", suffix)


def _encoder(stage: str, block: str) -> str:
    s, j = int(stage), int(block)
    return "stem" if (s, j) == (1, 1) else "encoders.0.0" if s == 1 else f"encoders.{s - 1}.{j - 1}"


# (official name regex, our name from the match); the first full match applies
RULES: list[tuple[str, Callable[[re.Match], str]]] = [
    (
        r"img_backbone\.encoder1\.(conv|norm)\.(weight|bias)",
        lambda m: f"image_backbone.encoder1.{'0' if m[1] == 'conv' else '1'}.{m[2]}",
    ),
    (
        r"img_backbone\.(encoder[234]\.\d\..+)",
        lambda m: "image_backbone." + _conv_block("." + m[1])[1:],
    ),
    (
        r"img_backbone\.decoder(\d)_1\.conv\.(weight|bias)",
        lambda m: f"image_backbone.lateral{m[1]}.0.{m[2]}",
    ),
    (
        r"img_backbone\.decoder(\d)_2\.(\d\..+)",
        lambda m: f"image_backbone.decoder{m[1]}." + _conv_block("." + m[2])[1:],
    ),
    (r"img_backbone\.out_proj\.conv\.(weight|bias)", lambda m: f"image_backbone.out_proj.0.{m[1]}"),
    (
        r"img_pyramid\.latent_(\d)\.(weight|bias)",
        lambda m: f"patch_pyramid.latents.{int(m[1]) - 1}.{m[2]}",
    ),
    (
        r"img_pyramid\.downsample(\d)\.(.+)",
        lambda m: f"patch_pyramid.downsample.{int(m[1]) - 1}." + _conv_block("." + m[2])[1:],
    ),
    (
        r"pcd_backbone\.encoder(\d)_(\d)\.(.+)",
        lambda m: f"point_backbone.{_encoder(m[1], m[2])}." + m[3].replace("norm.norm.", "norm."),
    ),
    (
        r"pcd_backbone\.decoder(\d)\.(.+)",
        lambda m: f"point_backbone.decoders.{int(m[1]) - 1}." + m[2].replace("norm.norm.", "norm."),
    ),
    (r"pcd_backbone\.out_proj\.(weight|bias)", lambda m: f"point_backbone.out_proj.{m[1]}"),
    (
        r"transformer\.transformer\.(\d+)\.attention\.attention\.([qkv])_token_layer\.(weight|bias)",
        lambda m: f"transformer.layers.{m[1]}.attention.{m[2]}.{m[3]}",
    ),
    (
        r"transformer\.transformer\.(\d+)\.(attention\.linear|attention\.norm|output\.expand|output\.squeeze|"
        r"output\.norm)\.(weight|bias)",
        lambda m: (
            f"transformer.layers.{m[1]}."
            + {
                "attention.linear": "attn_out",
                "attention.norm": "attn_norm",
                "output.expand": "ffn.0",
                "output.squeeze": "ffn.2",
                "output.norm": "ffn_norm",
            }[m[2]]
            + f".{m[3]}"
        ),
    ),
    (r"transformer\.(img|pcd)_emb_proj\.(weight|bias)", lambda m: f"transformer.{m[1]}_pos.{m[2]}"),
    (r"transformer\.(img|pcd)_in_proj\.(weight|bias)", lambda m: f"transformer.{m[1]}_in.{m[2]}"),
    (r"transformer\.out_proj\.(weight|bias)", lambda m: f"transformer.out.{m[1]}"),
]

_EMBEDDING_WEIGHTS = re.compile(r"transformer\.(img|pcd)_emb_proj\.weight")


def rename(official: str) -> str | None:
    """Our name for an official tensor name, or None when no rule applies."""
    for pattern, target in RULES:
        match = re.fullmatch(pattern, official)
        if match:
            return target(match)
    return None


def embedding_permutation(columns: int, dims: int) -> list[int]:
    """Our embedding feature ``c`` is the official feature ``perm[c]`` (``dims`` = 2 pixels, 3
    points)."""
    if columns % dims or (columns // dims - 1) % 2:
        raise InputError(
            _WHERE, f"expected a Fourier embedding of {dims} (2L + 1) features, found {columns}"
        )
    length = (columns // dims - 1) // 2
    sines = [dims + 2 * dims * k + d for k in range(length) for d in range(dims)]
    return list(range(dims)) + sines + [s + dims for s in sines]


def _embedding_dims(official: str) -> int:
    return 2 if official.startswith("transformer.img") else 3


def official_state(blob) -> dict[str, Tensor]:
    """The model tensors of a loaded official checkpoint: vision3d saves
    ``{"model": state_dict, ...}``; a bare state dict and a ``state_dict`` key are accepted too; a
    ``module.`` prefix is dropped."""
    state = blob
    if isinstance(blob, dict):
        for key in ("model", "state_dict"):
            if isinstance(blob.get(key), dict):
                state = blob[key]
                break
    if (
        not isinstance(state, dict)
        or not state
        or not all(isinstance(v, Tensor) for v in state.values())
    ):
        raise InputError(
            _WHERE, "expected an official 2D3D-MATR checkpoint (a dict with a 'model' state dict)"
        )
    return {k[7:] if k.startswith("module.") else k: v for k, v in state.items()}


def from_official(
    official: dict[str, Tensor], ours: dict[str, Tensor]
) -> tuple[dict[str, Tensor], dict[str, str]]:
    """Official tensors -> ``(state dict in our names, {official name: our name})``.

    ``ours`` is our model's state dict (names and shapes to fill). Raises InputError listing every
    unmapped official tensor, rename to an unknown name, shape mismatch and unfilled tensor of ours.
    """
    out: dict[str, Tensor] = {}
    names: dict[str, str] = {}
    problems: list[str] = []
    for name, tensor in official.items():
        target = rename(name)
        if target is None:
            problems.append(f"{name} {tuple(tensor.shape)}: no rule maps it")
            continue
        if target not in ours:
            problems.append(f"{name} -> {target}: our model has no such tensor")
            continue
        if target in out:
            problems.append(f"{name} -> {target}: already filled by another official tensor")
            continue
        if tuple(tensor.shape) != tuple(ours[target].shape):
            problems.append(
                f"{name} {tuple(tensor.shape)} -> {target} {tuple(ours[target].shape)}: shape "
                f"differs"
            )
            continue
        value = tensor.detach().clone()
        if _EMBEDDING_WEIGHTS.fullmatch(name):
            value = value[:, embedding_permutation(value.shape[1], _embedding_dims(name))]
        out[target] = value.to(ours[target].dtype)
        names[name] = target
    problems += [
        f"{k} {tuple(v.shape)}: no official tensor fills it"
        for k, v in ours.items()
        if k not in out
    ]
    if problems:
        shown = "; ".join(problems[:6]) + (
            f"; and {len(problems) - 6} more" if len(problems) > 6 else ""
        )
        raise InputError(
            _WHERE, f"expected every tensor to map one to one ({len(problems)} problem(s)): {shown}"
        )
    return out, names


def to_official(ours: dict[str, Tensor], names: dict[str, str]) -> dict[str, Tensor]:
    """The inverse of :func:`from_official` for the ``names`` it returned."""
    out = {}
    for official, target in names.items():
        value = ours[target].detach().clone()
        if _EMBEDDING_WEIGHTS.fullmatch(official):
            back = torch.empty_like(value)
            back[:, embedding_permutation(value.shape[1], _embedding_dims(official))] = value
            value = back
        out[official] = value
    return out


def convert_file(source: str | Path, destination: str | Path, profile: str = "paper") -> dict:
    """Official checkpoint -> a ``train.init`` trunk file (float32) for ``profile``; returns a
    summary."""
    from mincd_bench.atomic import atomic_path
    from mincd_bench.config import load_config
    from mincd_bench.models.matr import Matr
    from mincd_bench.models.trunk import TRUNK_FORMAT

    source = Path(source)
    if not source.is_file():
        raise InputError(source, "expected an official 2D3D-MATR checkpoint (.pth.tar)")
    try:
        blob = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is the same user error
        raise InputError(source, f"expected a torch checkpoint ({type(err).__name__})") from None
    official = official_state(blob)
    model = Matr(load_config(profile))
    state, names = from_official(official, model.state_dict())
    model.load_state_dict(state, strict=True)
    with atomic_path(destination) as tmp:
        torch.save(
            {
                "format": TRUNK_FORMAT,
                "state_dict": state,
                "neighbor_limits": [],
                "profile": profile,
                "source": str(source.resolve()),
                "converted_from": "official 2D3D-MATR",
            },
            tmp,
        )
    return {
        "official_tensors": len(official),
        "mapped": len(names),
        "model_tensors": len(state),
        "parameters": sum(v.numel() for v in state.values()),
    }
