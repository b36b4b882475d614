"""What ``bench --adapt`` and ``predict --adapt`` share: the options.

The SGBM proxy matcher and the default steps live in `benchmark.baselines` (``sgbm_proxy``,
``DEFAULT_TTA_STEPS``), which the benchmark's own measurements use too.
"""

from __future__ import annotations

import argparse

from benchmark.baselines import DEFAULT_TTA_STEPS
from kstereo.cli import CLIError

__all__ = ["add_tta_arguments", "check_tta_arguments", "tta_steps"]


def add_tta_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--adapt [STEPS]`` and ``--adapt-lr``."""
    parser.add_argument(
        "--adapt",
        nargs="?",
        type=int,
        const=DEFAULT_TTA_STEPS,
        default=None,
        metavar="STEPS",
        help="test-time adaptation: adapt a copy of each learned model on the evaluated pairs themselves "
        "(self-supervised, no ground truth) for STEPS steps before predicting them "
        f"(default {DEFAULT_TTA_STEPS}: about 5 minutes on Motorcycle on a 2-core CPU)",
    )
    parser.add_argument(
        "--adapt-online",
        action="store_true",
        help="online adaptation of a stream (MADNet's protocol): each learned model predicts the frames in "
        "order and takes one self-supervised step on each frame after predicting it (no ground truth)",
    )
    parser.add_argument(
        "--adapt-no-proxy",
        action="store_true",
        help="adapt without the SGBM proxy labels (photometric and smoothness terms only)",
    )


def check_tta_arguments(args: argparse.Namespace) -> None:
    """Refuse ``--adapt`` with fewer than one step."""
    if args.adapt is not None and args.adapt < 1:
        raise CLIError(f"--adapt: expected at least 1 step, got {args.adapt}")
    if getattr(args, "adapt_online", False) and args.adapt is not None:
        raise CLIError("--adapt adapts before predicting, --adapt-online while predicting: choose one")


def tta_steps(args: argparse.Namespace) -> int | None:
    """The ``--adapt`` steps, ``None`` without it."""
    return None if args.adapt is None else int(args.adapt)
