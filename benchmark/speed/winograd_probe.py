"""Would Winograd convolutions make RAFT-Stereo's update step faster on this CPU? A measured probe.

RAFT-Stereo's update step is almost all 3x3 convolutions (``docs/api/speed.md``), which oneDNN runs
directly at close to the CPU's float32 peak. Winograd's F(2x2, 3x3) needs 2.25x fewer multiplications:
a 4x4 input transform per 2x2 output tile, 16 GEMMs of ``(tiles, C_in) x (C_in, C_out)``, an output
transform. This script times, alternating and on the same input, the direct convolution
(``F.conv2d``, ``channels_last``), a Winograd F(2x2, 3x3) written in eager PyTorch (transforms as
strided element-wise passes, one batched GEMM), and that batched GEMM alone (the lower bound of any
Winograd implementation with perfectly fused transforms), and reports times and the direct-equivalent
GFLOP/s. The default shape is the largest convolution of the default RAFT-Stereo at 384x1248: each of
the finest GRU's gate convolutions, ``[h 128, motion 127 + d, up(h1) 128] = 384 -> 128`` at 96x312.

Usage::

    python -m benchmark.speed.winograd_probe                       # 1x384x96x312 -> 128, 2 threads
    python -m benchmark.speed.winograd_probe --threads 1 --runs 5
"""

from __future__ import annotations

import argparse
import statistics

import torch
import torch.nn.functional as F
from torch import Tensor

from benchmark.speed.bench_wavelets import parse_size, time_alternating

__all__ = ["main", "winograd_conv3x3", "winograd_filter"]

# F(2x2, 3x3) (Lavin & Gray, 2016): Y = A^T [(G g G^T) * (B^T d B)] A.
_G = ((1.0, 0.0, 0.0), (0.5, 0.5, 0.5), (0.5, -0.5, 0.5), (0.0, 0.0, 1.0))


def winograd_filter(weight: Tensor) -> Tensor:
    """The transformed filter ``G g G^T`` of a 3x3 convolution as 16 GEMM operands.

    Args:
        weight: convolution weight of shape ``(C_out, C_in, 3, 3)``.

    Returns:
        ``(16, C_in, C_out)``, index ``4 i + j`` for tile position ``(i, j)``.

    Examples:
        >>> winograd_filter(torch.ones(2, 3, 3, 3)).shape
        torch.Size([16, 3, 2])
    """
    g = torch.tensor(_G, dtype=weight.dtype, device=weight.device)
    u = torch.einsum("ik,ockl,jl->ijco", g, weight, g)
    return u.reshape(16, weight.shape[1], weight.shape[0]).contiguous()


def winograd_conv3x3(x: Tensor, u: Tensor, bias: Tensor | None = None) -> Tensor:
    """A 3x3, stride-1, padding-1 convolution by Winograd F(2x2, 3x3) in eager PyTorch.

    Args:
        x: input ``(N, C_in, H, W)`` with even ``H`` and ``W`` (any memory format).
        u: `winograd_filter` of the weight.
        bias: optional ``(C_out,)``.

    Returns:
        ``(N, C_out, H, W)`` (``channels_last``), equal to ``F.conv2d(x, weight, bias, padding=1)`` up to
        float rounding.

    Examples:
        >>> x, w = torch.randn(1, 3, 4, 6, dtype=torch.float64), torch.randn(5, 3, 3, 3, dtype=torch.float64)
        >>> y = winograd_conv3x3(x, winograd_filter(w))
        >>> torch.allclose(y, F.conv2d(x, w, padding=1))
        True
    """
    n, c, h, w = x.shape
    if h % 2 or w % 2:
        raise ValueError(f"winograd_conv3x3: expected an even height and width, got {h}x{w}")
    ty, tx, co = h // 2, w // 2, u.shape[-1]
    xp = F.pad(x, (1, 1, 1, 1)).permute(0, 2, 3, 1)  # (N, H + 2, W + 2, C)
    r = [xp[:, k : k + 2 * ty : 2] for k in range(4)]  # row k of every tile
    rows = (r[0] - r[2], r[1] + r[2], r[2] - r[1], r[1] - r[3])  # B^T d
    v = x.new_empty(4, 4, n, ty, tx, c)
    for i, t in enumerate(rows):  # (B^T d) B
        col = [t[:, :, k : k + 2 * tx : 2] for k in range(4)]
        torch.sub(col[0], col[2], out=v[i, 0])
        torch.add(col[1], col[2], out=v[i, 1])
        torch.sub(col[2], col[1], out=v[i, 2])
        torch.sub(col[1], col[3], out=v[i, 3])
    m = torch.bmm(v.view(16, -1, c), u).view(4, 4, n, ty, tx, co)
    t0, t1 = m[0] + m[1] + m[2], m[1] - m[2] - m[3]  # A^T M
    y = x.new_empty(n, ty, 2, tx, 2, co)
    for row, t in enumerate((t0, t1)):  # (A^T M) A
        torch.add(t[0] + t[1], t[2], out=y[:, :, row, :, 0])
        torch.sub(t[1] - t[2], t[3], out=y[:, :, row, :, 1])
    out = y.view(n, h, w, co)
    if bias is not None:
        out.add_(bias)
    return out.permute(0, 3, 1, 2)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: time direct, Winograd and the Winograd GEMM alone; print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", type=parse_size, default=(1, 384, 96, 312), help="NxC_inxHxW (default: the finest GRU's)")
    p.add_argument("--out-channels", type=int, default=128)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=7)
    args = p.parse_args(argv)
    n, c, h, w = args.shape
    if h % 2 or w % 2:
        p.error(f"--shape: Winograd F(2x2, 3x3) here needs an even H and W, got {h}x{w}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    co = args.out_channels
    x = torch.randn(n, c, h, w).contiguous(memory_format=torch.channels_last)
    weight, bias = torch.randn(co, c, 3, 3) * (2.0 / (9 * c)) ** 0.5, torch.randn(co)
    u = winograd_filter(weight)
    v = torch.randn(16, n * (h // 2) * (w // 2), c)
    with torch.inference_mode():
        ref = F.conv2d(x, weight, bias, padding=1)
        err = float((winograd_conv3x3(x, u, bias) - ref).abs().max() / ref.abs().max())
        times = time_alternating(
            {
                "direct conv2d (oneDNN)": lambda: F.conv2d(x, weight, bias, padding=1),
                "Winograd F(2x2,3x3), eager": lambda: winograd_conv3x3(x, u, bias),
                "its batched GEMM alone": lambda: torch.bmm(v, u),
            },
            rounds=args.runs,
            warmup=1,
        )
    flop = 2.0 * n * h * w * c * co * 9
    print(f"3x3 conv {n}x{c}x{h}x{w} -> {co}, float32, {args.threads} thread(s), {args.runs} alternating runs")
    print(f"{'implementation':<30}{'median ms':>10}{'min ms':>9}{'GFLOP/s (direct-equivalent)':>30}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<30}{med * 1e3:>10.1f}{min(ts) * 1e3:>9.1f}{flop / med / 1e9:>30.0f}")
    print(f"Winograd vs direct: max relative error {err:.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
