"""MobileNetV2 feature backbone (Sandler et al., CVPR 2018), with timm's parameter names.

IGEV-Stereo's feature network starts from timm's ``mobilenetv2_100`` (``features_only=True``). This is
the same network written in kstereo, without timm: a stride-2 3x3 stem (``conv_stem``, ``bn1``), then
stages of blocks (``blocks.<stage>.<block>``): a depthwise-separable block (``conv_dw``, ``bn1``,
``conv_pw``, ``bn2``) and inverted-residual blocks (``conv_pw``, ``bn1``, ``conv_dw``, ``bn2``,
``conv_pwl``, ``bn3``; expansion 6), ReLU6 activations, a residual connection where the stride is 1 and
the widths agree. The state-dict names are timm's, so timm's weights load as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

__all__ = ["MOBILENETV2_STAGES", "DepthwiseSeparableBlock", "InvertedResidual", "MobileNetV2Features"]

#: ``(kind, repeats, stride, expansion, out_channels)`` of ``mobilenetv2_100``'s seven stages.
MOBILENETV2_STAGES: tuple[tuple[str, int, int, int, int], ...] = (
    ("ds", 1, 1, 1, 16),
    ("ir", 2, 2, 6, 24),
    ("ir", 3, 2, 6, 32),
    ("ir", 4, 2, 6, 64),
    ("ir", 3, 1, 6, 96),
    ("ir", 3, 2, 6, 160),
    ("ir", 1, 1, 6, 320),
)


class DepthwiseSeparableBlock(nn.Module):
    """Depthwise 3x3 conv, batch norm, ReLU6, pointwise conv, batch norm (timm's ``DepthwiseSeparableConv``).

    Args:
        in_channels: input channels.
        out_channels: output channels.
        stride: stride of the depthwise conv.

    Shape:
        - Input: $(B, C_{in}, H, W)$
        - Output: $(B, C_{out}, H / s, W / s)$

    Examples:
        >>> DepthwiseSeparableBlock(32, 16)(torch.rand(1, 32, 8, 8)).shape
        torch.Size([1, 16, 8, 8])
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv_dw = nn.Conv2d(in_channels, in_channels, 3, stride, 1, groups=in_channels, bias=False)
        self.bn1 = nn.BatchNorm2d(in_channels)
        self.act = nn.ReLU6()
        self.conv_pw = nn.Conv2d(in_channels, out_channels, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.residual = stride == 1 and in_channels == out_channels

    def forward(self, x: Tensor) -> Tensor:
        """Apply the block."""
        y = self.bn2(self.conv_pw(self.act(self.bn1(self.conv_dw(x)))))
        return x + y if self.residual else y


class InvertedResidual(nn.Module):
    """Inverted residual: pointwise expansion, depthwise 3x3, linear pointwise projection (timm's names).

    Args:
        in_channels: input channels.
        out_channels: output channels.
        stride: stride of the depthwise conv.
        expansion: width of the expanded middle, as a multiple of ``in_channels``.

    Shape:
        - Input: $(B, C_{in}, H, W)$
        - Output: $(B, C_{out}, H / s, W / s)$

    Examples:
        >>> InvertedResidual(16, 24, stride=2)(torch.rand(1, 16, 8, 8)).shape
        torch.Size([1, 24, 4, 4])
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, expansion: int = 6) -> None:
        super().__init__()
        mid = in_channels * expansion
        self.conv_pw = nn.Conv2d(in_channels, mid, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(mid)
        self.conv_dw = nn.Conv2d(mid, mid, 3, stride, 1, groups=mid, bias=False)
        self.bn2 = nn.BatchNorm2d(mid)
        self.act = nn.ReLU6()
        self.conv_pwl = nn.Conv2d(mid, out_channels, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.residual = stride == 1 and in_channels == out_channels

    def forward(self, x: Tensor) -> Tensor:
        """Apply the block."""
        y = self.act(self.bn1(self.conv_pw(x)))
        y = self.act(self.bn2(self.conv_dw(y)))
        y = self.bn3(self.conv_pwl(y))
        return x + y if self.residual else y


class MobileNetV2Features(nn.Module):
    """MobileNetV2's stem and stages, returning every stage's output (timm's ``features_only`` names).

    Args:
        num_stages: how many of `MOBILENETV2_STAGES` to build (IGEV-Stereo: 6, up to the 160-channel stage
            at 1/32; the full network: 7).
        stem_channels: channels of the stride-2 stem (32).
        stages: the stage table, ``(kind, repeats, stride, expansion, out_channels)`` with ``kind`` in
            ``{"ds", "ir"}`` (default `MOBILENETV2_STAGES`).
        in_channels: input channels.

    Raises:
        ValueError: for a stage count outside the table or an unknown block kind.

    Shape:
        - Input: $(B, C_{in}, H, W)$
        - Output: a list with one $(B, C_s, H / r_s, W / r_s)$ per stage (strides 2, 4, 8, 16, 16, 32, 32)

    Examples:
        >>> net = MobileNetV2Features(num_stages=6)
        >>> [tuple(f.shape[1:]) for f in net(torch.rand(1, 3, 64, 64))]
        [(16, 32, 32), (24, 16, 16), (32, 8, 8), (64, 4, 4), (96, 4, 4), (160, 2, 2)]
    """

    def __init__(
        self,
        num_stages: int = 7,
        stem_channels: int = 32,
        stages: Sequence[tuple[str, int, int, int, int]] = MOBILENETV2_STAGES,
        in_channels: int = 3,
    ) -> None:
        super().__init__()
        if not 1 <= num_stages <= len(stages):
            raise ValueError(f"MobileNetV2Features: num_stages must be 1 to {len(stages)}, got {num_stages!r}")
        self.conv_stem = nn.Conv2d(in_channels, stem_channels, 3, 2, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(stem_channels)
        self.act1 = nn.ReLU6()
        blocks = []
        width = stem_channels
        for kind, repeats, stride, expansion, out in stages[:num_stages]:
            if kind not in ("ds", "ir"):
                raise ValueError(f"MobileNetV2Features: block kind must be 'ds' or 'ir', got {kind!r}")
            stage: list[nn.Module] = []
            for r in range(repeats):
                s = stride if r == 0 else 1
                if kind == "ds":
                    stage.append(DepthwiseSeparableBlock(width, out, s))
                else:
                    stage.append(InvertedResidual(width, out, s, expansion))
                width = out
            blocks.append(nn.Sequential(*stage))
        self.blocks = nn.Sequential(*blocks)
        self.out_channels = [s[4] for s in stages[:num_stages]]

    def forward(self, x: Tensor) -> list[Tensor]:
        """Every stage's output, finest first."""
        x = self.act1(self.bn1(self.conv_stem(x)))
        out = []
        for stage in self.blocks:
            x = stage(x)
            out.append(x)
        return out
