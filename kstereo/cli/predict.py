"""``kstereo predict``: disparity of one stereo pair, written as PFM, NPY or KITTI PNG, plus a preview."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from kstereo.cli import CLIError
from kstereo.cli._inference import add_inference_arguments, check_inference_arguments
from kstereo.io import atomic_write

HELP = "predict the disparity of a stereo pair (writes .pfm, .npy or KITTI .png, plus a colour preview)"

SUFFIXES = (".pfm", ".npy", ".png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``kstereo predict``."""
    parser.add_argument("left", help="left image (any format Pillow reads)")
    parser.add_argument("right", help="right image, same size as the left")
    parser.add_argument("-o", "--output", required=True, help="output file: .pfm, .npy or .png (KITTI 16-bit)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--model",
        default=None,
        help="registry model name: its shipped trained weights where it has some (`kstereo info` lists them), "
        "random weights otherwise (default: wavelet_raft_small when its weights ship, else raft_stereo)",
    )
    source.add_argument("--checkpoint", help="a kstereo checkpoint (.safetensors)")
    source.add_argument("--official", help="an official RAFT-Stereo or IGEV-Stereo checkpoint (.pth)")
    parser.add_argument("--iters", type=int, default=None, help="update iterations (default: the model's)")
    add_inference_arguments(parser)
    parser.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda, cuda:N, auto, ...")
    parser.add_argument("--no-preview", action="store_true", help="do not write the colour preview PNG")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (never an input: the images or the checkpoint)",
    )


def preview_path(output: Path) -> Path:
    """Where the preview of ``output`` goes: ``<name>.preview.png`` beside it."""
    return output.with_name(output.stem + ".preview.png")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # symbolic and hard links included
    except OSError:  # one of them does not exist (or cannot be read): compare the resolved paths
        return a.resolve() == b.resolve()


def check_targets(
    targets: Sequence[tuple[str, Path]], inputs: Iterable[tuple[str, str | None]], overwrite: bool
) -> None:
    """Refuse outputs that would destroy something, before any work is done.

    An output is never written over an input (the same file by path, symbolic or hard link), with or
    without ``--overwrite``; an existing file is replaced only with ``--overwrite``; a folder never.

    Args:
        targets: ``(what, path)`` of each file the command would write.
        inputs: ``(what, path)`` of each file the command reads (``None`` entries are skipped).
        overwrite: the ``--overwrite`` flag.

    Raises:
        CLIError: naming the output and what it would replace.
    """
    named = [(what, Path(path)) for what, path in inputs if path]
    for what, target in targets:
        for source_what, source in named:
            if _same_file(target, source):
                raise CLIError(
                    f"refusing to write the {what} over the {source_what} {source}: choose another output path"
                )
        if target.is_dir():
            raise CLIError(f"the {what} path is a folder: {target}")
        if (target.exists() or target.is_symlink()) and not overwrite:
            raise CLIError(
                f"the {what} {target} already exists: pass --overwrite to replace it, or choose another path"
            )


def _load_model(args: argparse.Namespace) -> Any:
    from kstereo.models import list_pretrained, load_model

    source = args.official or args.checkpoint
    if args.model is None:
        args.model = "wavelet_raft_small" if "wavelet_raft_small" in list_pretrained() else "raft_stereo"
    model = load_model(source or args.model, pretrained=not source and args.model in list_pretrained()).eval()
    if model.weights_info == "random":
        note = f"kstereo predict: note: {args.model!r} has random weights (pass --checkpoint or --official)"
        print(note, file=sys.stderr)
    return model


def run(args: argparse.Namespace) -> int:
    """Run the prediction; returns the exit code."""
    output = Path(args.output)
    if output.suffix.lower() not in SUFFIXES:
        raise CLIError(f"output must end in {', '.join(SUFFIXES)}, got {output.name!r}")
    if not output.parent.is_dir():
        raise CLIError(f"output folder does not exist: {output.parent}")
    if args.iters is not None and args.iters < 1:
        raise CLIError(f"--iters must be at least 1, got {args.iters}")
    check_inference_arguments(args)
    targets = [("disparity", output)] + ([] if args.no_preview else [("preview", preview_path(output))])
    inputs = [("left image", args.left), ("right image", args.right)]
    inputs += [("checkpoint", args.checkpoint), ("checkpoint", args.official)]
    check_targets(targets, inputs, args.overwrite)

    from kstereo.cli._device import parse_device

    device = parse_device(args.device)

    import numpy as np
    import torch

    from data_loaders.formats import read_image, write_kitti_disparity, write_pfm
    from kstereo.visualize import colorize_disparity

    left, right = read_image(args.left), read_image(args.right)
    if left.shape != right.shape:
        raise CLIError(
            f"left and right images differ in size: {left.shape[-1]}x{left.shape[-2]} ({args.left}) "
            f"vs {right.shape[-1]}x{right.shape[-2]} ({args.right})"
        )
    from kstereo.models.base import IterativeStereoModel
    from kstereo.precision import inference_autocast

    model = _load_model(args).to(device)
    adaptive: dict[str, float] = {}
    if args.tolerance is not None:
        if not isinstance(model, IterativeStereoModel):
            raise CLIError(f"--tolerance needs an iterative kstereo model, got {type(model).__name__}")
        adaptive["tolerance"] = args.tolerance
    with torch.inference_mode(), inference_autocast(args.precision, device):
        out = model(left[None].to(device), right[None].to(device), iters=args.iters, **adaptive)
    if args.tolerance is not None:
        print(f"kstereo predict: {out.iterations} iteration(s) ran (--tolerance {args.tolerance})", file=sys.stderr)
    disparity = out.disparity[0, 0].float().cpu().numpy()

    suffix = output.suffix.lower()
    if suffix == ".png" and (disparity.min() < 0 or not np.isfinite(disparity).all()):
        raise CLIError(
            f"the prediction has negative or non-finite values (min {disparity.min():.3f}); "
            "a KITTI PNG cannot store them: write .pfm or .npy instead"
        )
    preview = None if args.no_preview else colorize_disparity(disparity)

    def write_main(tmp: str) -> None:
        if suffix == ".pfm":
            write_pfm(tmp, disparity)
        elif suffix == ".npy":
            with open(tmp, "wb") as f:
                np.save(f, disparity)
        else:
            write_kitti_disparity(tmp, disparity)

    atomic_write(output, write_main)
    if preview is not None:
        import cv2

        target = preview_path(output)
        try:
            atomic_write(target, lambda tmp: _imwrite(cv2, tmp, preview))
        except BaseException:
            output.unlink(missing_ok=True)
            raise
    h, w = disparity.shape
    lo, hi = disparity.min(), disparity.max()
    print(f"wrote {output} ({w}x{h}, disparity {lo:.2f}..{hi:.2f} px, {out.iterations} iterations)")
    return 0


def _imwrite(cv2: Any, path: str, rgb: Any) -> None:
    ok, buf = cv2.imencode(".png", rgb[..., ::-1])
    if not ok:
        raise OSError(f"could not encode the preview for {path}")
    with open(path, "wb") as f:
        f.write(buf.tobytes())
