"""``kstereo predict``: disparity of one stereo pair, written as PFM, NPY or KITTI PNG, plus a preview.

Over a folder of pairs or a video the command writes a folder of disparities and previews instead
(`kstereo.cli._sequence`).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from kstereo.cli import CLIError
from kstereo.cli._adapt import add_tta_arguments, check_tta_arguments
from kstereo.cli._geometry import add_geometry_arguments, check_geometry_arguments, geometry_outputs, load_rig
from kstereo.cli._inference import MEMORY_ADVICE, add_inference_arguments, check_inference_arguments, model_overrides
from kstereo.cli._sequence import add_sequence_arguments, check_pair_arguments, is_sequence, run_sequence
from kstereo.io import atomic_write_group

#: What an allocation failure of this command tells the user to change (`kstereo.cli.main`).
MEMORY_HINT = MEMORY_ADVICE

HELP = (
    "predict the disparity of a stereo pair (writes .pfm, .npy or KITTI .png, plus a colour preview), "
    "of a folder of pairs or of a video"
)

SUFFIXES = (".pfm", ".npy", ".png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``kstereo predict``."""
    parser.add_argument(
        "left", help="left image (any format Pillow reads), a folder of pairs, or the left (or side-by-side) video"
    )
    parser.add_argument(
        "right", nargs="?", default=None, help="right image, same size as the left (or the right video)"
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        help="output file: .pfm, .npy or .png (KITTI 16-bit); for a folder or a video, the output folder",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--model",
        default=None,
        help="registry model name: its shipped trained weights where it has some (`kstereo info` lists them), "
        "random weights otherwise (default: wavelet_raft_small when its weights ship, else raft_stereo)",
    )
    source.add_argument("--checkpoint", help="a kstereo checkpoint (.safetensors)")
    source.add_argument("--official", help="an official RAFT-Stereo, IGEV-Stereo or Selective-RAFT checkpoint (.pth)")
    parser.add_argument("--iters", type=int, default=None, help="update iterations (default: the model's)")
    add_inference_arguments(parser)
    add_tta_arguments(parser)
    add_geometry_arguments(parser)
    add_sequence_arguments(parser)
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
    pretrained = not source and args.model in list_pretrained()
    model = load_model(source or args.model, pretrained=pretrained, **model_overrides(args)).eval()
    if model.weights_info == "random":
        note = f"kstereo predict: note: {args.model!r} has random weights (pass --checkpoint or --official)"
        print(note, file=sys.stderr)
    return model


def run(args: argparse.Namespace) -> int:
    """Run the prediction; returns the exit code."""
    if is_sequence(args):
        return run_sequence(args, _load_model)
    check_pair_arguments(args)
    if args.max_disparity is not None and not args.max_disparity > 0:  # NaN fails too
        raise CLIError(f"--max-disparity must be a positive number of pixels, got {args.max_disparity}")
    output = Path(args.output)
    if output.suffix.lower() not in SUFFIXES:
        raise CLIError(f"output must end in {', '.join(SUFFIXES)}, got {output.name!r}")
    if not output.parent.is_dir():
        raise CLIError(f"output folder does not exist: {output.parent}")
    if args.iters is not None and args.iters < 1:
        raise CLIError(f"--iters must be at least 1, got {args.iters}")
    check_inference_arguments(args)
    check_tta_arguments(args)
    world_targets = check_geometry_arguments(args)
    targets = [("disparity", output)] + ([] if args.no_preview else [("preview", preview_path(output))])
    targets += world_targets
    inputs = [("left image", args.left), ("right image", args.right), ("calibration", args.calib)]
    inputs += [("checkpoint", args.checkpoint), ("checkpoint", args.official)]
    check_targets(targets, inputs, args.overwrite)
    check_writable_folders(targets)

    from kstereo.cli._device import parse_device

    device = parse_device(args.device)

    import numpy as np
    import torch

    from data_loaders.formats import write_kitti_disparity, write_pfm
    from kstereo.cli._inputs import read_oriented, unrectified_warning
    from kstereo.visualize import colorize_disparity

    (left, notes), (right, right_notes) = read_oriented(args.left), read_oriented(args.right)
    notes += right_notes  # grayscale, 16-bit, EXIF orientation: said after the refusals, with the warnings
    if left.shape != right.shape:
        raise CLIError(
            f"left and right images differ in size: {left.shape[-1]}x{left.shape[-2]} ({args.left}) "
            f"vs {right.shape[-1]}x{right.shape[-2]} ({args.right})"
        )
    rig = None if args.calib is None else load_rig(args.calib, args.calib_unit)
    rig = None if rig is None else rig.for_image(left.shape[-1], left.shape[-2])
    from kstereo.models.base import IterativeStereoModel
    from kstereo.precision import inference_autocast

    model = _load_model(args).to(device)
    if not args.no_memory_check:
        _check_memory(args, model, (int(left.shape[-2]), int(left.shape[-1])), device)
    if torch.equal(left, right):
        _warn(
            f"the left and right images are identical ({args.left}, {args.right}): there is nothing to match, "
            "the disparity is meaningless; give the two views of a stereo pair"
        )
    adaptive: dict[str, float] = {}
    if args.tolerance is not None:
        if not isinstance(model, IterativeStereoModel):
            raise CLIError(f"--tolerance needs an iterative kstereo model, got {type(model).__name__}")
        adaptive["tolerance"] = args.tolerance
    if args.adapt is not None:
        model = _adapt(args, model, left, right, device)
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
    _warn_if_implausible(disparity)  # after the refusals: a warning never precedes an error
    for note in notes:
        print(f"kstereo predict: note: {note}", file=sys.stderr)
    unrectified = unrectified_warning(left, right)
    if unrectified is not None:
        _warn(unrectified)
    preview = None if args.no_preview else colorize_disparity(disparity, max_disparity=args.max_disparity)

    def write_main(tmp: str) -> None:
        if suffix == ".pfm":
            write_pfm(tmp, disparity)
        elif suffix == ".npy":
            with open(tmp, "wb") as f:
                np.save(f, disparity)
        else:
            write_kitti_disparity(tmp, disparity)

    # one result, committed together or not at all: a failed preview leaves the previous files as they were
    writes: list[tuple[Path, Any]] = [(output, write_main)]
    if preview is not None:
        import cv2

        writes.append((preview_path(output), lambda tmp: _imwrite(cv2, tmp, preview)))
    world_lines: list[str] = []
    if rig is not None:

        def right_view() -> Any:  # --lr-check: the right-view disparity from the flipped pair
            from kstereo.confidence import right_disparity_from_flipped

            def predict(a: Any, b: Any) -> Any:
                with torch.inference_mode(), inference_autocast(args.precision, device):
                    return model(a.to(device), b.to(device), iters=args.iters, **adaptive).disparity.float()

            return right_disparity_from_flipped(predict, left[None], right[None])

        world, world_lines = geometry_outputs(args, rig, out.disparity.float(), left, right_view)
        writes += world
    atomic_write_group(writes)
    h, w = disparity.shape
    lo, hi = disparity.min(), disparity.max()
    print(f"wrote {output} ({w}x{h}, disparity {lo:.2f}..{hi:.2f} px, {out.iterations} iterations)")
    for line in world_lines:
        print(line)
    return 0


def _adapt(args: argparse.Namespace, model: Any, left: Any, right: Any, device: Any) -> Any:
    """``--adapt``: a copy of ``model`` adapted on this pair (self-supervised) for ``args.adapt`` steps."""
    from benchmark.baselines import sgbm_proxy
    from kstereo.training.adapt import adapt_model
    from kstereo.types import StereoSample

    print(f"kstereo predict: adapting {model.weights_info} on the pair, {args.adapt} steps", file=sys.stderr)
    pair = StereoSample.create(left.to(device), right.to(device))
    proxy = None if args.adapt_no_proxy else sgbm_proxy()
    return adapt_model(model, [pair], args.adapt, proxy_fn=proxy, iters=args.iters, on="the pair")


def _warn(message: str) -> None:
    print(f"kstereo predict: warning: {message}", file=sys.stderr)


def check_writable_folders(targets: Sequence[tuple[str, Path]]) -> None:
    """Refuse, before any work, an output folder in which no file can be created (read-only, no permission).

    The test is the real thing: a temporary file is created there and removed (``os.access`` says yes to
    root on a folder that refuses it, and knows nothing of read-only mounts).

    Raises:
        CLIError: naming the folder, the output and the reason.
    """
    import tempfile

    seen: set[Path] = set()
    for what, target in targets:
        folder = target.parent
        if folder in seen:
            continue
        seen.add(folder)
        try:
            fd, probe = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".probe", dir=folder)
        except OSError as err:
            reason = err.strerror or str(err)
            message = f"cannot write into the output folder {folder} ({reason}) for the {what}: choose another path"
            raise CLIError(message) from None
        os.close(fd)
        os.unlink(probe)


def _check_memory(args: argparse.Namespace, model: Any, size: tuple[int, int], device: Any) -> None:
    import torch

    from kstereo.training.memory import check_inference_memory

    amp = torch.bfloat16 if args.precision == "bf16" else None
    check_inference_memory(model, size, iters=args.iters, device=device, amp_dtype=amp, light_hint="--corr light")


def _warn_if_implausible(disparity: Any) -> None:
    """A disparity that is mostly negative (swapped views) or zero-width (no structure) gets a warning."""
    import numpy as np

    finite = disparity[np.isfinite(disparity)]
    if finite.size == 0:
        return
    negative = float((finite < 0).mean())
    if negative > 0.5:
        _warn(
            f"{100 * negative:.0f}% of the predicted disparity is negative (the left view's points lie to the left in "
            "the right view): are the views swapped? The left image comes first, then the right"
        )
    elif float(finite.max() - finite.min()) < 1e-3:
        _warn(
            f"the predicted disparity is flat ({float(finite.mean()):.3f} px everywhere): "
            "check that the two images are the two views of one scene"
        )


def _imwrite(cv2: Any, path: str, rgb: Any) -> None:
    ok, buf = cv2.imencode(".png", rgb[..., ::-1])
    if not ok:
        raise OSError(f"could not encode the preview for {path}")
    with open(path, "wb") as f:
        f.write(buf.tobytes())
