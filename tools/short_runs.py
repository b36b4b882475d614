"""Short training runs that settle a choice by measurement: the generator's settings and the LSA form.

Each *study* trains a few *variants* identically except for the one thing compared, then evaluates
every run at its training iterations on the embedded Middlebury "Motorcycle" pair (the real image the
synthetic scenes must transfer to) and on the first scenes of the held-out synthetic test split
(`benchmark.reproduction.synthetic_test_set`, drawn with the default generator settings):

- ``generator``: ``raft_stereo_small`` on the synthetic scenes with the default settings and with one
  setting changed at a time — texture source, object count, disparity range, photometric difference
  between the views — plus the default again with another seed, which measures the run-to-run noise
  the differences must exceed.
- ``lsa``: ``wavelet_raft_small`` with the appendix's LSA (``lsa_form="paper"``, a weight in
  ``[0.5, 1)``) and CBAM's (``"cbam"``, a weight in ``(0, 1)``), on the default scenes, two seeds each.

The short recipe (`SHORT`) is the ``small`` recipe shortened: the same batch, iterations, optimizer
and one-cycle schedule, over `SHORT` ``["steps"]`` steps on 96x192 crops, so that a run takes minutes
rather than hours. Its figures rank settings; they are not those of the shipped models.

Run from the repository root (one process per core; a finished variant is skipped, an interrupted one
resumes)::

    python tools/short_runs.py train --study generator --out runs/short --variants default photo_textures
    python tools/short_runs.py table --out runs/short

``train`` writes ``<out>/<study>/<variant>/`` (the training run) and ``<out>/<study>/<variant>.json``
(its evaluation); ``table`` prints the Markdown tables of every study found under ``--out``. The
tables and what they settled are on the docs page ``docs/results/training.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

__all__ = ["SHORT", "STUDIES", "Variant", "evaluate_run", "render_tables", "train_variant"]


@dataclass(frozen=True)
class Variant:
    """One short run: what it changes against the study's first variant.

    Attributes:
        name: the variant's name (its run folder).
        description: what differs, for the table.
        model: registered model name.
        model_options: model config overrides.
        scene_options: `data_loaders.synthetic.make_scene` options of the training scenes.
        augmentation: `kstereo.augmentation.presets.sceneflow` options of the training transform.
        seed: the run's seed (initialization and data order).
        data: ``kstereo train --data`` entries (``synthetic:world=v2@1``, ...) built as the CLI builds them
            (`benchmark.training_data.build_training_data`); empty: ``scene_options`` and
            ``augmentation`` describe the one synthetic set.
        init: start from the model's shipped weights (fine-tuning) instead of a random initialization.
        train_options: recipe fields to change (``lr``, ...).
    """

    name: str
    description: str
    model: str
    model_options: Mapping[str, Any] = field(default_factory=dict)
    scene_options: Mapping[str, Any] = field(default_factory=dict)
    augmentation: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    data: tuple[str, ...] = ()
    init: bool = False
    train_options: Mapping[str, Any] = field(default_factory=dict)


#: The short recipe: the ``small`` recipe's fields that differ.
SHORT: dict[str, Any] = {"steps": 150, "crop_size": (96, 192), "log_every": 10, "save_every": 50}
#: The training scenes' disparity range (the ``small`` recipe's: 3/4 of 192 capped at a quarter of 272 px).
MAX_DISPARITY = 68.0
#: Scenes of the synthetic test split each run is evaluated on.
TEST_SCENES = 50

_R, _W = "raft_stereo_small", "wavelet_raft_small"
#: The transfer study's training sets: the shipped models' world, the realistic world, both, and the
#: realistic world with identical cameras (its geometry and textures without exposure, gamma, noise,
#: blur, JPEG and specular spots), each at the short runs' disparity range.
_V1 = f"synthetic:max_disparity={MAX_DISPARITY:g}@1"
_V2 = f"synthetic:world=v2,max_disparity={MAX_DISPARITY:g}@1"
_V2_GEOMETRY = (
    f"synthetic:world=v2,max_disparity={MAX_DISPARITY:g},exposure=1,gamma=1,noise_std=0,blur_sigma=0,"
    "jpeg_prob=0,num_highlights=0@1"
)
_FINETUNE = {"lr": 2e-4}


def _transfer(name: str, description: str, data: tuple[str, ...]) -> tuple[Variant, ...]:
    return tuple(
        Variant(
            f"{name}_seed{seed}",
            f"{description}, seed {seed}",
            _W,
            data=data,
            init=True,
            train_options=_FINETUNE,
            seed=seed,
        )
        for seed in (0, 1, 2)
    )


_PHOTO, _JITTER, _CBAM = {"image_texture_prob": 1.0}, {"asymmetric_p": 0.6}, {"lsa_form": "cbam"}
#: The studies and their variants; the first variant of each is the reference.
STUDIES: dict[str, tuple[Variant, ...]] = {
    "generator": (
        Variant("default", "default settings (half the surfaces photo-textured, 6 objects, 1-68 px)", _R),
        Variant("default_seed1", "default settings, seed 1 (run-to-run noise)", _R, seed=1),
        Variant("photo_textures", "every surface textured from photographs", _R, scene_options=_PHOTO),
        Variant("many_objects", "12 objects instead of 6", _R, scene_options={"num_shapes": 12}),
        Variant("wide_disparity", "disparities up to 96 px instead of 68", _R, scene_options={"max_disparity": 96.0}),
        Variant(
            "photometric",
            "views colour-jittered apart with p = 0.6 instead of 0.2",
            _R,
            augmentation={"asymmetric_p": 0.6},
        ),
    ),
    "lsa": (
        Variant("paper", "LSA as the appendix writes it: sigma(ReLU(W1 GMP) + ReLU(W2 GAP)), in [0.5, 1)", _W),
        Variant("cbam", "CBAM's LSA: sigma(MLP(GMP) + MLP(GAP)), linear last layer, in (0, 1)", _W, _CBAM),
        Variant("paper_seed1", "appendix form, seed 1", _W, seed=1),
        Variant("cbam_seed1", "CBAM form, seed 1", _W, _CBAM, seed=1),
    ),
    "transfer": (
        _transfer("v1", "shipped weights + short run on the default world", (_V1,))
        + _transfer("v2", "shipped weights + short run on world v2", (_V2,))
        + _transfer("mix", "shipped weights + short run on v1 and v2, half each", (_V1, _V2))
        + _transfer("v2_geometry", "shipped weights + short run on v2 with identical cameras", (_V2_GEOMETRY,))
    ),
}


def _variant(study: str, name: str) -> Variant:
    if study not in STUDIES:
        raise ValueError(f"unknown study {study!r}; expected one of {', '.join(STUDIES)}")
    for variant in STUDIES[study]:
        if variant.name == name:
            return variant
    raise ValueError(
        f"study {study!r} has no variant {name!r}; expected one of {', '.join(v.name for v in STUDIES[study])}"
    )


def train_variant(variant: Variant, out_dir: str | Path, steps: int | None = None, progress: bool = False) -> Path:
    """Train ``variant`` with the short recipe into ``out_dir`` (resuming a run found there).

    Returns:
        The run's last checkpoint.
    """
    from benchmark.training_data import SYNTHETIC_SCENES, build_training_data
    from data_loaders.synthetic import SyntheticStereoDataset
    from kstereo.augmentation import presets
    from kstereo.models import weights_path
    from kstereo.training import Trainer
    from kstereo.training.recipes import get_recipe

    values = {**SHORT, **variant.train_options, **({"steps": steps} if steps else {})}
    if variant.data:
        values["data"] = variant.data
    if variant.init:
        values["init_weights"] = str(weights_path(variant.model))
    config = get_recipe("small").config(
        model=variant.model, model_options=dict(variant.model_options), seed=variant.seed, **values
    )
    if variant.data:
        datasets, weights, transforms = build_training_data(config)
    else:
        h, w = config.crop_size
        scene_options = {"max_disparity": MAX_DISPARITY, **variant.scene_options}
        datasets = [SyntheticStereoDataset(SYNTHETIC_SCENES, h + 16, w + 16, seed=variant.seed, **scene_options)]
        weights, transforms = [1.0], [presets.sceneflow(config.crop_size, **variant.augmentation)]
    out = Path(out_dir)
    resume = (out / "config.json").is_file()
    torch.manual_seed(variant.seed)
    result = Trainer(
        None if resume else config,
        out,
        datasets=datasets,
        weights=weights,
        transforms=transforms,
        resume=resume,
        progress=progress,
    ).fit()
    if result.stopped_by is not None or result.checkpoint is None:
        raise RuntimeError(
            f"{variant.name}: stopped by {result.stopped_by} at step {result.step}; run it again to resume"
        )
    return result.checkpoint


#: Scenes of the realistic world's test split the transfer study adds (the size of the default test split).
V2_TEST_SCENES = 30
#: The scale of the Aloe validation pair in the transfer study: Middlebury's third size (427x370), whose
#: disparities (up to 71 px) lie in the training range, as Motorcycle's quarter size does.
ALOE_SCALE = 1 / 3


def evaluate_run(
    checkpoint: str | Path, iters: int, num_scenes: int = TEST_SCENES, transfer: bool = False
) -> dict[str, Any]:
    """EPE, bad-2 and the frequency-region EPEs of a checkpoint on Motorcycle and the synthetic test split.

    ``checkpoint`` is a training checkpoint folder (``step_*``) or a weights file. With ``transfer``, also
    on the realistic world's test split (`V2_TEST_SCENES` scenes) and on the Aloe pair (`ALOE_SCALE`),
    the real pair the transfer study decides on (Motorcycle is only reported).
    """
    from benchmark.methods import ModelMethod
    from benchmark.protocols import generic, get_protocol
    from benchmark.reproduction import synthetic_test_set
    from benchmark.runner import run_benchmark
    from data_loaders import get_dataset
    from data_loaders.aloe import AloeDataset
    from data_loaders.synthetic import SyntheticStereoDataset
    from kstereo.models import load_model

    path = Path(checkpoint)
    model = load_model(str(path / "model.safetensors" if path.is_dir() else path)).eval()
    synthetic = generic("synthetic", "test").with_regions("high", "low")
    test = synthetic_test_set(num_scenes)
    sets = {"motorcycle": (get_dataset("motorcycle"), get_protocol("motorcycle")), "synthetic": (test, synthetic)}
    if transfer:
        v2 = SyntheticStereoDataset(
            V2_TEST_SCENES,
            test.height,
            test.width,
            seed=test.seed,
            split="test",
            world="v2",
            max_disparity=test.scene_kwargs.get("max_disparity", MAX_DISPARITY),
        )
        sets["synthetic_v2"] = (v2, synthetic)
        sets["aloe"] = (AloeDataset(scale=ALOE_SCALE), get_protocol("aloe"))
    out: dict[str, Any] = {}
    for key, (dataset, protocol) in sets.items():
        method = ModelMethod(model, model.model_name, "short run", iters)
        pooled = run_benchmark(dataset, [method], protocol, progress=False).summary["methods"][0]["metrics"]["pooled"]
        out[key] = {
            "epe": pooled["all"]["epe"],
            "bad2": pooled["all"]["bad2"],
            "epe_high": pooled["high"]["epe"],
            "epe_low": pooled["low"]["epe"],
        }
    return out


def _loss_tail(run_dir: Path, last: int = 3) -> float:
    """The mean training loss of the last ``last`` log records (smoother than one batch's)."""
    records = [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines() if line.strip()]
    losses = [r["loss"] for r in records if r.get("kind") == "train" and "loss" in r]
    tail = losses[-last:]
    return sum(tail) / len(tail) if tail else float("nan")


def render_tables(results: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """Markdown tables ``{study: {variant: result}}``, one per study, in `STUDIES` order.

    Columns: EPE, bad-2 and EPE in the high-frequency region on Motorcycle and on the synthetic test
    split, the training loss of the last log records and the training minutes (EPE-low, nearly all
    pixels, is in the JSON).

    Examples:
        >>> m = {"epe": 5.0, "bad2": 50.0, "epe_high": 6.0, "epe_low": 4.9}
        >>> r = {"description": "d", "steps": 10, "loss": 9.0, "seconds": 60.0, "motorcycle": m, "synthetic": m}
        >>> print(render_tables({"lsa": {"cbam": r}}).splitlines()[4])
        | cbam | d | 5.00 | 50.0 | 6.00 | 5.00 | 50.0 | 6.00 | 9.00 | 1.0 |
    """
    lines: list[str] = []
    for study in STUDIES:
        rows = results.get(study)
        if not rows:
            continue
        if study == "transfer":
            lines += render_transfer(rows)
            continue
        steps = sorted({r["steps"] for r in rows.values()})
        lines += [
            f"### Study `{study}` ({', '.join(map(str, steps))} steps)",
            "",
            "| variant | what differs | Moto EPE | Moto bad-2 % | Moto EPE-high | synth EPE | synth bad-2 % "
            "| synth EPE-high | final loss | minutes |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        known = [v.name for v in STUDIES[study]]
        order = [n for n in known if n in rows] + sorted(set(rows) - set(known))
        for name in order:
            r = rows[name]
            cells = [name, r["description"]]
            for key in ("motorcycle", "synthetic"):
                cells += [f"{r[key]['epe']:.2f}", f"{r[key]['bad2']:.1f}", f"{r[key]['epe_high']:.2f}"]
            cells += [f"{r['loss']:.2f}", f"{r['seconds'] / 60:.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


#: The transfer study's columns: (result key, label); Aloe first, the pair it decides on.
TRANSFER_SETS = (("aloe", "Aloe"), ("synthetic", "v1 test"), ("synthetic_v2", "v2 test"), ("motorcycle", "Moto"))


def render_transfer(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The transfer study's tables: per variant the mean and spread (max - min) over its seeds, then every run.

    A variant is a run name without its ``_seed<N>`` suffix; ``shipped`` (the starting weights, no
    steps) is its own row. Columns: EPE and bad-2 on each of `TRANSFER_SETS`.

    Examples:
        >>> m = {"epe": 2.0, "bad2": 20.0, "epe_high": 6.0, "epe_low": 1.9}
        >>> r = {"steps": 150, "loss": 9.0, "seconds": 60.0, **{k: m for k, _ in TRANSFER_SETS}}
        >>> n = {**r, "aloe": {**m, "epe": 3.0}}
        >>> print(render_transfer({"v2_seed0": r, "v2_seed1": n})[4][:51])
        | v2 | 2 | 2.50 ± 1.00 | 20.0 ± 0.0 | 2.00 ± 0.00 |
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for name, row in rows.items():
        groups.setdefault(name.split("_seed")[0], []).append(row)
    header = "| variant | runs | " + " | ".join(f"{label} EPE | {label} bad-2 %" for _, label in TRANSFER_SETS) + " |"
    rule = "|---|---|" + "---|---|" * len(TRANSFER_SETS)
    steps = sorted({r["steps"] for r in rows.values() if r.get("steps")})
    lines = [f"### Study `transfer` ({', '.join(map(str, steps))} steps; mean ± spread over seeds)", "", header, rule]
    for group, members in groups.items():
        cells = [group, str(len(members))]
        for key, _ in TRANSFER_SETS:
            for metric, digits in (("epe", 2), ("bad2", 1)):
                values = [m[key][metric] for m in members]
                mean, spread = sum(values) / len(values), max(values) - min(values)
                cells.append(f"{mean:.{digits}f} ± {spread:.{digits}f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "| run | " + header[len("| variant | runs | ") :], "|---|" + "---|---|" * len(TRANSFER_SETS)]
    for name in sorted(rows):
        cells = [name] + [f"{rows[name][k][m]:.{d}f}" for k, _ in TRANSFER_SETS for m, d in (("epe", 2), ("bad2", 1))]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _collect(out: Path) -> dict[str, dict[str, Any]]:
    results: dict[str, dict[str, Any]] = {}
    for study in STUDIES:
        for path in sorted((out / study).glob("*.json")):
            results.setdefault(study, {})[path.stem] = json.loads(path.read_text())
    return results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools/short_runs.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train and evaluate variants of a study")
    train.add_argument("--study", required=True, choices=list(STUDIES))
    train.add_argument("--variants", nargs="+", default=None, help="default: all of the study's")
    train.add_argument("--out", required=True, help="output folder")
    train.add_argument("--steps", type=int, default=None, help=f"steps per run (default {SHORT['steps']})")
    train.add_argument("--progress", action="store_true", help="show a progress bar")
    base = sub.add_parser("shipped", help="evaluate the shipped weights a fine-tuning study starts from")
    base.add_argument("--study", required=True, choices=[n for n, vs in STUDIES.items() if any(v.init for v in vs)])
    base.add_argument("--out", required=True, help="output folder")
    table = sub.add_parser("table", help="print the tables of the studies found under --out")
    table.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.command == "table":
        results = _collect(out)
        if not results:
            print(f"no study results under {out}", file=sys.stderr)
            return 2
        print(render_tables(results))
        return 0
    if args.command == "shipped":
        from kstereo.io import atomic_write_text
        from kstereo.models import weights_path

        model = STUDIES[args.study][0].model
        metrics = evaluate_run(weights_path(model), iters=8, transfer=args.study == "transfer")
        record = {"description": f"{model}, the shipped weights (no steps)", "steps": 0, **metrics}
        atomic_write_text(out / args.study / "shipped.json", json.dumps(record, indent=1), make_parents=True)
        print(f"shipped: {json.dumps(metrics)}")
        return 0
    if args.steps is not None and args.steps < 1:
        print(f"--steps must be at least 1, got {args.steps}", file=sys.stderr)
        return 2
    try:
        variants = [_variant(args.study, n) for n in (args.variants or [v.name for v in STUDIES[args.study]])]
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    from kstereo.io import atomic_write_text

    for variant in variants:
        target = out / args.study / f"{variant.name}.json"
        if target.is_file():
            print(f"{variant.name}: done ({target})")
            continue
        run_dir = out / args.study / variant.name
        start = time.perf_counter()
        checkpoint = train_variant(variant, run_dir, args.steps, args.progress)
        trained = time.perf_counter() - start
        config = json.loads((run_dir / "config.json").read_text())
        metrics = evaluate_run(checkpoint, iters=config["train_iters"], transfer=args.study == "transfer")
        record = {
            "description": variant.description,
            "variant": {k: v for k, v in variant.__dict__.items() if k not in ("name", "description")},
            "steps": config["steps"],
            "loss": _loss_tail(run_dir),
            "seconds": trained,
            "threads": torch.get_num_threads(),
            **metrics,
        }
        atomic_write_text(target, json.dumps(record, indent=1, default=dict))
        moto = metrics["motorcycle"]
        print(
            f"{variant.name}: Motorcycle EPE {moto['epe']:.2f} px, bad-2 {moto['bad2']:.1f} % ({trained / 60:.1f} min)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
