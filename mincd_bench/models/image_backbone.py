"""2D3D-MATR's image side: a ResNet-FPN backbone and the post-transformer patch feature pyramid.

Every convolution is followed by GroupNorm + LeakyReLU(0.2) unless it is a projection (1x1
lateral convolutions and the last convolution of each decoder stage have neither), as in the
official ``image_backbone.py``. GroupNorm uses at most 32 groups with at least 8 channels per
group (vision3d's rule); widths too small for that rule (< 16 channels) fall back to one group.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from mincd_bench.errors import InputError

LEAKY_SLOPE = 0.2


def group_count(channels: int) -> int:
    """GroupNorm groups for ``channels``: the largest of 32, 16, 8, ... dividing it with >= 8
    channels each.

    Returns 1 when no such count exists (e.g. ``channels < 16``), where vision3d would refuse.
    """
    groups = 32
    while groups > 1:
        if channels % groups == 0 and channels // groups >= 8:
            return groups
        groups //= 2
    return 1


class ConvNormAct(nn.Sequential):
    """``Conv2d(k, stride, padding k//2)`` [+ GroupNorm] [+ LeakyReLU(0.2)]; the conv keeps its
    bias."""

    def __init__(
        self, cin: int, cout: int, kernel: int, stride: int = 1, norm: bool = True, act: bool = True
    ):
        layers: list[nn.Module] = [nn.Conv2d(cin, cout, kernel, stride=stride, padding=kernel // 2)]
        if norm:
            layers.append(nn.GroupNorm(group_count(cout), cout))
        if act:
            layers.append(nn.LeakyReLU(LEAKY_SLOPE))
        super().__init__(*layers)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 conv+GN (+act after the first), identity or a strided 3x3 conv+GN
    shortcut."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = ConvNormAct(cin, cout, 3, stride)
        self.conv2 = ConvNormAct(cout, cout, 3, act=False)
        self.shortcut = (
            nn.Identity()
            if stride == 1 and cin == cout
            else ConvNormAct(cin, cout, 3, stride, act=False)
        )
        self.act = nn.LeakyReLU(LEAKY_SLOPE)

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.shortcut(x) + self.conv2(self.conv1(x)))


def _up(x: Tensor, like: Tensor) -> Tensor:
    return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=True)


class ImageBackbone(nn.Module):
    """ResNet-FPN: encoder at 1/2, 1/2, 1/4, 1/8; decoder back to full resolution.

    Args (from ``cfg.model.image``):
        in_channels: image channels (1: grey minus mean).
        base_channels: width ``b`` at 1/2; 1/4 has ``2b``, 1/8 has ``4b``.
        coarse_channels: channels of the 1/8 output (a 1x1 projection of the ``4b`` map; the
            paper has ``4b = 512``, and any value works).
        fine_channels: channels of the full-resolution output.

    ``forward(image (B, in, H, W)) -> (coarse (B, coarse_channels, H8, W8), fine (B, fine_channels,
    H, W))`` with ``H8 = ceil(ceil(ceil(H/2)/2)/2)`` (and likewise ``W8``); any H, W >= 8 works.
    """

    def __init__(
        self, in_channels: int, base_channels: int, coarse_channels: int, fine_channels: int
    ):
        super().__init__()
        b, c = base_channels, coarse_channels
        self.encoder1 = ConvNormAct(in_channels, b, 7, stride=2)
        self.encoder2 = nn.Sequential(BasicBlock(b, b), BasicBlock(b, b))
        self.encoder3 = nn.Sequential(BasicBlock(b, 2 * b, stride=2), BasicBlock(2 * b, 2 * b))
        self.encoder4 = nn.Sequential(BasicBlock(2 * b, 4 * b, stride=2), BasicBlock(4 * b, 4 * b))
        self.lateral4 = ConvNormAct(4 * b, c, 1, norm=False, act=False)
        self.lateral3 = ConvNormAct(2 * b, c, 1, norm=False, act=False)
        self.decoder3 = nn.Sequential(
            ConvNormAct(c, c, 3), ConvNormAct(c, 2 * b, 3, norm=False, act=False)
        )
        self.lateral2 = ConvNormAct(b, 2 * b, 1, norm=False, act=False)
        self.decoder2 = nn.Sequential(
            ConvNormAct(2 * b, 2 * b, 3), ConvNormAct(2 * b, b, 3, norm=False, act=False)
        )
        self.lateral1 = ConvNormAct(b, b, 1, norm=False, act=False)
        self.decoder1 = nn.Sequential(
            ConvNormAct(b, b, 3), ConvNormAct(b, b, 3, norm=False, act=False)
        )
        self.out_proj = ConvNormAct(b, fine_channels, 1, norm=False, act=False)

    @classmethod
    def from_config(cls, cfg) -> ImageBackbone:
        """From ``cfg.model.image``."""
        return cls(cfg.in_channels, cfg.base_channels, cfg.coarse_channels, cfg.fine_channels)

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor]:
        if image.dim() != 4 or min(image.shape[-2:]) < 8:
            raise InputError(
                "ImageBackbone input",
                f"expected (B, C, H, W) with H, W >= 8, got {tuple(image.shape)}",
            )
        s1 = self.encoder1(image)  # 1/2
        s2 = self.encoder2(s1)  # 1/2
        s3 = self.encoder3(s2)  # 1/4
        s4 = self.encoder4(s3)  # 1/8
        coarse = self.lateral4(s4)
        x = self.decoder3(self.lateral3(s3) + _up(coarse, s3))
        x = self.decoder2(self.lateral2(s2) + _up(x, s2))
        x = self.lateral1(s1) + x  # s1 and s2 share the 1/2 resolution
        fine = self.out_proj(self.decoder1(_up(x, image)))
        return coarse, fine


class PatchFeaturePyramid(nn.Module):
    """Multi-scale image patch features from the transformer's token map (2D3D-MATR's
    ``FeaturePyramid``).

    Level 0 is the token map itself; each further level halves it with a strided BasicBlock
    (output size ``ceil(n / 2)``); every level gets its own 1x1 projection.

    ``forward(tokens (B, d, h, w)) -> [ (B, d, h_l, w_l) for each level ]``.
    """

    def __init__(self, channels: int, num_levels: int):
        super().__init__()
        if num_levels < 1:
            raise InputError("model.matching.patch_scales", "expected at least one patch scale")
        self.latents = nn.ModuleList(nn.Conv2d(channels, channels, 1) for _ in range(num_levels))
        self.downsample = nn.ModuleList(
            BasicBlock(channels, channels, stride=2) for _ in range(num_levels - 1)
        )

    def forward(self, tokens: Tensor) -> list[Tensor]:
        maps = [tokens]
        for block in self.downsample:
            maps.append(block(maps[-1]))
        return [latent(x) for latent, x in zip(self.latents, maps, strict=False)]
