"""RAFT-Stereo's multi-level GRU update: hidden states at 1/4, 1/8 and 1/16 refined coarse to fine."""

from __future__ import annotations

from collections.abc import Sequence

import torch.nn.functional as F
from torch import Tensor, nn

from kstereo.update.gru import ConvGRU
from kstereo.update.heads import DisparityHead, UpsampleMaskHead
from kstereo.update.motion import MotionEncoder

__all__ = ["MultiLevelGRUUpdate", "interp_to", "level_input_dims", "pool2x"]


def level_input_dims(
    hidden_dims: Sequence[int], num_levels: int, motion_dim: int, extra_dims: Sequence[int] | None = None
) -> list[int]:
    """Input channels of each level's recurrent cell in RAFT-Stereo's multi-level update.

    The finest level (1/4) takes the motion features and the upsampled 1/8 state, the 1/8 level the
    pooled 1/4 state and the upsampled 1/16 state, the 1/16 level the pooled 1/8 state; ``extra_dims``
    adds channels per level (e.g. F_h concatenated). Also checks ``num_levels`` and the lengths.

    Examples:
        >>> level_input_dims((128, 128, 128), 3, 128)
        [256, 256, 128]
        >>> level_input_dims((128, 128, 128), 1, 128, extra_dims=(64,))
        [192]
    """
    if num_levels not in (1, 2, 3):
        raise ValueError(f"num_levels must be 1, 2 or 3, got {num_levels!r}")
    if len(hidden_dims) < num_levels:
        raise ValueError(f"hidden_dims needs {num_levels} entries, got {tuple(hidden_dims)}")
    extra = tuple(extra_dims) if extra_dims is not None else (0,) * num_levels
    if len(extra) < num_levels:
        raise ValueError(f"extra_dims needs {num_levels} entries, got {extra}")
    hd = tuple(hidden_dims)
    inputs = [motion_dim + (hd[1] if num_levels > 1 else 0) + extra[0]]
    if num_levels > 1:
        inputs.append(hd[0] + (hd[2] if num_levels > 2 else 0) + extra[1])
    if num_levels > 2:
        inputs.append(hd[1] + extra[2])
    return inputs


def pool2x(x: Tensor) -> Tensor:
    """Halve the resolution with a 3x3 average pool, stride 2, padding 1 (RAFT-Stereo's ``pool2x``).

    Examples:
        >>> pool2x(torch.ones(1, 1, 5, 8)).shape
        torch.Size([1, 1, 3, 4])
    """
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def interp_to(x: Tensor, ref: Tensor) -> Tensor:
    """Bilinearly resize ``x`` to the spatial size of ``ref`` (``align_corners=True``, as RAFT-Stereo).

    Examples:
        >>> interp_to(torch.ones(1, 2, 2, 2), torch.empty(1, 1, 4, 4)).shape
        torch.Size([1, 2, 4, 4])
    """
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=True)


class MultiLevelGRUUpdate(nn.Module):
    """Multi-level ConvGRU update block with the disparity and upsampling-mask heads.

    Level 0 is the finest (the resolution of the correlation, 1/4 or 1/8), levels 1 and 2 halve it
    each. In one update, levels run coarse to fine; each takes the pooled finer state and the resized,
    already-updated coarser state as extra input, and level 0 also the motion features:

    - level 2: ``GRU_2(h_2, [pool(h_1)])``
    - level 1: ``GRU_1(h_1, [pool(h_0), up(h_2)])``
    - level 0: ``GRU_0(h_0, [motion(C(d), d), up(h_1)])``

    Optional ``extra_dims`` add per-level inputs appended last (used by Wavelet-RAFT's "w/o HPU"
    ablation, which concatenates the high-frequency features).

    Args:
        hidden_dims: hidden widths per level, finest first.
        corr_channels: channels of the correlation lookup.
        num_levels: GRU levels, 1 to 3 (RAFT-Stereo's ``n_gru_layers``).
        factor: convex-upsampling factor of the mask head (``2**n_downsample``).
        motion_channels: encoded motion channels (RAFT-Stereo: 126).
        extra_dims: extra input channels per level (default none).

    Shape:
        - hidden: list of $(B, C_l, H / 2^l, W / 2^l)$
        - context: list of ``(c_z, c_r, c_q)`` per level, each like the hidden state
        - corr: $(B, C_{corr}, H, W)$; disparity: $(B, 1, H, W)$
        - Output: the new list of hidden states

    Examples:
        >>> block = MultiLevelGRUUpdate((32, 32, 32), corr_channels=36, num_levels=3)
        >>> h = [torch.zeros(1, 32, 16 // 2**i, 16 // 2**i) for i in range(3)]
        >>> c = [tuple(torch.zeros_like(x) for _ in range(3)) for x in h]
        >>> h = block(h, c, torch.rand(1, 36, 16, 16), torch.zeros(1, 1, 16, 16))
        >>> block.disparity_head(h[0]).shape, block.mask_head(h[0]).shape
        (torch.Size([1, 1, 16, 16]), torch.Size([1, 144, 16, 16]))
    """

    def __init__(
        self,
        hidden_dims: Sequence[int] = (128, 128, 128),
        corr_channels: int = 36,
        num_levels: int = 3,
        factor: int = 4,
        motion_channels: int = 126,
        extra_dims: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        self.motion_encoder = MotionEncoder(corr_channels, motion_channels)
        inputs = level_input_dims(hidden_dims, num_levels, self.motion_encoder.output_dim, extra_dims)
        hd = tuple(hidden_dims)
        self.num_levels, self.factor, self.hidden_dims = num_levels, factor, hd[:num_levels]
        self.cells = nn.ModuleList(ConvGRU(hd[i], inputs[i]) for i in range(num_levels))
        self.disparity_head = DisparityHead(hd[0])
        self.mask_head = UpsampleMaskHead(hd[0], factor)

    def forward(
        self,
        hidden: Sequence[Tensor],
        context: Sequence[Sequence[Tensor] | None],
        corr: Tensor | None = None,
        disparity: Tensor | None = None,
        update_levels: Sequence[bool] = (True, True, True),
        extra: Sequence[Tensor | None] | None = None,
    ) -> list[Tensor]:
        """Run one update of the levels selected by ``update_levels`` (finest first).

        Level 0 needs ``corr`` and ``disparity``. RAFT-Stereo's slow-fast schedule calls this with
        only the coarse levels selected before a full update.
        """
        h = list(hidden)
        n = self.num_levels
        ex = list(extra) if extra is not None else [None] * n

        def with_extra(level: int, *xs: Tensor) -> tuple[Tensor, ...]:
            e = ex[level]
            return (*xs, e) if e is not None else xs

        if n > 2 and update_levels[2]:
            h[2] = self.cells[2](h[2], context[2], *with_extra(2, pool2x(h[1])))
        if n > 1 and update_levels[1]:
            ins = (pool2x(h[0]), interp_to(h[2], h[1])) if n > 2 else (pool2x(h[0]),)
            h[1] = self.cells[1](h[1], context[1], *with_extra(1, *ins))
        if update_levels[0]:
            if corr is None or disparity is None:
                raise ValueError("updating level 0 needs the correlation lookup and the disparity")
            motion = (self.motion_encoder.encode(corr, disparity), disparity)
            ins0: tuple[Tensor, ...] = (*motion, interp_to(h[1], h[0])) if n > 1 else motion
            h[0] = self.cells[0](h[0], context[0], *with_extra(0, *ins0))
        return h
