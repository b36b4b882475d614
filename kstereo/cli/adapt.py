"""``kstereo adapt``: adapt a model to your own rectified pairs, self-supervised (no ground truth).

Usage (shell):

    kstereo adapt --model wavelet_raft_small --data pairs:my_pairs --steps 300 --out runs/mine
    kstereo adapt --checkpoint runs/a/model.safetensors --data pairs:my_pairs --out runs/mine-a
    kstereo adapt --resume runs/mine                     # continue exactly where it stopped
    kstereo bench --checkpoint runs/mine/model.safetensors    # the result loads everywhere

``--data pairs:DIR`` is a folder of rectified pairs ([`data_loaders.pairs`][data_loaders.pairs]:
``DIR/left/*`` + ``DIR/right/*``, ``*_left.*`` / ``*_right.*``, or ``im0`` / ``im1`` per folder); any
other ``NAME:ROOT`` dataset is accepted too, reduced to its two views (its ground truth is never
read). The recipe is [`kstereo.training.adapt`][kstereo.training.adapt]'s: the training engine with
the self-supervised objective (photometric SSIM + L1, edge-aware smoothness, L1 to OpenCV SGBM's
left-right-checked disparities; ``--no-proxy`` drops the last), AdamW at a constant learning rate,
random crops. Checkpoints, the progress bar, SIGINT/SIGTERM (a checkpoint at the next step, exit 130
/ 143) and ``--resume`` are ``kstereo train``'s.

The result, ``RUN/model.safetensors``, is a kstereo checkpoint: `load_model`, ``kstereo predict
--checkpoint``, ``kstereo bench --checkpoint`` and ``kstereo export`` take it. Its header keeps the
source model's record (recipe, steps, data) and adds ``extra.adapted``: the steps, the data, the
recipe's values and the weights it started from; the reports' weights column reads e.g.
``trained, small, 1200; adapted 300 self-supervised on pairs:my_pairs``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from typing import Any

from kstereo.cli import CLIError

HELP = "adapt a model to a folder of rectified pairs without ground truth (self-supervised), or --resume it"

_SOURCE_FILE = "adapt_source.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``kstereo adapt``."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--model", help="registry model name, with its shipped weights (default: wavelet_raft_small)")
    source.add_argument("--checkpoint", "--weights", dest="checkpoint", help="a kstereo checkpoint (.safetensors)")
    source.add_argument("--official", help="an official RAFT-Stereo or IGEV-Stereo checkpoint (.pth)")
    parser.add_argument(
        "--data", metavar="pairs:DIR", help="the pairs to adapt on: pairs:DIR, or any NAME:ROOT dataset"
    )
    parser.add_argument("--steps", type=int, help="optimizer steps (default 100)")
    parser.add_argument("--lr", type=float, help="AdamW's constant learning rate (default 2e-4)")
    parser.add_argument("--crop", type=int, nargs=2, metavar=("H", "W"), help="random crop (default 224 448)")
    parser.add_argument("--iters", type=int, help="update iterations (default: the model's)")
    parser.add_argument("--seed", type=int, help="default 0")
    parser.add_argument("--no-proxy", action="store_true", help="no SGBM proxy labels (photometric + smoothness)")
    parser.add_argument("--sgbm-range", type=int, metavar="D", help="SGBM's search range (default: width / 4)")
    parser.add_argument("--out", help="run folder (default runs/adapt-<model>-<date>-<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the adaptation in DIR from its newest checkpoint")
    parser.add_argument("--save-every", type=int, help="steps between checkpoints (default 0: at the end only)")
    parser.add_argument(
        "--save-every-minutes", type=float, metavar="MIN", help="also save every MIN minutes (default 10; 0: off)"
    )
    parser.add_argument("--device", help="auto (default), cpu, cuda, ...")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--break-lock", action="store_true", help="take over a run folder whose lock is stale")


def _open_pairs(spec: str) -> Any:
    import data_loaders
    from kstereo.training.config import parse_data_spec

    try:
        data = parse_data_spec(spec)
    except ValueError as err:
        raise CLIError(f"--data: {err}") from None
    return data_loaders.get_dataset(data.name, data.root)


def _source_record(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The model to adapt and what its header says about it (kept in the adapted checkpoint)."""
    from kstereo.checkpoint import read_checkpoint_header
    from kstereo.models import list_pretrained, load_model, weights_path

    spec = args.official or args.checkpoint or args.model or "wavelet_raft_small"
    pretrained = not (args.official or args.checkpoint) and spec in list_pretrained()
    model = load_model(spec, pretrained=pretrained)
    header: dict[str, Any] = {}
    if pretrained:
        header = read_checkpoint_header(weights_path(spec))
    elif str(spec).endswith(".safetensors"):
        header = read_checkpoint_header(spec)
    extra = {k: v for k, v in (header.get("extra") or {}).items() if k not in ("adapted", "training_step")}
    return model, {"spec": str(spec), "weights": str(model.weights_info), "extra": extra}


def _write_result(out: str, model: Any, source: dict[str, Any], config: Any, proxy: bool) -> str:
    from kstereo.checkpoint import save_checkpoint

    adapted = {
        "steps": config.steps,
        "data": config.data[0] if config.data else "",
        "recipe": "self_supervised",
        "from": source["weights"],
        "source": source["spec"],
        "lr": config.lr,
        "crop_size": list(config.crop_size),
        "train_iters": config.train_iters,
        "seed": config.seed,
        "proxy": "sgbm" if proxy else None,
        "loss": dict(config.objective_options),
    }
    path = os.path.join(out, "model.safetensors")
    extra = {**source["extra"], "adapted": adapted}
    if "train_iters" not in extra:  # evaluated at the iterations it was adapted with
        extra["train_iters"] = config.train_iters
    save_checkpoint(model, path, extra=extra)
    return path


def run(args: argparse.Namespace) -> int:
    """Adapt; returns 0 when done, 128 + the signal's number when stopped by one."""
    import dataclasses

    from benchmark.baselines import sgbm_proxy
    from kstereo.cli._device import parse_device
    from kstereo.training import Trainer, TrainingInterrupted, find_resumable_checkpoint
    from kstereo.training.adapt import UnlabeledPairs, _crop_for, _RandomPairCrop, adapt_config

    for flag in ("steps", "iters", "sgbm_range"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise CLIError(f"--{flag.replace('_', '-')}: expected at least 1, got {value}")
    if args.device:
        parse_device(args.device)
    if args.resume:
        given = [f"--{k}" for k in ("model", "checkpoint", "official", "data", "steps", "lr", "crop", "iters", "seed")]
        given = [g for g in given if getattr(args, g[2:]) is not None]
        if given or (args.out and args.out != args.resume):
            raise CLIError(f"--resume continues with the saved settings; drop {', '.join(given or ['--out'])}")
        out = args.resume
        try:
            with open(os.path.join(out, _SOURCE_FILE), encoding="utf-8") as f:
                record = json.load(f)
        except FileNotFoundError:
            raise CLIError(f"--resume {out}: not a kstereo adapt run (no {_SOURCE_FILE})") from None
        source, proxy, sgbm_range = record["source"], record["proxy"], record["sgbm_range"]
        ckpt, _ = find_resumable_checkpoint(os.path.join(out, "checkpoints"))
        if ckpt is None:
            raise CLIError(f"--resume {out}: no checkpoint (checkpoints/step_*) to continue from")
        from kstereo.training import TrainConfig

        config = TrainConfig.from_checkpoint(ckpt)
        if args.device:
            config = dataclasses.replace(config, device=args.device)
        model = None
    else:
        if not args.data:
            raise CLIError("--data pairs:DIR is needed (a folder of rectified pairs)")
        from kstereo.training.config import parse_data_spec

        try:
            parse_data_spec(args.data)
        except ValueError as err:
            raise CLIError(f"--data: {err}") from None
        model, source = _source_record(args)
        proxy, sgbm_range = not args.no_proxy, args.sgbm_range
        overrides = {
            k: v
            for k, v in (("steps", args.steps), ("lr", args.lr), ("seed", args.seed), ("device", args.device))
            if v is not None
        }
        if args.crop:
            overrides["crop_size"] = tuple(args.crop)
        overrides["save_every"] = args.save_every or 0
        overrides["save_every_minutes"] = 10.0 if args.save_every_minutes is None else args.save_every_minutes
        config = adapt_config(model, args.iters, data=(args.data,), **overrides)
        out = args.out or f"runs/adapt-{config.model}-{time.strftime('%Y%m%d-%H%M%S')}"
    pairs = UnlabeledPairs(_open_pairs(config.data[0]), sgbm_proxy(sgbm_range) if proxy else None)
    crop = _crop_for(pairs, config.crop_size)
    if not args.resume:
        config = dataclasses.replace(config, crop_size=crop)
    print(
        f"kstereo adapt: recipe self_supervised: {config.model} from {source['weights']}, {len(pairs)} pair(s) of "
        f"{config.data[0]}, crop {crop[0]}x{crop[1]}, {config.train_iters} iterations, lr {config.lr:g}, "
        f"{config.steps} steps, proxy {'SGBM' if proxy else 'none'}",
        flush=True,
    )
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("kstereo adapt: %(message)s"))
    log = logging.getLogger("kstereo.training")
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        trainer = Trainer(
            config,
            out,
            datasets=[pairs],
            transforms=_RandomPairCrop(crop),
            model=model,
            resume=bool(args.resume),
            progress=not args.no_progress,
            memory_check=False,
            break_lock=args.break_lock,
        )
        if not args.resume:
            from kstereo.io import atomic_write_text

            os.makedirs(out, exist_ok=True)
            record = {"source": source, "proxy": proxy, "sgbm_range": sgbm_range}
            atomic_write_text(os.path.join(out, _SOURCE_FILE), json.dumps(record, indent=1))
        try:
            result = trainer.fit()
        except TrainingInterrupted as stop:
            print(
                f"kstereo adapt: stopped at once by a second {signal.Signals(stop.signum).name}; continue from the "
                f"last checkpoint with --resume {out}",
                file=sys.stderr,
            )
            return stop.exit_code
    finally:
        log.removeHandler(handler)
    if result.stopped_by is not None:
        print(
            f"kstereo adapt: {result.stopped_by}: saved step {result.step} in {result.checkpoint}; "
            f"continue with: kstereo adapt --resume {out}",
            flush=True,
        )
        return 128 + int(getattr(signal.Signals, result.stopped_by, signal.SIGTERM))
    assert trainer.base_model is not None
    path = _write_result(out, trainer.base_model, source, config, proxy)
    print(f"kstereo adapt: {result.step} steps done; adapted model: {path}")
    return 0
