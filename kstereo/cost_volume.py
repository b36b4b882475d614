r"""Cost volumes over a disparity range: group-wise correlation, soft-argmin regression, 3-D aggregation.

IGEV-Stereo (Xu et al., CVPR 2023) builds a group-wise correlation volume at 1/4 resolution,

$$
V[b, g, d, h, x] = \frac{G}{C} \sum_{c \in \text{group } g} f_L[b, c, h, x] \, f_R[b, c, h, x - d],
\qquad d = 0, \dots, D - 1,
$$

(zero where $x - d < 0$), aggregates it with a 3-D hourglass whose every scale is re-weighted by a
channel attention computed from the left image's features (`FeatureAtt`), and regresses an initial
disparity from the aggregated volume by soft-argmin (the expectation of the disparity index under a
softmax over $d$).

Convention:
    Volumes are ``(B, C, D, H, W)``: channels, then disparity (index ``d`` is a disparity of ``d`` pixels
    at the volume's resolution), then image rows and columns. Disparities are positive (left view).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from kornia.core.check import KORNIA_CHECK_SHAPE
from torch import Tensor, nn

__all__ = [
    "ConvNormAct",
    "DisparityRegression",
    "FeatureAtt",
    "GroupwiseCorrelationVolume",
    "Hourglass3D",
    "build_gwc_volume",
    "disparity_regression",
    "feature_attention",
    "soft_argmin",
]

_NORMS = ("batch", "instance", "none")


class ConvNormAct(nn.Module):
    """A 2-D or 3-D convolution (or transposed convolution) without bias, a norm and a LeakyReLU.

    IGEV-Stereo's ``BasicConv`` (batch norm) and ``BasicConv_IN`` (instance norm without affine
    parameters); the LeakyReLU has PyTorch's default slope 0.01.

    Args:
        in_channels: input channels.
        out_channels: output channels.
        kernel_size: kernel size (the same along every axis).
        stride: stride.
        padding: padding.
        dims: 2 or 3.
        transposed: a transposed convolution (upsampling).
        norm: ``"batch"``, ``"instance"`` or ``"none"``.
        act: apply the LeakyReLU.

    Shape:
        - Input: $(B, C_{in}, *)$ with 2 or 3 spatial axes
        - Output: $(B, C_{out}, *)$

    Examples:
        >>> ConvNormAct(8, 16, 3, stride=2, padding=1, dims=3)(torch.rand(1, 8, 4, 8, 8)).shape
        torch.Size([1, 16, 2, 4, 4])
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int = 1,
        dims: int = 2,
        transposed: bool = False,
        norm: str = "batch",
        act: bool = True,
    ) -> None:
        super().__init__()
        if dims not in (2, 3):
            raise ValueError(f"ConvNormAct: dims must be 2 or 3, got {dims!r}")
        if norm not in _NORMS:
            raise ValueError(f"ConvNormAct: norm must be one of {_NORMS}, got {norm!r}")
        conv: type[nn.Module]
        if transposed:
            conv = nn.ConvTranspose3d if dims == 3 else nn.ConvTranspose2d
        else:
            conv = nn.Conv3d if dims == 3 else nn.Conv2d
        self.conv = conv(in_channels, out_channels, kernel_size, stride=stride, padding=padding, bias=False)
        self.norm: nn.Module
        if norm == "batch":
            self.norm = nn.BatchNorm3d(out_channels) if dims == 3 else nn.BatchNorm2d(out_channels)
        elif norm == "instance":
            self.norm = nn.InstanceNorm3d(out_channels) if dims == 3 else nn.InstanceNorm2d(out_channels)
        else:
            self.norm = nn.Identity()
        self.act = nn.LeakyReLU() if act else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        """Convolution, norm, activation."""
        return self.act(self.norm(self.conv(x)))


def build_gwc_volume(f_left: Tensor, f_right: Tensor, max_disparity: int, groups: int) -> Tensor:
    """Group-wise correlation volume: per channel group, the mean product of left and shifted right features.

    Args:
        f_left: left features.
        f_right: right features, the same shape.
        max_disparity: number of disparities ``D`` (``0 .. D - 1`` pixels at the features' resolution;
            IGEV-Stereo: 192 / 4 = 48).
        groups: channel groups ``G``; ``C`` must be a multiple of it (IGEV-Stereo: 8).

    Returns:
        ``V[b, g, d, h, x] = mean over the channels c of group g of f_left[b, c, h, x] · f_right[b, c, h, x - d]``,
        zero where ``x < d``.

    Shape:
        - f_left, f_right: $(B, C, H, W)$
        - Output: $(B, G, D, H, W)$

    Examples:
        >>> f = torch.ones(1, 4, 1, 3)
        >>> build_gwc_volume(f, 2 * f, max_disparity=2, groups=2)[0, 0, :, 0]
        tensor([[2., 2., 2.],
                [0., 2., 2.]])
    """
    KORNIA_CHECK_SHAPE(f_left, ["B", "C", "H", "W"], msg="f_left: expected (B, C, H, W) features")
    if f_right.shape != f_left.shape:
        raise ValueError(f"f_right: expected the shape of f_left {tuple(f_left.shape)}, got {tuple(f_right.shape)}")
    if not isinstance(groups, int) or groups < 1 or f_left.shape[1] % groups:
        raise ValueError(f"groups must be a positive divisor of the {f_left.shape[1]} channels, got {groups!r}")
    if not isinstance(max_disparity, int) or max_disparity < 1:
        raise ValueError(f"max_disparity must be a positive int, got {max_disparity!r}")
    return _gwc_volume(f_left, f_right, max_disparity, groups)


def _gwc_volume(f_left: Tensor, f_right: Tensor, max_disparity: int, groups: int) -> Tensor:
    b, c, h, w = f_left.shape
    volume = f_left.new_zeros(b, groups, max_disparity, h, w)
    for d in range(min(max_disparity, w)):
        product = f_left[..., d:] * f_right[..., : w - d]
        volume[:, :, d, :, d:] = product.view(b, groups, c // groups, h, w - d).mean(dim=2)
    return volume


class GroupwiseCorrelationVolume(nn.Module):
    """Module form of `build_gwc_volume`, holding the disparity count and the groups.

    Args:
        max_disparity: number of disparities at the features' resolution.
        groups: channel groups.

    Shape:
        - f_left, f_right: $(B, C, H, W)$
        - Output: $(B, G, D, H, W)$

    Examples:
        >>> GroupwiseCorrelationVolume(12, 8)(torch.rand(1, 16, 4, 20), torch.rand(1, 16, 4, 20)).shape
        torch.Size([1, 8, 12, 4, 20])
    """

    def __init__(self, max_disparity: int = 48, groups: int = 8) -> None:
        super().__init__()
        self.max_disparity, self.groups = max_disparity, groups

    def forward(self, f_left: Tensor, f_right: Tensor) -> Tensor:
        """Build the volume of a feature pair."""
        return build_gwc_volume(f_left, f_right, self.max_disparity, self.groups)

    def extra_repr(self) -> str:
        """Arguments shown in ``repr``."""
        return f"max_disparity={self.max_disparity}, groups={self.groups}"


def disparity_regression(probabilities: Tensor) -> Tensor:
    """Expected disparity index under per-pixel probabilities over the disparity axis.

    Args:
        probabilities: a distribution over ``D`` disparities per pixel (e.g. a softmax over the axis).

    Returns:
        ``sum_d d · p[b, d, h, w]``, in pixels of the volume's resolution.

    Shape:
        - probabilities: $(B, D, H, W)$
        - Output: $(B, 1, H, W)$

    Examples:
        >>> p = torch.tensor([0.0, 0.5, 0.5]).view(1, 3, 1, 1)
        >>> disparity_regression(p).flatten()
        tensor([1.5000])
    """
    KORNIA_CHECK_SHAPE(probabilities, ["B", "D", "H", "W"], msg="probabilities: expected (B, D, H, W)")
    return _regression(probabilities)


def _regression(probabilities: Tensor) -> Tensor:
    d = probabilities.shape[1]
    values = torch.arange(d, dtype=probabilities.dtype, device=probabilities.device).view(1, d, 1, 1)
    return torch.sum(probabilities * values, 1, keepdim=True)


def soft_argmin(logits: Tensor) -> Tensor:
    """Soft-argmin disparity: the expected index under a softmax over the disparity axis.

    ``logits`` are scores (higher: more likely), i.e. minus a matching cost, as IGEV-Stereo's classifier
    predicts them; the result is differentiable and sub-pixel.

    Shape:
        - logits: $(B, D, H, W)$
        - Output: $(B, 1, H, W)$

    Examples:
        >>> logits = torch.tensor([0.0, 10.0, 10.0, 0.0]).view(1, 4, 1, 1)
        >>> round(soft_argmin(logits).item(), 3)
        1.5
    """
    KORNIA_CHECK_SHAPE(logits, ["B", "D", "H", "W"], msg="logits: expected (B, D, H, W)")
    return _regression(F.softmax(logits, dim=1))


class DisparityRegression(nn.Module):
    """Module form of `soft_argmin`.

    Shape:
        - logits: $(B, D, H, W)$
        - Output: $(B, 1, H, W)$

    Examples:
        >>> DisparityRegression()(torch.zeros(1, 3, 2, 2))[0, 0]
        tensor([[1., 1.],
                [1., 1.]])
    """

    def forward(self, logits: Tensor) -> Tensor:
        """Soft-argmin over the disparity axis."""
        return soft_argmin(logits)


def feature_attention(volume: Tensor, logits: Tensor) -> Tensor:
    """Re-weight the channels of a cost volume per pixel: ``volume · sigmoid(logits)``, the same for every ``d``.

    Shape:
        - volume: $(B, C, D, H, W)$
        - logits: $(B, C, H, W)$
        - Output: $(B, C, D, H, W)$

    Examples:
        >>> feature_attention(torch.ones(1, 2, 3, 1, 1), torch.zeros(1, 2, 1, 1)).flatten().tolist()
        [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    """
    KORNIA_CHECK_SHAPE(volume, ["B", "C", "D", "H", "W"], msg="volume: expected (B, C, D, H, W)")
    b, c, _, h, w = volume.shape
    if tuple(logits.shape) != (b, c, h, w):
        raise ValueError(f"logits: expected shape {(b, c, h, w)} for the volume, got {tuple(logits.shape)}")
    return torch.sigmoid(logits).unsqueeze(2) * volume


class FeatureAtt(nn.Module):
    """Feature-guided channel attention of a cost volume (IGEV-Stereo's ``FeatureAtt``).

    Image features at the volume's resolution go through a 1x1 conv (batch norm, LeakyReLU) to half
    their width and a 1x1 conv to the volume's channels; `feature_attention` applies the result.

    Args:
        volume_channels: channels ``C`` of the cost volume.
        feature_channels: channels of the guiding features.

    Shape:
        - volume: $(B, C, D, H, W)$
        - features: $(B, C_f, H, W)$
        - Output: $(B, C, D, H, W)$

    Examples:
        >>> att = FeatureAtt(8, 32)
        >>> att(torch.rand(1, 8, 6, 4, 4), torch.rand(1, 32, 4, 4)).shape
        torch.Size([1, 8, 6, 4, 4])
    """

    def __init__(self, volume_channels: int, feature_channels: int) -> None:
        super().__init__()
        self.feat_att = nn.Sequential(
            ConvNormAct(feature_channels, feature_channels // 2, 1, padding=0),
            nn.Conv2d(feature_channels // 2, volume_channels, 1),
        )

    def forward(self, volume: Tensor, features: Tensor) -> Tensor:
        """Re-weight ``volume`` by attention computed from ``features``."""
        return torch.sigmoid(self.feat_att(features)).unsqueeze(2) * volume


class Hourglass3D(nn.Module):
    """3-D hourglass cost aggregation with feature-guided channel attention at every scale.

    IGEV-Stereo's ``hourglass``, with its widths as arguments. Down path: per scale ``i`` a stride-2
    3x3x3 conv to ``widths[i]`` and a 3x3x3 conv (batch norm, LeakyReLU), then `FeatureAtt` from the
    image features of that scale. Up path, coarse to fine: a transposed 4x4x4 conv (stride 2) to the
    finer width, concatenation with the down path's output there, a 1x1x1 conv and two 3x3x3 convs
    (``agg``), `FeatureAtt` again; last a transposed conv to ``out_channels`` (no norm, no activation),
    back at the input's resolution.

    Args:
        in_channels: channels of the input volume (IGEV-Stereo: 8).
        widths: channels at 1/2, 1/4, 1/8 of the input's resolution (IGEV-Stereo: 16, 32, 48).
        feature_channels: channels of the guiding features at those scales (IGEV-Stereo: 64, 192, 160,
            from the feature network at 1/8, 1/16, 1/32 of the image).
        out_channels: channels of the output volume (IGEV-Stereo: 8).

    Shape:
        - volume: $(B, C_{in}, D, H, W)$ with ``D``, ``H``, ``W`` multiples of ``2^n``
        - features: a sequence whose items ``1 .. n`` are $(B, C_{f,i}, H / 2^i, W / 2^i)$ (item 0, the
          features at the volume's own resolution, is not read: IGEV-Stereo passes its feature list as is)
        - Output: $(B, C_{out}, D, H, W)$

    Examples:
        >>> hg = Hourglass3D(4, widths=(8, 8, 8), feature_channels=(8, 8, 8), out_channels=4)
        >>> feats = [torch.rand(1, 8, 16 // 2**i, 16 // 2**i) for i in range(4)]
        >>> hg(torch.rand(1, 4, 8, 16, 16), feats).shape
        torch.Size([1, 4, 8, 16, 16])
    """

    def __init__(
        self,
        in_channels: int = 8,
        widths: Sequence[int] = (16, 32, 48),
        feature_channels: Sequence[int] = (64, 192, 160),
        out_channels: int = 8,
    ) -> None:
        super().__init__()
        widths, feature_channels = tuple(widths), tuple(feature_channels)
        if len(widths) < 1 or len(widths) != len(feature_channels):
            raise ValueError(
                f"Hourglass3D: widths and feature_channels need one entry per scale each, got {widths} and "
                f"{feature_channels}"
            )
        n = len(widths)
        chans = (in_channels, *widths)
        self.down = nn.ModuleList(
            nn.Sequential(
                ConvNormAct(chans[i], chans[i + 1], 3, stride=2, padding=1, dims=3),
                ConvNormAct(chans[i + 1], chans[i + 1], 3, padding=1, dims=3),
            )
            for i in range(n)
        )
        self.att_down = nn.ModuleList(FeatureAtt(widths[i], feature_channels[i]) for i in range(n))
        # up path, coarsest first: scale i (i = n-1 .. 1) to scale i - 1
        coarse = list(range(n - 1, 0, -1))
        self.up = nn.ModuleList(
            ConvNormAct(widths[i], widths[i - 1], 4, stride=2, padding=1, dims=3, transposed=True) for i in coarse
        )
        self.agg = nn.ModuleList(
            nn.Sequential(
                ConvNormAct(2 * widths[i - 1], widths[i - 1], 1, padding=0, dims=3),
                ConvNormAct(widths[i - 1], widths[i - 1], 3, padding=1, dims=3),
                ConvNormAct(widths[i - 1], widths[i - 1], 3, padding=1, dims=3),
            )
            for i in coarse
        )
        self.att_up = nn.ModuleList(FeatureAtt(widths[i - 1], feature_channels[i - 1]) for i in coarse)
        self.out = ConvNormAct(
            widths[0], out_channels, 4, stride=2, padding=1, dims=3, transposed=True, norm="none", act=False
        )

    def forward(self, volume: Tensor, features: Sequence[Tensor]) -> Tensor:
        """Aggregate ``volume`` guided by ``features`` (see the class docstring for the shapes)."""
        skips = []
        x = volume
        for i, (down, att) in enumerate(zip(self.down, self.att_down, strict=True)):
            x = att(down(x), features[i + 1])
            skips.append(x)
        for j, (up, agg, att) in enumerate(zip(self.up, self.agg, self.att_up, strict=True)):
            i = len(skips) - 2 - j  # the finer scale this step reaches
            x = att(agg(torch.cat([up(x), skips[i]], dim=1)), features[i + 1])
        return self.out(x)
