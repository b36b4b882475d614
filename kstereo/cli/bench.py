"""``kstereo bench``: evaluate methods on a dataset under its protocol and print a comparison table.

With no arguments it runs OpenCV's SGBM and every model that ships trained weights
(``kstereo.models.list_pretrained``: ``raft_stereo_small`` and ``wavelet_raft_small``, and
``wavelet_raft_small_gru``, the paper's "w/o HPU" ablation trained identically) on the embedded
Middlebury "Motorcycle" pair (no download) and prints the Markdown table. Methods are ``sgbm``,
registry models (their shipped weights where they have some, else random weights: the table's
``weights`` column says which), kstereo checkpoints (``.safetensors``) and official RAFT-Stereo,
IGEV-Stereo or Selective-RAFT checkpoints (``.pth``), or folders of predictions.

Examples::

    kstereo bench
    kstereo bench --methods sgbm raft_stereo --iters 8
    kstereo bench --dataset kitti2015 --root /data/kitti2015 --checkpoint raftstereo-sceneflow.pth --out runs/k15
    kstereo bench --dataset eth3d --root /data/eth3d --predictions my_method/ --out runs/eth3d --png
    kstereo bench --checkpoint model.safetensors --convergence --out runs/conv
    kstereo bench --methods sgbm raft_stereo_small wavelet_raft_small --confidence
    kstereo bench --dataset middlebury_h --root /data/MiddEval3 --sgbm block_size=3 --scenes official_train.txt
    kstereo bench --dataset kitti2015 --root /data/k15 --split test --checkpoint m.pth --submit upload/k15
    kstereo bench --checkpoint base=runs/a/model.safetensors runs/b/model.safetensors --out runs/ab
    torchrun --nproc-per-node 4 -m kstereo bench --dataset kitti2015 --root /data/k15 --checkpoint m.pth --out runs/k15

Method names: a registry name or ``sgbm`` is its own name, a checkpoint is named after its file stem,
or after its run folder when the stem is generic (``runs/a/model.safetensors`` is ``a``), a
predictions folder after the folder; ``NAME=SPEC`` (``base=runs/a/model.safetensors``) names any of
them explicitly. ``--out DIR`` refuses a folder that holds an earlier run's reports unless
``--overwrite`` is given; the reports are staged and moved into place at the end, and entries of the
earlier run that this run does not write are removed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Any

from kstereo.cli import CLIError
from kstereo.cli._adapt import add_tta_arguments, check_tta_arguments
from kstereo.cli._inference import MEMORY_ADVICE, add_inference_arguments, check_inference_arguments

#: What an allocation failure of this command tells the user to change (`kstereo.cli.main`).
MEMORY_HINT = MEMORY_ADVICE

HELP = "benchmark methods (sgbm, models, checkpoints, prediction folders) on a dataset and print a comparison table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``kstereo bench``."""
    parser.add_argument(
        "--dataset",
        default="motorcycle",
        metavar="NAME",
        help="dataset and protocol: motorcycle (embedded, the default), aloe (embedded, the validation pair), "
        "kitti2012, kitti2015, eth3d, "
        "middlebury_f, middlebury_h, middlebury_q or sceneflow; any other data_loaders dataset "
        "(middlebury2014, things, synthetic, ...) with the generic protocol",
    )
    parser.add_argument("--root", default=None, metavar="PATH", help="dataset root folder (not needed for motorcycle)")
    parser.add_argument("--split", default=None, help="dataset split (default: the protocol's)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="methods: sgbm and/or registry model names (shipped trained weights where they have some, else "
        "random weights), e.g. sgbm raft_stereo_small wavelet_raft_small (default: sgbm and every model with "
        "shipped weights); NAME=METHOD names one",
    )
    source.add_argument(
        "--predictions",
        nargs="+",
        default=None,
        metavar="DIR",
        help="folders of predictions (<frame>.pfm/.npy/.png, KITTI PNG) to evaluate instead of methods; "
        "NAME=DIR names one (default: the folder's name)",
    )
    parser.add_argument(
        "--checkpoint",
        nargs="+",
        default=[],
        metavar="PATH",
        help="checkpoints to evaluate as extra methods: kstereo .safetensors or official "
        "RAFT-Stereo/IGEV-Stereo/Selective-RAFT .pth; "
        "named after the file stem, or the run folder when the stem is generic (runs/a/model.safetensors: a); "
        "NAME=PATH names one",
    )
    parser.add_argument("--iters", type=int, default=None, help="update iterations of learned models (default: theirs)")
    add_inference_arguments(parser)
    add_tta_arguments(parser)
    parser.add_argument("--out", default=None, metavar="DIR", help="write JSON/CSV/Markdown reports into DIR")
    parser.add_argument("--png", action="store_true", help="also write per-frame PNGs (colour disparity, error map)")
    parser.add_argument(
        "--convergence",
        action="store_true",
        help="per-iteration EPE / EPE_high / EPE_low of learned models (JSON and PNG plot; needs --out)",
    )
    parser.add_argument(
        "--confidence",
        action="store_true",
        help="rate each method's per-pixel confidence (kstereo.confidence; SGBM: its invalid pixels and the "
        "left-right check): mean bad-2 sparsification AUC, the optimal AUC and their ratio, in the table and reports",
    )
    parser.add_argument("--max-frames", type=int, default=None, metavar="N", help="evaluate only the first N frames")
    parser.add_argument("--device", default="auto", help="torch device: auto (cuda if available), cpu, cuda, ...")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace the reports of an earlier run in --out (else refused)"
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="shard the frames over the processes of torchrun (frame i to rank i %% N) and merge the results "
        "exactly; automatic under torchrun with several processes: torchrun --nproc-per-node N -m kstereo bench ...",
    )
    parser.add_argument(
        "--sgbm",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="SGBM parameters (benchmark.baselines.SGBMParams fields, e.g. num_disparities=256 block_size=7); "
        "by default the search range comes from the data: calib.txt ndisp (Middlebury, ETH3D) or 192 "
        "(KITTI, Scene Flow), rounded up to a multiple of 16",
    )
    parser.add_argument(
        "--scenes",
        nargs="+",
        default=None,
        metavar="SCENE",
        help="evaluate only these scenes (Middlebury, ETH3D, KITTI frame names), or one file listing them "
        "one per line (e.g. RAFT-Stereo's official_train.txt)",
    )
    parser.add_argument(
        "--submit",
        default=None,
        metavar="DIR",
        help="instead of evaluating, write the benchmark's upload files into DIR (KITTI disp_0/*.png, "
        "MiddEval3 <split><res>/<Scene>/disp0<NAME>.pfm + time<NAME>.txt, ETH3D low_res_two_view/); "
        "a non-empty DIR is refused unless --overwrite",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _device(name: str) -> Any:
    """The ``--device`` (``kstereo.cli._device.parse_device``): a missing device is a one-line error."""
    from kstereo.cli._device import parse_device

    return parse_device(name)


def _named(spec: str) -> tuple[str | None, str]:
    """Split ``NAME=SPEC``; a spec without ``=``, or that exists as a path, has no name."""
    name, sep, rest = spec.partition("=")
    if not sep or not name or not rest or os.path.exists(spec) or "/" in name or os.sep in name:
        return None, spec
    return name, rest


def _load_dataset(protocol: Any, root: str | None) -> Any:
    import data_loaders

    kwargs = dict(protocol.dataset_kwargs)
    return data_loaders.get_dataset(protocol.dataset, root, split=protocol.split, **kwargs)


def _scene_list(words: list[str]) -> list[str]:
    """``--scenes``: the names given, or those of one file (one per line; blank lines and ``#`` comments skipped)."""
    if len(words) == 1 and os.path.isfile(words[0]):
        with open(words[0], encoding="utf-8") as f:
            names = [line.split("#", 1)[0].strip() for line in f]
        names = [n for n in names if n]
        if not names:
            raise CLIError(f"--scenes {words[0]}: the file lists no scene")
        return names
    return words


def _sgbm_options(words: list[str]) -> dict[str, Any]:
    """`make_method`'s SGBM keywords from the ``--sgbm`` words (an explicit ``num_disparities`` fixes the range)."""
    from benchmark.baselines import parse_sgbm_overrides, sgbm_params

    overrides = parse_sgbm_overrides(words)
    return {"sgbm_params": sgbm_params(overrides), "fixed_range": "num_disparities" in overrides}


def _submit(args: argparse.Namespace, dataset: Any, methods: list[Any], protocol: Any, device: Any) -> int:
    from benchmark.submission import predict_submission

    for m in methods:
        out = args.submit if len(methods) == 1 else os.path.join(args.submit, m.name)
        paths = predict_submission(
            dataset,
            m,
            protocol,
            out,
            device=device,
            overwrite=args.overwrite,
            max_frames=args.max_frames,
            progress=not args.no_progress,
        )
        print(f"kstereo bench: {m.name}: {len(paths)} submission files written to {out}", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    from benchmark.methods import DataRangeSGBMMethod, Method, PredictionsMethod, make_method
    from benchmark.protocols import get_protocol

    if args.iters is not None and args.iters < 1:
        raise CLIError(f"--iters must be at least 1, got {args.iters}")
    check_inference_arguments(args)
    check_tta_arguments(args)
    if args.max_frames is not None and args.max_frames < 1:
        raise CLIError(f"--max-frames must be at least 1, got {args.max_frames}")
    if (args.png or args.convergence) and args.out is None:
        raise CLIError("--png and --convergence write files: give --out DIR")
    protocol = get_protocol(args.dataset)
    if args.split is not None:  # the reports name the split that was evaluated
        protocol = dataclasses.replace(protocol, split=args.split)
    if args.scenes:
        protocol = protocol.with_scenes(_scene_list(args.scenes))
    if args.submit is not None:
        from benchmark.submission import check_submission_dir, submission_kind

        if args.out is not None or args.png or args.convergence or args.confidence:
            raise CLIError(
                "--submit writes upload files instead of evaluating: drop --out, --png, --convergence and --confidence"
            )
        if args.distributed or _world_size() > 1:
            raise CLIError("--submit runs in one process (not under torchrun)")
        submission_kind(protocol.dataset)
        check_submission_dir(args.submit, args.overwrite)  # refused at once, not after the predictions
    if args.out is not None:  # refused at once, not after the evaluation
        from benchmark.report import check_out_dir

        check_out_dir(args.out, args.overwrite)
    device = _device(args.device)
    distributed = args.distributed or _world_size() > 1
    if args.distributed and "WORLD_SIZE" not in os.environ:
        raise CLIError("--distributed runs under torchrun: torchrun --nproc-per-node N -m kstereo bench ...")
    sgbm = {"protocol": protocol, **_sgbm_options(args.sgbm)}  # SGBM searches the range the protocol gives

    def build(name: str | None, spec: str) -> Method:
        learned = {
            "precision": args.precision,
            "tolerance": args.tolerance,
            "corr": args.corr,
            "memory_check": not args.no_memory_check,
        }
        return make_method(spec, args.iters, name, **(sgbm if spec == "sgbm" else learned))

    if args.predictions:
        methods: list[Method] = [PredictionsMethod(spec, name) for name, spec in map(_named, args.predictions)]
    else:
        from kstereo.models import list_pretrained

        default = [] if args.checkpoint else ["sgbm", *list_pretrained()]
        methods = [build(name, spec) for name, spec in map(_named, args.methods or default)]
    methods += [build(name, spec) for name, spec in map(_named, args.checkpoint)]
    if args.sgbm and not any(isinstance(m, DataRangeSGBMMethod) for m in methods):
        raise CLIError("--sgbm sets the parameters of the sgbm method: add --methods sgbm")
    names = [m.name for m in methods]
    if len(set(names)) != len(names):
        raise CLIError(
            f"two methods share a name: {names}; name them with NAME=PATH (e.g. base=runs/a/model.safetensors)"
        )
    if args.convergence and not any(m.iterative for m in methods):
        raise CLIError("--convergence needs a learned model (a registry name or --checkpoint)")
    if args.convergence:
        protocol = protocol.with_regions("high", "low")
    dataset = _load_dataset(protocol, args.root)
    protocol = protocol.for_dataset(dataset)  # no regions or filters whose files are missing
    if args.adapt is not None:
        if distributed:
            raise CLIError("--adapt runs in one process (not under torchrun)")
        _adapt_methods(args, dataset, methods, device)
    if args.adapt_online:
        if distributed:
            raise CLIError("--adapt-online adapts on the frames in order: it runs in one process (not under torchrun)")
        if args.convergence:
            raise CLIError(
                "--adapt-online changes the model at every frame: it has no per-iteration curves; drop --convergence"
            )
        _adapt_online_methods(args, methods, device)
    if args.submit is not None:
        return _submit(args, dataset, methods, protocol, device)
    if not distributed:
        return _bench(args, dataset, methods, protocol, device, rank=0, distributed=False)
    from kstereo.training.distributed import cleanup_distributed, init_distributed

    info = init_distributed(None if args.device == "auto" else device)
    try:
        return _bench(args, dataset, methods, protocol, info.device, info.rank, info.is_distributed)
    finally:
        cleanup_distributed()


def _adapt_methods(args: argparse.Namespace, dataset: Any, methods: list[Any], device: Any) -> None:
    """``--adapt``: replace each learned model by a copy adapted on the evaluated pairs (their views only)."""
    from benchmark.methods import ModelMethod
    from benchmark.reproduction import adapt_on_pairs, adaptation_pairs

    pairs = adaptation_pairs(dataset, args.max_frames, proxy=not args.adapt_no_proxy)  # ground truth is dropped here
    for m in methods:
        if not isinstance(m, ModelMethod):
            continue
        print(f"kstereo bench: adapting {m.name} on the {len(pairs)} test pair(s), {args.adapt} steps", file=sys.stderr)
        m.model.to(device)
        m.model = adapt_on_pairs(m.model, pairs, args.adapt, iters=m.iters, progress=not args.no_progress)
        m.weights = str(m.model.weights_info)


def _adapt_online_methods(args: argparse.Namespace, methods: list[Any], device: Any) -> None:
    """``--adapt-online``: each learned model becomes an `OnlineAdaptation` of a copy (one step per frame)."""
    from benchmark.baselines import sgbm_proxy
    from benchmark.methods import ModelMethod
    from kstereo.training.adapt import OnlineAdaptation

    for m in methods:
        if not isinstance(m, ModelMethod):
            continue
        m.model.to(device)
        weights = getattr(m.model, "weights_info", m.weights)
        m.model = OnlineAdaptation(m.model, None if args.adapt_no_proxy else sgbm_proxy(), iters=m.iters)
        m.weights = f"{weights}; adapted online, one self-supervised step per frame"
        m.model.weights_info = m.weights  # type: ignore[assignment]


def _world_size() -> int:
    try:
        return int(os.environ.get("WORLD_SIZE") or 1)
    except ValueError:
        return 1


def _bench(
    args: argparse.Namespace, dataset: Any, methods: list[Any], protocol: Any, device: Any, rank: int, distributed: bool
) -> int:
    import warnings

    from benchmark.runner import MissingGroundTruthWarning, run_benchmark

    main = rank == 0
    for m in methods:
        if m.weights == "random" and main:
            print(f"kstereo bench: note: {m.name!r} has random weights (pass --checkpoint PATH)", file=sys.stderr)
    with warnings.catch_warnings():  # said below, in one line
        warnings.simplefilter("ignore", MissingGroundTruthWarning)
        result = run_benchmark(
            dataset,
            methods,
            protocol,
            dataset_name=args.dataset,
            device=device,
            out_dir=args.out,
            save_png=args.png,
            convergence=args.convergence,
            progress=not args.no_progress,
            max_frames=args.max_frames,
            overwrite=args.overwrite,
            distributed=distributed,
            confidence=args.confidence,
        )
    if not main:
        return 0
    missing = result.summary["frames_without_gt"]
    if missing:
        listed = ", ".join(missing[:5]) + (", ..." if len(missing) > 5 else "")
        print(
            f"kstereo bench: warning: {len(missing)} of {result.summary['dataset']['frames']} frames have no valid "
            f"ground truth ({listed}); they are left out of the per-image means (frames_without_gt in summary.json)",
            file=sys.stderr,
        )
    print(result.markdown(), end="")
    if args.out is not None:
        print(f"kstereo bench: reports written to {args.out}", file=sys.stderr)
    return 0
