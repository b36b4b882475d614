"""The ``--precision`` and ``--tolerance`` options of ``kstereo predict`` and ``kstereo bench``."""

from __future__ import annotations

import argparse

from kstereo.cli import CLIError
from kstereo.precision import PRECISIONS

__all__ = ["add_inference_arguments", "check_inference_arguments"]


def add_inference_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--precision`` and ``--tolerance``."""
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="fp32",
        help="learned models' inference precision: fp32 (default) or bf16 autocast (see the speed results)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=None,
        metavar="PX",
        help="adaptive iterations: stop once an iteration changes the disparity by less than PX on average "
        "(pixels of the update resolution); --iters is then the most that run",
    )


def check_inference_arguments(args: argparse.Namespace) -> None:
    """Refuse a tolerance that is not a positive number."""
    if args.tolerance is not None and not args.tolerance > 0:  # NaN fails too
        raise CLIError(f"--tolerance must be a positive number of pixels, got {args.tolerance}")
