"""Inference precision: running a model's forward in float32 or under bfloat16 autocast.

``"fp32"`` runs as written; ``"bf16"`` runs the forward under ``torch.autocast`` with bfloat16 on
the inputs' device type (matrix products and convolutions in bfloat16, reductions and the
disparity accumulation in float32, as autocast decides). Used by ``kstereo predict/bench
--precision`` and by `benchmark.methods.ModelMethod`; what bf16 costs in accuracy on the shipped
weights, and what it gains in time, is measured in the speed results (``docs/results/speed.md``).
"""

from __future__ import annotations

import contextlib
from contextlib import AbstractContextManager

import torch

__all__ = ["PRECISIONS", "check_precision", "inference_autocast"]

#: The inference precisions.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16")


def check_precision(precision: str) -> str:
    """``precision`` if it is one of `PRECISIONS`.

    Raises:
        ValueError: naming the precisions and what came.

    Examples:
        >>> check_precision("bf16")
        'bf16'
        >>> check_precision("fp16")
        Traceback (most recent call last):
        ...
        ValueError: precision must be one of fp32, bf16; got 'fp16'
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}; got {precision!r}")
    return precision


def inference_autocast(precision: str, device: torch.device | str) -> AbstractContextManager[object]:
    """The context a forward at ``precision`` runs in on ``device``.

    Args:
        precision: one of `PRECISIONS`.
        device: the device of the inputs (its type picks the autocast backend).

    Returns:
        ``torch.autocast(device.type, dtype=torch.bfloat16)`` for ``"bf16"``; a null context for ``"fp32"``.

    Examples:
        >>> conv = torch.nn.Conv2d(3, 4, 3)
        >>> with inference_autocast("bf16", "cpu"):
        ...     conv(torch.rand(1, 3, 8, 8)).dtype
        torch.bfloat16
        >>> with inference_autocast("fp32", "cpu"):
        ...     conv(torch.rand(1, 3, 8, 8)).dtype
        torch.float32
    """
    check_precision(precision)
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
