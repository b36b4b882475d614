r"""High-frequency preservation LSTM (HP-LSTM), Wavelet-RAFT's update cell.

An LSTM cell whose previous cell state is replaced by the (IFA-adapted) high-frequency features
$F_h$ of the current iteration, so that high-frequency detail re-enters every update instead of
being washed out of a recurrent state. With $h = F_l$ (the hidden state after the IFA) and the
input $x$ (RAFT's motion features, plus the neighbouring levels' states in a multi-level update):

$$
\begin{aligned}
i &= \sigma(W_i * [h, x] + c_i), & f &= \sigma(W_f * [h, x] + c_f), \\
g &= \tanh(W_g * [h, x] + c_g), & o &= \sigma(W_o * [h, x] + c_o), \\
c &= f \odot F_h + i \odot g, & F_l' &= o \odot \tanh(c),
\end{aligned}
$$

where $c_*$ are per-gate context biases (the paper's $b_{h*}$): the low-frequency context
features projected once per forward by the caller, exactly as RAFT-Stereo's ConvGRU takes
``(c_z, c_r, c_q)``.

Convention:
    The four gate convolutions are **one** convolution ``hidden + input -> 4 * hidden`` whose output
    channels are, in order, the pre-activations of ``i, f, g, o`` (``hidden`` channels each), with a
    bias. The context is a tuple ``(c_i, c_f, c_g, c_o)`` in the same order (or ``None``). Extra
    inputs are concatenated along channels in the order given, after ``h``: ``[h, x_1, x_2, ...]``.
    The cell returns ``(F_l', c)``; the cell state ``c`` is not carried to the next iteration by
    the paper's update (the next iteration brings a fresh $F_h$), it is returned for
    inspection or for variants that do.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from kstereo.checks import check_bchw_float
from kstereo.fast_paths import in_place_allowed

__all__ = ["HPLSTMCell", "hp_lstm", "hp_lstm_step"]


def hp_lstm(
    h: Tensor,
    f_h: Tensor,
    x: Tensor,
    conv: nn.Module,
    context: Sequence[Tensor] | None = None,
) -> tuple[Tensor, Tensor]:
    r"""One HP-LSTM step.

    $$
    [i, f, g, o] = \mathrm{conv}([h, x]) + [c_i, c_f, c_g, c_o], \quad
    c = \sigma(f) \odot F_h + \sigma(i) \odot \tanh(g), \quad h' = \sigma(o) \odot \tanh(c)
    $$

    Args:
        h: hidden state $F_l$.
        f_h: high-frequency features $F_h$, in the role of the previous cell state.
        x: input features (all inputs already concatenated).
        conv: module mapping ``[h, x]`` to the stacked gate pre-activations ``i, f, g, o``
            (``4 C_h`` channels), e.g. an ``nn.Conv2d``.
        context: ``None`` or the per-gate biases ``(c_i, c_f, c_g, c_o)``, each broadcastable to ``h``.

    Returns:
        ``(h_new, c)``: the new hidden state and the cell state.

    Shape:
        - h, f_h: $(B, C_h, H, W)$; x: $(B, C_x, H, W)$
        - context: four $(B, C_h, H, W)$ (or broadcastable)
        - Output: two $(B, C_h, H, W)$

    Examples:
        >>> conv = nn.Conv2d(2 + 3, 4 * 2, 3, padding=1)
        >>> h, c = hp_lstm(torch.zeros(1, 2, 4, 4), torch.rand(1, 2, 4, 4), torch.rand(1, 3, 4, 4), conv)
        >>> h.shape, c.shape
        (torch.Size([1, 2, 4, 4]), torch.Size([1, 2, 4, 4]))
    """
    return hp_lstm_step(torch.cat([h, x], dim=1), f_h, conv, context)


def hp_lstm_step(
    hx: Tensor, f_h: Tensor, conv: nn.Module, context: Sequence[Tensor] | None = None
) -> tuple[Tensor, Tensor]:
    r"""`hp_lstm` on the already concatenated ``hx = [h, x]`` (update blocks build it in one concatenation).

    Where autograd is off, the gate activations run in place on the convolution's output.

    Args:
        hx: ``[h, x]`` along channels.
        f_h: high-frequency features (the previous cell state's role).
        conv: the gate convolution.
        context: ``None`` or the per-gate biases ``(c_i, c_f, c_g, c_o)``.

    Returns:
        ``(h_new, c)``.

    Examples:
        >>> conv = nn.Conv2d(2 + 3, 4 * 2, 3, padding=1)
        >>> h, x, f_h = torch.zeros(1, 2, 4, 4), torch.rand(1, 3, 4, 4), torch.rand(1, 2, 4, 4)
        >>> torch.equal(hp_lstm_step(torch.cat([h, x], 1), f_h, conv)[0], hp_lstm(h, f_h, x, conv)[0])
        True
    """
    gates = conv(hx)
    gi, gf, gg, go = gates.chunk(4, dim=1)
    fast = in_place_allowed(gates, f_h, *(context or ()))
    if context is not None:
        ci, cf, cg, co = context
        if fast:
            gi.add_(ci), gf.add_(cf), gg.add_(cg), go.add_(co)
        else:
            gi, gf, gg, go = gi + ci, gf + cf, gg + cg, go + co
    if fast:
        gi.sigmoid_(), gf.sigmoid_(), gg.tanh_(), go.sigmoid_()
        c = torch.addcmul(gi.mul_(gg), gf, f_h)
        return torch.tanh(c).mul_(go), c
    c = torch.sigmoid(gf) * f_h + torch.sigmoid(gi) * torch.tanh(gg)
    return torch.sigmoid(go) * torch.tanh(c), c


class HPLSTMCell(nn.Module):
    r"""HP-LSTM cell: `hp_lstm` with one ``kernel_size`` convolution for the four gates.

    Drop-in beside `ConvGRU`: the call is ``cell(h, f_h, context, *inputs)``
    where ConvGRU's is ``gru(h, context, *inputs)``; the inputs (motion features, pooled finer and
    resized coarser states) are concatenated in order.

    Args:
        hidden_dim: hidden channels $C_h$ (also the channels of $F_h$ and of each bias).
        input_dim: input channels $C_x$, all inputs together.
        kernel_size: odd kernel size of the gate convolution (same padding).

    Attributes:
        conv: ``Conv2d(hidden_dim + input_dim, 4 * hidden_dim, kernel_size)``, output channels in
            gate order ``i, f, g, o``.

    Shape:
        - h, f_h: $(B, C_h, H, W)$
        - context: ``None`` or four biases ``(c_i, c_f, c_g, c_o)`` broadcastable to $(B, C_h, H, W)$
        - inputs: tensors $(B, C_k, H, W)$ with $\sum_k C_k = C_x$
        - Output: ``(h_new, c)``, two $(B, C_h, H, W)$

    Examples:
        >>> cell = HPLSTMCell(hidden_dim=8, input_dim=5)
        >>> h, f_h = torch.zeros(2, 8, 6, 6), torch.rand(2, 8, 6, 6)
        >>> context = tuple(torch.zeros(2, 8, 6, 6) for _ in range(4))
        >>> h, c = cell(h, f_h, context, torch.rand(2, 3, 6, 6), torch.rand(2, 2, 6, 6))
        >>> h.shape
        torch.Size([2, 8, 6, 6])
    """

    def __init__(self, hidden_dim: int, input_dim: int, kernel_size: int = 3) -> None:
        super().__init__()
        for name, value, low in (("hidden_dim", hidden_dim, 1), ("input_dim", input_dim, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"HPLSTMCell: expected {name} as an int >= {low}, got {value!r}")
        if isinstance(kernel_size, bool) or not isinstance(kernel_size, int) or kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"HPLSTMCell: expected an odd kernel_size >= 1, got {kernel_size!r}")
        self.hidden_dim, self.input_dim, self.kernel_size = hidden_dim, input_dim, kernel_size
        self.conv = nn.Conv2d(hidden_dim + input_dim, 4 * hidden_dim, kernel_size, padding=kernel_size // 2)

    def forward(
        self, h: Tensor, f_h: Tensor, context: Sequence[Tensor] | None, *inputs: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Update ``h`` with ``f_h`` as the previous cell state; returns ``(h_new, c)`` (inputs checked)."""
        h = check_bchw_float(h, "HPLSTMCell: h", self.hidden_dim)
        f_h = check_bchw_float(f_h, "HPLSTMCell: f_h")
        if f_h.shape != h.shape:
            raise ValueError(f"HPLSTMCell: expected f_h of h's shape {tuple(h.shape)}, got {tuple(f_h.shape)}")
        if context is not None:
            if not isinstance(context, (tuple, list)) or len(context) != 4:
                got = f"{len(context)} tensors" if isinstance(context, (tuple, list)) else type(context).__name__
                raise ValueError(f"HPLSTMCell: expected context as 4 biases (c_i, c_f, c_g, c_o) or None, got {got}")
            for name, c in zip(("c_i", "c_f", "c_g", "c_o"), context, strict=True):
                c = check_bchw_float(c, f"HPLSTMCell: {name}")
                if c.shape[1] != self.hidden_dim or any(c.shape[d] not in (1, h.shape[d]) for d in (0, 2, 3)):
                    raise ValueError(
                        f"HPLSTMCell: expected {name} broadcastable to h's shape {tuple(h.shape)}, got {tuple(c.shape)}"
                    )
        for k, x in enumerate(inputs):
            x = check_bchw_float(x, f"HPLSTMCell: input {k}")
            if x.shape[0] != h.shape[0] or x.shape[-2:] != h.shape[-2:]:
                raise ValueError(
                    f"HPLSTMCell: expected input {k} with h's batch and size {(h.shape[0], *h.shape[-2:])}, "
                    f"got shape {tuple(x.shape)}"
                )
        total = sum(x.shape[1] for x in inputs)
        if total != self.input_dim:
            raise ValueError(
                f"HPLSTMCell: expected inputs with {self.input_dim} channels in total, got "
                f"{[tuple(x.shape) for x in inputs]} ({total} channels)"
            )
        return hp_lstm_step(torch.cat([h, *inputs], dim=1), f_h, self.conv, context)

    def step(
        self, h: Tensor, context: Sequence[Tensor] | None, inputs: Sequence[Tensor], f_h: Tensor | None = None
    ) -> Tensor:
        """The cell interface of `MultiLevelUpdate` (no checks): the new hidden state, ``f_h`` as the cell state."""
        if f_h is None:
            raise ValueError("HPLSTMCell.step: the HP-LSTM needs f_h (its previous cell state)")
        return hp_lstm_step(torch.cat([h, *inputs], dim=1), f_h, self.conv, context)[0]

    def extra_repr(self) -> str:
        """Show the sizes."""
        return f"hidden_dim={self.hidden_dim}, input_dim={self.input_dim}, kernel_size={self.kernel_size}"
