"""convert-weights: an official-layout 2D3D-MATR state dict maps onto our paper-profile MATR, loads
strictly, round-trips, and any unmapped or mis-shaped tensor fails loudly."""

from __future__ import annotations

import functools

import pytest
import torch

from mincd_bench.cli import main
from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.models import official_weights as ow
from mincd_bench.models.matr import Matr
from mincd_bench.models.trunk import read_trunk


def official_layout() -> dict[str, tuple[int, ...]]:
    """Names and shapes of ``MATR2D3D(cfg)`` of the official 7-Scenes experiment, written out from
    its model.py / image_backbone.py / point_backbone.py / fusion_module.py and vision3d's layers
    (GroupNorm everywhere, so every conv and linear keeps its bias)."""
    s: dict[str, tuple[int, ...]] = {}

    def conv_block(name, cin, cout, k, norm=True):  # vision3d ConvBlock(Conv2d)
        s[f"{name}.conv.weight"], s[f"{name}.conv.bias"] = (cout, cin, k, k), (cout,)
        if norm:
            s[f"{name}.norm.weight"], s[f"{name}.norm.bias"] = (cout,), (cout,)

    def basic_block(name, cin, cout, stride):
        conv_block(f"{name}.conv1", cin, cout, 3)
        conv_block(f"{name}.conv2", cout, cout, 3)
        if stride != 1:
            conv_block(f"{name}.identity", cin, cout, 3)

    b = 128  # image_backbone.init_dim
    conv_block("img_backbone.encoder1", 1, b, 7)
    for stage, (cin, cout) in {2: (b, b), 3: (b, 2 * b), 4: (2 * b, 4 * b)}.items():
        basic_block(f"img_backbone.encoder{stage}.0", cin, cout, 1 if stage == 2 else 2)
        basic_block(f"img_backbone.encoder{stage}.1", cout, cout, 1)
    conv_block("img_backbone.decoder4_1", 4 * b, 4 * b, 1, norm=False)
    for k, (lat_in, width, out) in {
        3: (2 * b, 4 * b, 2 * b),
        2: (b, 2 * b, b),
        1: (b, b, b),
    }.items():
        conv_block(f"img_backbone.decoder{k}_1", lat_in, width, 1, norm=False)
        conv_block(f"img_backbone.decoder{k}_2.0", width, width, 3)
        conv_block(f"img_backbone.decoder{k}_2.1", width, out, 3, norm=False)
    conv_block("img_backbone.out_proj", b, 128, 1, norm=False)

    def unary(name, cin, cout):  # UnaryBlockPackMode: Linear + GroupNormPackMode (.norm.norm)
        s[f"{name}.mlp.weight"], s[f"{name}.mlp.bias"] = (cout, cin), (cout,)
        s[f"{name}.norm.norm.weight"], s[f"{name}.norm.norm.bias"] = (cout,), (cout,)

    def kpconv_block(name, cin, cout):
        s[f"{name}.conv.weights"], s[f"{name}.conv.bias"], s[f"{name}.conv.kernel_points"] = (
            (15, cin, cout),
            (cout,),
            (15, 3),
        )
        s[f"{name}.norm.norm.weight"], s[f"{name}.norm.norm.bias"] = (cout,), (cout,)

    def residual(name, cin, cout):
        mid = cout // 4
        unary(f"{name}.unary1", cin, mid)
        kpconv_block(f"{name}.conv", mid, mid)
        unary(f"{name}.unary2", mid, cout)
        if cin != cout:
            unary(f"{name}.unary_shortcut", cin, cout)

    d = 64  # point_backbone.init_dim
    kpconv_block("pcd_backbone.encoder1_1", 1, d)
    blocks = {
        "1_2": (d, 2 * d),
        "2_1": (2 * d, 2 * d),
        "2_2": (2 * d, 4 * d),
        "2_3": (4 * d, 4 * d),
        "3_1": (4 * d, 4 * d),
        "3_2": (4 * d, 8 * d),
        "3_3": (8 * d, 8 * d),
        "4_1": (8 * d, 8 * d),
        "4_2": (8 * d, 16 * d),
        "4_3": (16 * d, 16 * d),
    }
    for key, (cin, cout) in blocks.items():
        residual(f"pcd_backbone.encoder{key}", cin, cout)
    unary("pcd_backbone.decoder3", 24 * d, 8 * d)
    unary("pcd_backbone.decoder2", 12 * d, 4 * d)
    unary("pcd_backbone.decoder1", 6 * d, 2 * d)
    s["pcd_backbone.out_proj.weight"], s["pcd_backbone.out_proj.bias"] = (128, 2 * d), (128,)

    h = 256
    for name, cin in {
        "img_emb_proj": 10 * 4 + 2,
        "pcd_emb_proj": 10 * 6 + 3,
        "img_in_proj": 512,
        "pcd_in_proj": 1024,
        "out_proj": h,
    }.items():
        s[f"transformer.{name}.weight"], s[f"transformer.{name}.bias"] = (h, cin), (h,)
    for i in range(6):
        p = f"transformer.transformer.{i}"
        for q in "qkv":
            s[f"{p}.attention.attention.{q}_token_layer.weight"] = (h, h)
            s[f"{p}.attention.attention.{q}_token_layer.bias"] = (h,)
        s[f"{p}.attention.linear.weight"], s[f"{p}.attention.linear.bias"] = (h, h), (h,)
        s[f"{p}.attention.norm.weight"], s[f"{p}.attention.norm.bias"] = (h,), (h,)
        s[f"{p}.output.expand.weight"], s[f"{p}.output.expand.bias"] = (2 * h, h), (2 * h,)
        s[f"{p}.output.squeeze.weight"], s[f"{p}.output.squeeze.bias"] = (h, 2 * h), (h,)
        s[f"{p}.output.norm.weight"], s[f"{p}.output.norm.bias"] = (h,), (h,)

    for k in (1, 2, 3):
        s[f"img_pyramid.latent_{k}.weight"], s[f"img_pyramid.latent_{k}.bias"] = (h, h, 1, 1), (h,)
    for k in (1, 2):
        basic_block(f"img_pyramid.downsample{k}", h, h, 2)
    return s


@functools.lru_cache(maxsize=1)
def _official() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {k: torch.randn(shape, generator=g) for k, shape in official_layout().items()}


@functools.lru_cache(maxsize=1)
def _ours() -> dict[str, torch.Tensor]:
    return Matr(load_config("paper")).state_dict()


def test_official_layout_converts_loads_strictly_and_round_trips():
    official = _official()
    state, names = ow.from_official(official, _ours())
    assert (
        len(official) == len(names) == len(state) == len(_ours()) == 389
    )  # one to one, every tensor
    model = Matr(load_config("paper"))
    model.load_state_dict(state, strict=True)
    back = ow.to_official(model.state_dict(), names)
    assert back.keys() == official.keys() and all(
        torch.equal(back[k], official[k]) for k in official
    )
    # spot checks of the renames
    assert names["img_backbone.decoder3_1.conv.weight"] == "image_backbone.lateral3.0.weight"
    assert (
        names["img_backbone.encoder3.0.identity.norm.bias"]
        == "image_backbone.encoder3.0.shortcut.1.bias"
    )
    assert (
        names["pcd_backbone.encoder1_1.conv.kernel_points"]
        == "point_backbone.stem.conv.kernel_points"
    )
    assert (
        names["pcd_backbone.encoder4_3.conv.norm.norm.weight"]
        == "point_backbone.encoders.3.2.conv.norm.weight"
    )
    assert names["pcd_backbone.decoder3.mlp.weight"] == "point_backbone.decoders.2.mlp.weight"
    assert (
        names["transformer.transformer.5.output.squeeze.weight"]
        == "transformer.layers.5.ffn.2.weight"
    )
    assert (
        names["img_pyramid.downsample2.conv2.conv.weight"]
        == "patch_pyramid.downsample.1.conv2.0.weight"
    )
    torch.testing.assert_close(
        state["point_backbone.encoders.1.0.conv.conv.weights"],
        official["pcd_backbone.encoder2_1.conv.conv.weights"],
        rtol=0,
        atol=0,
    )


def test_embedding_columns_are_reordered_to_our_feature_order():
    """vision3d: [x, sin(2^0 x), cos(2^0 x), sin(2^1 x), ...]; ours: [x, all sines, all cosines]."""
    from mincd_bench.models.transformer import FourierEmbedding

    x = torch.randn(5, 2, dtype=torch.float64)
    thetas = (
        x[:, None, :] * (2.0 ** torch.arange(10, dtype=torch.float64))[None, :, None]
    )  # (5, L, D)
    official_features = torch.cat(
        [x, torch.cat([thetas.sin(), thetas.cos()], -1).reshape(5, -1)], -1
    )
    w = torch.randn(256, 42, dtype=torch.float64).float()
    state, _ = ow.from_official({**_official(), "transformer.img_emb_proj.weight": w}, _ours())
    ours = state["transformer.img_pos.weight"].double()
    torch.testing.assert_close(
        FourierEmbedding(10)(x) @ ours.t(),
        official_features @ w.double().t(),
        rtol=1e-12,
        atol=1e-12,
    )
    assert ow.embedding_permutation(42, 2)[:6] == [0, 1, 2, 3, 6, 7]


def test_unmapped_or_misshaped_tensors_fail_loudly():
    official = dict(_official())
    official["img_backbone.extra_head.weight"] = torch.zeros(3)
    official["transformer.out_proj.weight"] = torch.zeros(256, 128)
    del official["pcd_backbone.out_proj.bias"]
    with pytest.raises(InputError) as err:
        ow.from_official(official, _ours())
    text = str(err.value)
    assert "4 problem(s)" in text and "img_backbone.extra_head.weight (3,): no rule maps it" in text
    assert (
        "transformer.out_proj.weight (256, 128) -> transformer.out.weight (256, 256): shape differs"
        in text
    )
    assert "point_backbone.out_proj.bias (128,): no official tensor fills it" in text
    assert "transformer.out.weight (256, 256): no official tensor fills it" in text


def test_cli_writes_a_trunk_file(tmp_path, capsys):
    src = tmp_path / "official.pth.tar"
    torch.save({"epoch": 20, "model": {f"module.{k}": v for k, v in _official().items()}}, src)
    assert main(["convert-weights", str(src), "--out", str(tmp_path / "our.ckpt")]) == 0
    assert "389 of 389 official tensors mapped onto all 389 of the model" in capsys.readouterr().out
    blob = read_trunk(tmp_path / "our.ckpt")
    assert torch.equal(
        blob["state_dict"]["transformer.out.weight"], _official()["transformer.out_proj.weight"]
    )
    torch.save({"model": {"img_backbone.encoder1.conv.weight": torch.zeros(1)}}, src)
    assert main(["convert-weights", str(src), "--out", str(tmp_path / "bad.ckpt")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("error: convert-weights: expected every tensor to map one to one")
        and "\n" not in err
    )
    assert not (tmp_path / "bad.ckpt").exists()
