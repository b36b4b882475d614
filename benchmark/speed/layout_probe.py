"""Which memory layout makes oneDNN's 3x3 convolutions fastest at RAFT-Stereo's shapes? A measured probe.

kstereo runs its models in ``channels_last`` (NHWC). PyTorch's CPU convolutions can also take plain
NCHW tensors and MKL-DNN tensors in oneDNN's own layouts (``torch.mkldnn_convolution`` on tensors made
by ``to_mkldnn``, the weight reordered once by ``torch._C._nn.mkldnn_reorder_conv2d_weight``). A tensor
fresh from ``to_mkldnn()`` keeps the plain layout, which oneDNN would reorder at every call; the probe's
input is instead the output of a 1x1 identity convolution, i.e. in the layout oneDNN gives its own
convolution outputs (typically a blocked one such as ``nChw16c`` on AVX-512), as a pipeline kept in
MKL-DNN tensors would hold its activations. This script times the three on the same input,
alternating, for the convolutions that dominate a forward at 384x1248: the finest GRU's ``z, r`` and
``q`` convolutions, the disparity head's first convolution, and the encoders' full- and
half-resolution layers. It checks that the three give the same values.

Usage::

    python -m benchmark.speed.layout_probe                    # 2 threads, 5 rounds
    python -m benchmark.speed.layout_probe --threads 1 --rounds 3
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F

from benchmark.speed.bench_wavelets import time_alternating

__all__ = ["SHAPES", "dense", "layout_runners", "main"]

#: ``(C_in, C_out, H, W)`` of the probed convolutions (RAFT-Stereo at 384x1248): finest GRU z/r and q
#: (``[h, motion, d, up(h1)]`` = 383 channels), disparity head, encoder layer 1 (full resolution) and 2.
SHAPES: tuple[tuple[int, int, int, int], ...] = (
    (383, 256, 96, 312),
    (383, 128, 96, 312),
    (128, 256, 96, 312),
    (64, 64, 384, 1248),
    (96, 96, 192, 624),
)


def layout_runners(c_in: int, c_out: int, height: int, width: int, seed: int = 0) -> dict[str, Callable[[], Any]]:
    """One 3x3 convolution (padding 1, bias) on the same input in three layouts, as zero-argument calls.

    Each call returns the convolution's output in its own layout (oneDNN's as an MKL-DNN tensor: the
    conversion back is not timed); `dense` turns any of them into a plain tensor for comparison.

    Examples:
        >>> runs = layout_runners(8, 4, 6, 5)
        >>> sorted(runs)
        ['channels_last', 'nchw', 'oneDNN layout']
        >>> with torch.inference_mode():
        ...     outs = [dense(f()) for f in runs.values()]
        >>> all(torch.allclose(o, outs[0], atol=1e-5) for o in outs)
        True
    """
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(1, c_in, height, width, generator=g)
    weight = torch.randn(c_out, c_in, 3, 3, generator=g) / (3 * c_in**0.5)
    bias = torch.randn(c_out, generator=g)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    eye = torch.eye(c_in).view(c_in, c_in, 1, 1).to_mkldnn()
    eye = torch._C._nn.mkldnn_reorder_conv2d_weight(eye, [0, 0], [1, 1], [1, 1], 1, x.shape)
    x_blocked = torch.mkldnn_convolution(x.to_mkldnn(), eye, None, [0, 0], [1, 1], [1, 1], 1)  # exact copy
    w_blocked = torch._C._nn.mkldnn_reorder_conv2d_weight(weight.to_mkldnn(), [1, 1], [1, 1], [1, 1], 1, x.shape)
    return {
        "channels_last": lambda: F.conv2d(x_cl, weight, bias, padding=1),
        "nchw": lambda: F.conv2d(x, weight, bias, padding=1),
        "oneDNN layout": lambda: torch.mkldnn_convolution(x_blocked, w_blocked, bias, [1, 1], [1, 1], [1, 1], 1),
    }


def dense(y: torch.Tensor) -> torch.Tensor:
    """A plain strided tensor of ``y`` (MKL-DNN tensors converted back)."""
    return y.to_dense() if y.is_mkldnn else y


def main(argv: Sequence[str] | None = None) -> int:
    """Time the `SHAPES` in the three layouts and print a Markdown table (ratios against ``channels_last``)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmark.speed.layout_probe", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds (after one warm-up round)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"3x3 convolutions, float32, batch 1, {args.threads} threads; medians of {args.rounds} alternating rounds")
    print("| C_in -> C_out @ HxW | channels_last (ms) | nchw (ms) | oneDNN layout (ms) | max difference |")
    print("|---|---|---|---|---|")
    with torch.inference_mode():
        for c_in, c_out, h, w in SHAPES:
            runs = layout_runners(c_in, c_out, h, w)
            outs = [dense(f()) for f in runs.values()]
            diff = max((o - outs[0]).abs().max().item() for o in outs[1:])
            times = time_alternating(runs, args.rounds, warmup=1)
            ms = {k: 1e3 * statistics.median(v) for k, v in times.items()}
            cl = ms["channels_last"]
            print(
                f"| {c_in} -> {c_out} @ {h}x{w} | {cl:.1f} | {ms['nchw']:.1f} ({ms['nchw'] / cl:.2f}x) "
                f"| {ms['oneDNN layout']:.1f} ({ms['oneDNN layout'] / cl:.2f}x) | {diff:.1e} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
