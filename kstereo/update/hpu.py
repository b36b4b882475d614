r"""High-frequency preservation update operator (HPU): IFA + HP-LSTM at every update level.

Wavelet-RAFT's update operator (paper §3.4, Fig. "HPU" (e)). Like RAFT-Stereo's multi-level GRU it
keeps hidden states :math:`F_l` at 1/4, 1/8 and 1/16 and updates them coarse to fine, each level
taking the pooled finer state and the resized coarser state as extra input and the finest also the
motion features :math:`x_k = [\mathrm{Enc}_{corr}(C(d)), \mathrm{Enc}_{disp}(d), d]`. At every level
and every iteration :math:`k`:

$$
(F_l^{\prime}, F_h^{\prime}) = \mathrm{IFA}(F_l^{k-1}, F_h), \qquad
F_l^{k} = \mathrm{HP\text{-}LSTM}(F_l^{\prime} \mid F_h^{\prime}, x),
$$

where :math:`F_h` is the high-frequency extractor's output for that level, **the same at every
iteration** (the paper's :math:`F_h^{i,0,k} = F_h^{i,0,k-1}`): the adapted :math:`F_h^{\prime}` is
iteration specific and is never carried over. The disparity head :math:`D` and the upsampling-mask
head read the finest state, :math:`\Delta d_k = D(F_l^k)`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
from torch import Tensor, nn

from kstereo.attention import IterativeFrequencyAdapter, iterative_frequency_adapter
from kstereo.update.heads import DisparityHead, UpsampleMaskHead
from kstereo.update.hp_lstm import HPLSTMCell, hp_lstm_step
from kstereo.update.motion import MotionEncoder
from kstereo.update.multilevel import interp_to, level_input_dims, pool2x

__all__ = ["HighFrequencyPreservationUpdate"]


class HighFrequencyPreservationUpdate(nn.Module):
    r"""The HPU: per-level IFA and HP-LSTM cells, multi-level as RAFT-Stereo, with the two heads.

    Args:
        hidden_dims: hidden widths per level, finest first (also the widths of :math:`F_h`).
        corr_channels: channels of the correlation lookup.
        num_levels: update levels, 1 to 3.
        factor: convex-upsampling factor of the mask head.
        ifa_rounds: IFA rounds per level (paper: 4; 0 disables the adapter).
        motion_channels: encoded motion channels (RAFT-Stereo: 126).

    Shape:
        - hidden, f_h: lists of $(B, C_l, H / 2^l, W / 2^l)$, finest first
        - context: list of four per-gate biases $(c_i, c_f, c_g, c_o)$ per level
        - corr: $(B, C_{corr}, H, W)$; disparity: $(B, 1, H, W)$
        - Output: the new list of hidden states

    Examples:
        >>> hpu = HighFrequencyPreservationUpdate((16, 16, 16), corr_channels=36)
        >>> h = [torch.zeros(1, 16, 16 // 2**i, 16 // 2**i) for i in range(3)]
        >>> f_h = [torch.rand_like(x) for x in h]
        >>> c = [tuple(torch.zeros_like(x) for _ in range(4)) for x in h]
        >>> h = hpu(h, c, torch.rand(1, 36, 16, 16), torch.zeros(1, 1, 16, 16), f_h=f_h)
        >>> [tuple(x.shape) for x in h]
        [(1, 16, 16, 16), (1, 16, 8, 8), (1, 16, 4, 4)]
    """

    def __init__(
        self,
        hidden_dims: Sequence[int] = (128, 128, 128),
        corr_channels: int = 36,
        num_levels: int = 3,
        factor: int = 4,
        ifa_rounds: int = 4,
        motion_channels: int = 126,
    ) -> None:
        super().__init__()
        self.motion_encoder = MotionEncoder(corr_channels, motion_channels)
        inputs = level_input_dims(hidden_dims, num_levels, self.motion_encoder.output_dim)
        hd = tuple(hidden_dims)
        self.num_levels, self.factor, self.hidden_dims = num_levels, factor, hd[:num_levels]
        self.adapters = nn.ModuleList(IterativeFrequencyAdapter(hd[i], ifa_rounds) for i in range(num_levels))
        self.cells = nn.ModuleList(HPLSTMCell(hd[i], inputs[i]) for i in range(num_levels))
        self.disparity_head = DisparityHead(hd[0])
        self.mask_head = UpsampleMaskHead(hd[0], factor)

    def _level(self, level: int, h: Tensor, f_h: Tensor, context: Sequence[Tensor] | None, *xs: Tensor) -> Tensor:
        """IFA, then the HP-LSTM cell, at one level."""
        adapter = cast(IterativeFrequencyAdapter, self.adapters[level])
        f_l, f_h_adapted = iterative_frequency_adapter(h, f_h, list(adapter.attentions))
        cell = cast(HPLSTMCell, self.cells[level])
        new_h, _ = hp_lstm_step(torch.cat([f_l, *xs], dim=1), f_h_adapted, cell.conv, context)
        return new_h

    def forward(
        self,
        hidden: Sequence[Tensor],
        context: Sequence[Sequence[Tensor] | None],
        corr: Tensor | None = None,
        disparity: Tensor | None = None,
        update_levels: Sequence[bool] = (True, True, True),
        f_h: Sequence[Tensor] | None = None,
    ) -> list[Tensor]:
        """Run one update of the selected levels (finest first), coarse to fine.

        ``f_h`` is the extractor's high-frequency features per level, passed unchanged at every
        iteration. Level 0 also needs ``corr`` and ``disparity``.
        """
        if f_h is None or len(f_h) < self.num_levels:
            raise ValueError(f"the HPU needs f_h for each of its {self.num_levels} levels")
        h = list(hidden)
        n = self.num_levels
        if n > 2 and update_levels[2]:
            h[2] = self._level(2, h[2], f_h[2], context[2], pool2x(h[1]))
        if n > 1 and update_levels[1]:
            ins = (pool2x(h[0]), interp_to(h[2], h[1])) if n > 2 else (pool2x(h[0]),)
            h[1] = self._level(1, h[1], f_h[1], context[1], *ins)
        if update_levels[0]:
            if corr is None or disparity is None:
                raise ValueError("updating level 0 needs the correlation lookup and the disparity")
            motion = (self.motion_encoder.encode(corr, disparity), disparity)
            ins0: tuple[Tensor, ...] = (*motion, interp_to(h[1], h[0])) if n > 1 else motion
            h[0] = self._level(0, h[0], f_h[0], context[0], *ins0)
        return h
