"""Turn a finished training run into shipped weights: ``kstereo/models/weights/<model>.safetensors``.

Run from the repository root, on a ``kstereo train`` run folder whose newest checkpoint reached the
run's last step:

    python -m benchmark.reproduction measure --models wavelet_raft_small \
        --wavelet runs/wave/checkpoints/step_00001200/model.safetensors --out runs/repro-wave
    python tools/package_weights.py runs/wave --results runs/repro-wave/results.json --trained-on "a 2-core CPU"

The file is in the kstereo checkpoint format (`kstereo.checkpoint.save_checkpoint`, written
atomically); its header's ``extra`` records the recipe, the steps, the data, the seed, the commit, where
the steps ran and the evaluation (``--results``: the ``measure`` output for that checkpoint), which the
model cards of the model zoo page (``tools/make_model_zoo.py``) show. Its ``recipe`` and ``step`` make the
loaded model's ``weights_info`` (``trained, <recipe>, <steps>``), its ``train_iters`` the iterations the
model runs by default. A run that fine-tunes trained weights (``kstereo train --init <packaged file>``) is a
further stage of them: the header lists every stage in ``extra["stages"]`` (each with its data, seed, learning
rate, commit and machine, and the file and sha256 it started from) and ``step`` counts all their steps.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from benchmark.reproduction import pooled_metrics
from benchmark.training_data import build_training_data
from kstereo.checkpoint import read_checkpoint_header, save_checkpoint
from kstereo.models import load_model
from kstereo.training.checkpointing import find_resumable_checkpoint
from kstereo.training.config import TrainConfig

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / "kstereo" / "models" / "weights"


def _git_commit() -> str:
    try:
        text = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True, timeout=30
        ).stdout
        return text.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_run(
    run_dir: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    results: Mapping[str, Any] | None = None,
    commit: str | None = None,
    trained_on: str = "",
    overwrite: bool = False,
) -> Path:
    """Write a training run's final weights as a shipped weights file, its provenance in the header.

    Args:
        run_dir: a ``kstereo train`` run folder whose newest checkpoint reached the run's last step.
        out: the file to write (default ``kstereo/models/weights/<model>.safetensors`` of this repository).
        results: the ``python -m benchmark.reproduction measure`` results of that checkpoint; its figures
            for this model go into the header.
        commit: the commit the run trained with (default: this checkout's ``HEAD``).
        trained_on: where the steps ran, in words.
        overwrite: replace an existing file.

    Returns:
        The path written.

    Raises:
        ValueError: if the run has not finished (its newest checkpoint is before its last step).
        FileExistsError: if ``out`` exists and ``overwrite`` is false.
    """
    run = Path(run_dir)
    config = TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
    checkpoint, _damaged = find_resumable_checkpoint(run / "checkpoints")
    if checkpoint is None:
        raise ValueError(f"{run}: no intact checkpoint")
    step = int(checkpoint.name.rsplit("_", 1)[-1])
    if step != config.steps:
        raise ValueError(f"{run}: the newest checkpoint is step {step} of {config.steps}; finish the run first")
    model = load_model(checkpoint / "model.safetensors")
    name = model.model_name
    target = Path(out) if out is not None else WEIGHTS / f"{name}.safetensors"
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target} exists; pass overwrite=True (--overwrite) to replace it")
    train_set = build_training_data(config)[0][0] if not config.data else None
    data = (
        f"synthetic: {len(train_set)} scenes of {train_set.height}x{train_set.width}, seed {train_set.seed}, "
        f"options {json.dumps(train_set.scene_kwargs, sort_keys=True)}, with the Scene Flow augmentation preset"
        if train_set is not None
        else ", ".join(config.data)
    )
    evaluation: dict[str, Any] = {}
    evaluation_iters = None
    if results is not None:
        # measure scores each model at its default iterations (results of older runs: at the curves' end)
        evaluation_iters = results.get("models", {}).get(name, {}).get("iters", results.get("iters"))
        for dataset in results["datasets"]:
            evaluation[dataset] = {
                region: {k: v for k, v in metrics.items() if k in ("epe", "bad1", "bad2", "bad3")}
                for region, metrics in pooled_metrics(results, dataset, name).items()
            }
    extra = {
        "recipe": config.recipe,
        "step": step,
        "steps": config.steps,
        "batch_size": config.batch_size,
        "crop_size": list(config.crop_size),
        "train_iters": config.train_iters,
        "data": data,
        "seed": config.seed,
        "commit": commit or _git_commit(),
        "trained_on": trained_on,
        "evaluation": evaluation,
    }
    earlier, init = _earlier_stages(config, checkpoint / "model.safetensors")
    if earlier:
        # a fine-tune of trained weights: the header counts every step the weights have seen
        this = {key: extra[key] for key in _STAGE_KEYS}
        this.update(lr=config.lr, init=init)
        extra["stages"] = [*earlier, this]
        extra["step"] = extra["steps"] = sum(int(stage["steps"]) for stage in extra["stages"])
    if evaluation_iters is not None:
        extra["evaluation_iters"] = evaluation_iters
    target.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(model, target, extra=extra)
    return target


#: What a header records of each stage of training (``extra["stages"]``).
_STAGE_KEYS = ("recipe", "steps", "batch_size", "crop_size", "train_iters", "data", "seed", "commit", "trained_on")


def _describe_init(path: Path) -> str:
    """The weights a fine-tune started from: the file's name and sha256 (a path of the machine is not kept)."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return f"{path.name} sha256 {digest}"


def _earlier_stages(config: TrainConfig, final: Path) -> tuple[list[dict[str, Any]], str | None]:
    """The stages of training behind a fine-tune's ``init_weights``, and the file it started from.

    ``([], None)`` where there are none to count: a run that continues from weights alone
    (``start_step``) is the same stage, and an init without a kstereo training record (random, an
    official checkpoint) has no stage. Weights packaged from a fine-tune list their stages, so a fine-tune
    of those extends the list. Packaging a run again after its weights replaced its own init (the shipped
    file it fine-tuned) reads that file's record of the stages before this run, not this run twice.
    """
    if config.init_weights is None or config.start_step:
        return [], None
    path = Path(str(config.init_weights))
    try:
        extra = read_checkpoint_header(path).get("extra") or {}
    except ValueError:  # an official .pth: no kstereo header
        return [], None
    stages = [dict(stage) for stage in extra.get("stages", [])]
    if stages and _same_tensors(path, final):  # the init is this run's packaged result
        return stages[:-1], stages[-1].get("init")
    if not stages and extra.get("step") is not None:
        stage = {key: extra.get(key) for key in _STAGE_KEYS}
        stages = [{**stage, "steps": int(extra["step"])}]
    return stages, _describe_init(path) if stages else None


def _same_tensors(a: Path, b: Path) -> bool:
    """Whether two safetensors files hold the same tensors (names, shapes and values)."""
    from safetensors.torch import load_file

    left, right = load_file(str(a)), load_file(str(b))
    return left.keys() == right.keys() and all(torch.equal(left[k], right[k]) for k in left)


def main(argv: Sequence[str] | None = None) -> int:
    """``python tools/package_weights.py RUN [--results R] [--out F] ...``; returns the exit code."""
    parser = argparse.ArgumentParser(prog="tools/package_weights.py", description=__doc__.split("\n")[0])
    parser.add_argument("run", help="the training run folder")
    parser.add_argument("--results", default=None, help="the measure results.json of the run's final checkpoint")
    parser.add_argument(
        "--out", default=None, help="the weights file (default kstereo/models/weights/<model>.safetensors)"
    )
    parser.add_argument("--commit", default=None, help="the commit the run trained with (default HEAD)")
    parser.add_argument("--trained-on", default="", help="where the steps ran, in words")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing weights file")
    args = parser.parse_args(argv)
    try:
        results = json.loads(Path(args.results).read_text()) if args.results else None
    except (OSError, ValueError) as error:
        print(f"error: --results {args.results}: expected the JSON that measure writes: {error}", file=sys.stderr)
        return 2
    try:
        path = package_run(args.run, args.out, results, args.commit, args.trained_on, args.overwrite)
    except (ValueError, FileExistsError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
