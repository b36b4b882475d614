"""Convex and context upsampling of low-resolution disparity, and padding to a multiple with exact unpadding.

Convex upsampling (RAFT) predicts, for every full-resolution pixel, softmax weights over the
$3 \\times 3$ low-resolution neighbourhood of its coarse pixel, and takes the convex
combination of the neighbours' values, scaled by the factor (disparity is measured in pixels):

$$
d_{\\uparrow}(f y + i, f x + j) = f \\sum_{k=1}^{9}
\\operatorname{softmax}_k\\big(M[k, i, j, y, x]\\big)\\; d(y + \\delta y_k, x + \\delta x_k),
$$

with zero outside the image (the neighbourhood is zero-padded, as ``F.unfold`` does).

`context_upsample` (IGEV-Stereo) combines the same 3x3 neighbourhood with 9 weights predicted at full
resolution instead.

Convention:
    The mask has ``9 · f²`` channels ordered ``(k, i, j)``: neighbour ``k`` (row-major over the
    3x3 window) outermost, then the sub-pixel row ``i`` and column ``j``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.core.check import KORNIA_CHECK_SHAPE
from torch import Tensor, nn

__all__ = [
    "ContextUpsample",
    "ConvexUpsample",
    "InputPadder",
    "context_upsample",
    "convex_upsample",
    "pad_to_multiple",
    "unpad",
]


def convex_upsample(disparity: Tensor, mask: Tensor, factor: int) -> Tensor:
    """Upsample by ``factor`` as a learned convex combination of 3x3 coarse neighbours.

    Args:
        disparity: low-resolution values (any number of channels), in low-resolution pixels.
        mask: unnormalised weights (logits) from a mask head.
        factor: the upsampling factor ``f``; values are multiplied by it.

    Returns:
        The upsampled values, in full-resolution pixels.

    Shape:
        - disparity: $(B, C, H, W)$
        - mask: $(B, 9 f^2, H, W)$
        - Output: $(B, C, f H, f W)$

    Examples:
        >>> d = torch.full((1, 1, 3, 3), 2.0)
        >>> up = convex_upsample(d, torch.zeros(1, 9 * 16, 3, 3), 4)
        >>> up.shape, up[0, 0, 5, 5].item()  # centre: the mean of nine 2's, times 4
        (torch.Size([1, 1, 12, 12]), 8.0)
        >>> round(up[0, 0, 0, 0].item(), 3)  # corner: 4 of the 9 neighbours lie outside (zeros)
        3.556
    """
    KORNIA_CHECK_SHAPE(disparity, ["B", "C", "H", "W"], msg="disparity: expected (B, C, H, W)")
    if not isinstance(factor, int) or factor < 1:
        raise ValueError(f"factor must be a positive int, got {factor!r}")
    b, _, h, w = disparity.shape
    expected = (b, 9 * factor * factor, h, w)
    if tuple(mask.shape) != expected:
        raise ValueError(f"mask: expected shape {expected} for factor {factor}, got {tuple(mask.shape)}")
    return _convex_upsample(disparity, mask, factor)


def _convex_upsample(disparity: Tensor, mask: Tensor, factor: int) -> Tensor:
    b, c, h, w = disparity.shape
    weights = torch.softmax(mask.view(b, 1, 9, factor, factor, h, w), dim=2)
    neighbours = F.unfold(factor * disparity, kernel_size=3, padding=1).view(b, c, 9, 1, 1, h, w)
    up = (weights * neighbours).sum(dim=2)  # (B, C, f, f, H, W)
    return up.permute(0, 1, 4, 2, 5, 3).reshape(b, c, factor * h, factor * w)


class ConvexUpsample(nn.Module):
    """Module form of `convex_upsample`.

    Args:
        factor: the upsampling factor.

    Shape:
        - disparity: $(B, C, H, W)$
        - mask: $(B, 9 f^2, H, W)$
        - Output: $(B, C, f H, f W)$

    Examples:
        >>> up = ConvexUpsample(4)
        >>> up(torch.ones(1, 1, 2, 2), torch.zeros(1, 144, 2, 2)).shape
        torch.Size([1, 1, 8, 8])
    """

    def __init__(self, factor: int) -> None:
        super().__init__()
        if not isinstance(factor, int) or factor < 1:
            raise ValueError(f"factor must be a positive int, got {factor!r}")
        self.factor = factor

    def forward(self, disparity: Tensor, mask: Tensor) -> Tensor:
        """Upsample ``disparity`` with the convex weights ``mask``."""
        return convex_upsample(disparity, mask, self.factor)

    def extra_repr(self) -> str:
        """Arguments shown in ``repr``."""
        return f"factor={self.factor}"


def context_upsample(disparity: Tensor, weights: Tensor) -> Tensor:
    """Upsample by a learned combination of the 3x3 coarse neighbours, with weights at full resolution.

    IGEV-Stereo's ``context_upsample``: every full-resolution pixel takes its coarse pixel's 3x3
    neighbourhood (zero outside the image) and combines it with its own 9 weights, predicted at full
    resolution from image features ("superpixel" weights; IGEV-Stereo normalises them with a softmax).
    Unlike `convex_upsample`, whose weights are predicted at low resolution and normalised here, the
    weights are used as given. Values are multiplied by the factor ``f`` (disparity is measured in pixels).

    Args:
        disparity: low-resolution values (any number of channels), in low-resolution pixels.
        weights: the 9 neighbour weights per full-resolution pixel (row-major over the 3x3 window).

    Returns:
        The upsampled values, in full-resolution pixels.

    Shape:
        - disparity: $(B, C, H, W)$
        - weights: $(B, 9, f H, f W)$
        - Output: $(B, C, f H, f W)$

    Examples:
        >>> d = torch.full((1, 1, 3, 3), 2.0)
        >>> up = context_upsample(d, torch.full((1, 9, 12, 12), 1 / 9))
        >>> up.shape, round(up[0, 0, 5, 5].item(), 4)  # centre: the mean of nine 2's, times 4
        (torch.Size([1, 1, 12, 12]), 8.0)
    """
    KORNIA_CHECK_SHAPE(disparity, ["B", "C", "H", "W"], msg="disparity: expected (B, C, H, W)")
    b, _, h, w = disparity.shape
    fh, fw = weights.shape[-2:] if weights.dim() == 4 else (0, 0)
    factor = fh // h if h else 0
    if weights.dim() != 4 or weights.shape[:2] != (b, 9) or factor < 1 or (fh, fw) != (factor * h, factor * w):
        raise ValueError(
            f"weights: expected shape ({b}, 9, f*{h}, f*{w}) for an integer factor f, got {tuple(weights.shape)}"
        )
    return _context_upsample(disparity, weights, factor)


def _context_upsample(disparity: Tensor, weights: Tensor, factor: int) -> Tensor:
    b, c, h, w = disparity.shape
    neighbours = F.unfold(factor * disparity, kernel_size=3, padding=1).view(b, c * 9, h, w)
    neighbours = F.interpolate(neighbours, size=(factor * h, factor * w), mode="nearest")
    return (neighbours.view(b, c, 9, factor * h, factor * w) * weights.unsqueeze(1)).sum(dim=2)


class ContextUpsample(nn.Module):
    """Module form of `context_upsample` (no parameters: the weights come with the call).

    Shape:
        - disparity: $(B, C, H, W)$; weights: $(B, 9, f H, f W)$
        - Output: $(B, C, f H, f W)$

    Examples:
        >>> ContextUpsample()(torch.ones(1, 1, 2, 2), torch.full((1, 9, 8, 8), 1 / 9)).shape
        torch.Size([1, 1, 8, 8])
    """

    def forward(self, disparity: Tensor, weights: Tensor) -> Tensor:
        """Upsample ``disparity`` with the full-resolution ``weights``."""
        return context_upsample(disparity, weights)


def _padding_for(height: int, width: int, multiple: int, placement: str) -> tuple[int, int, int, int]:
    pad_h = (-height) % multiple
    pad_w = (-width) % multiple
    if placement == "center":
        return (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2)
    if placement == "bottom_right":
        return (0, pad_w, 0, pad_h)
    raise ValueError(f"placement must be 'center' or 'bottom_right', got {placement!r}")


def pad_to_multiple(
    x: Tensor, multiple: int = 32, mode: str = "replicate", placement: str = "center"
) -> tuple[Tensor, tuple[int, int, int, int]]:
    """Pad the last two axes so that height and width are multiples of ``multiple``.

    ``placement="center"`` splits the padding between both sides (the larger half after: RAFT-Stereo's
    ``InputPadder`` default); ``"bottom_right"`` pads after only.

    Args:
        x: images or maps.
        multiple: the divisor, e.g. 32.
        mode: ``F.pad`` mode (``"replicate"``, ``"constant"``, ``"reflect"``).
        placement: ``"center"`` or ``"bottom_right"``.

    Returns:
        The padded tensor and the pads ``(left, right, top, bottom)`` to give to `unpad`.

    Shape:
        - x: $(B, C, H, W)$
        - Output: $(B, C, H', W')$ with $H' = \\lceil H / m \\rceil m$.

    Examples:
        >>> y, pads = pad_to_multiple(torch.rand(1, 3, 30, 33), 32)
        >>> y.shape, pads
        (torch.Size([1, 3, 32, 64]), (15, 16, 1, 1))
        >>> unpad(y, pads).shape
        torch.Size([1, 3, 30, 33])
    """
    KORNIA_CHECK_SHAPE(x, ["B", "C", "H", "W"], msg="x: expected (B, C, H, W)")
    if not isinstance(multiple, int) or multiple < 1:
        raise ValueError(f"multiple must be a positive int, got {multiple!r}")
    pads = _padding_for(x.shape[-2], x.shape[-1], multiple, placement)
    if not any(pads):
        return x, pads
    if not x.is_floating_point() and mode != "constant":
        # replicate/reflect padding is not implemented for bool/int tensors
        return F.pad(x.float(), pads, mode=mode).to(x.dtype), pads
    return F.pad(x, pads, mode=mode), pads


def unpad(x: Tensor, pads: tuple[int, int, int, int]) -> Tensor:
    """Remove the padding added by `pad_to_multiple` (exactly).

    Args:
        x: a padded tensor (or a prediction at the padded size).
        pads: ``(left, right, top, bottom)`` as returned by `pad_to_multiple`.

    Returns:
        The crop of the original size.

    Shape:
        - x: $(*, H', W')$
        - Output: $(*, H' - top - bottom, W' - left - right)$

    Examples:
        >>> unpad(torch.zeros(1, 1, 8, 8), (1, 2, 3, 0)).shape
        torch.Size([1, 1, 5, 5])
    """
    left, right, top, bottom = pads
    if not any(pads):
        return x
    h, w = x.shape[-2:]
    if left + right >= w or top + bottom >= h:
        raise ValueError(f"unpad: pads {pads} leave nothing of a {h}x{w} map")
    return x[..., top : h - bottom, left : w - right]


class InputPadder:
    """Pads a set of same-sized maps to a multiple and crops predictions back exactly.

    Args:
        size: ``(H, W)`` of the inputs, or a tensor whose last two axes give it.
        multiple: the divisor (RAFT-Stereo's evaluation uses 32).
        mode: padding mode for images (disparity/masks are padded as you ask per call).
        placement: ``"center"`` or ``"bottom_right"``.

    Examples:
        >>> padder = InputPadder((375, 1242), 32)
        >>> left = padder.pad(torch.rand(1, 3, 375, 1242))
        >>> left.shape, padder.unpad(left).shape
        (torch.Size([1, 3, 384, 1248]), torch.Size([1, 3, 375, 1242]))
    """

    def __init__(
        self, size: tuple[int, int] | Tensor, multiple: int = 32, mode: str = "replicate", placement: str = "center"
    ) -> None:
        if isinstance(size, Tensor):
            size = (int(size.shape[-2]), int(size.shape[-1]))
        self.size = (int(size[0]), int(size[1]))
        self.mode = mode
        self.pads = _padding_for(self.size[0], self.size[1], multiple, placement)

    def pad(self, x: Tensor, mode: str | None = None) -> Tensor:
        """Pad one ``(B, C, H, W)`` tensor of the recorded size."""
        if tuple(x.shape[-2:]) != self.size:
            raise ValueError(f"InputPadder: expected spatial size {self.size}, got {tuple(x.shape[-2:])}")
        if not any(self.pads):
            return x
        mode = mode or self.mode
        if not x.is_floating_point() and mode != "constant":
            return F.pad(x.float(), self.pads, mode=mode).to(x.dtype)
        return F.pad(x, self.pads, mode=mode)

    def unpad(self, x: Tensor) -> Tensor:
        """Crop a padded-size tensor back to the recorded size."""
        return unpad(x, self.pads) if any(self.pads) else x
