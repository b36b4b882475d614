"""The Reproduction page: the shipped small models measured against SGBM and against each other.

Three steps, each a subcommand of ``python -m benchmark.reproduction``:

``measure``
    Evaluates SGBM and the small models (``raft_stereo_small``, ``wavelet_raft_small``, and the ``w/o HPU``
    ablation ``wavelet_raft_small_gru`` where its weights ship or ``--gru`` names a checkpoint) on a
    held-out synthetic test split (`SyntheticStereoDataset` with ``split="test"``: a seed stream no
    training set reaches) and on the embedded Middlebury "Motorcycle" pair, with the benchmark
    harness (`benchmark.runner.run_benchmark`): EPE, bad-1/2/3, EPE in the high- and low-frequency
    regions (`kstereo.metrics.frequency_masks`: the paper's Canny masks), and the per-iteration
    curves 1..32 (`benchmark.convergence`). Writes ``results.json`` and the convergence plots into
    ``--out``. The models are the shipped weights (``create_model(name, pretrained=True)``) unless
    ``--raft``/``--wavelet``/``--gru`` name checkpoints (a training run's ``model.safetensors``).
``package``
    Turns a training run's final checkpoint into the shipped weights
    ``kstereo/models/weights/<model>.safetensors``: the kstereo checkpoint format, its header's
    ``extra`` recording the recipe, the steps, the data, the seed, the commit and the evaluation
    (``--results``: the ``measure`` output for that checkpoint).
``page``
    Writes ``docs/reproduction.md`` from ``results.json`` (and copies the plots to ``docs/img``).

Run::

    python -m benchmark.reproduction measure --out runs/repro
    python -m benchmark.reproduction page runs/repro/results.json

The two models can be measured apart (for instance each as soon as its training run ends):
``measure --models raft_stereo_small --out runs/repro`` and then
``measure --models wavelet_raft_small --out runs/repro --add`` (`merge_results`).

The paper's "w/o HPU" ablation at the same scale, ``wavelet_raft_small_gru`` (`ABLATIONS`), joins them
where it ships weights (or ``--gru`` names a checkpoint): its figures go into every table and into a
section of its own, against the paper's ablation table.

The goals the page reports as reached or not come from the trained-models issue and the paper:
Wavelet-RAFT-small has a lower EPE in the high-frequency region than RAFT-Stereo-small at equal
iterations; Wavelet-RAFT-small at 8 iterations is no worse than RAFT-Stereo-small at 32; both
trained models beat SGBM on Motorcycle (bad-2 and EPE).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "ABLATIONS",
    "LABELS",
    "MODELS",
    "TEST_SCENES",
    "ablation_rows",
    "default_models",
    "evaluate",
    "goals",
    "iterations_to_reach",
    "merge_results",
    "package_run",
    "render_page",
    "synthetic_test_set",
]

#: The compared models: (registry name, label on the page).
MODELS: tuple[tuple[str, str], ...] = (
    ("raft_stereo_small", "RAFT-Stereo-small"),
    ("wavelet_raft_small", "Wavelet-RAFT-small"),
)
#: The paper's ablations trained at the same scale: (registry name, label); measured where they ship weights.
ABLATIONS: tuple[tuple[str, str], ...] = (("wavelet_raft_small_gru", "Wavelet-RAFT-small w/o HPU"),)
#: Page labels of every model the page knows.
LABELS: dict[str, str] = dict(MODELS + ABLATIONS)
#: The paper's ablation table (its "Ablation study of the effectiveness of proposed modules", Scene Flow
#: test set): EPE (px) and D1 (%). Its runs are shorter than the main tables' (batch 6, 100k steps against
#: batch 8, 200k), hence other figures than `PAPER_SCENEFLOW`'s.
PAPER_ABLATION: dict[str, tuple[float, float]] = {
    "Baseline (RAFT-Stereo)": (0.62, 8.40),
    "w/o HPU": (0.58, 7.29),
    "Full model (Wavelet-RAFT)": (0.52, 6.21),
}
#: Scenes of the held-out synthetic test split.
TEST_SCENES = 200
#: Iterations of the evaluation (the curves run 1..ITERS).
ITERS = 32
#: The paper's Scene Flow figures (Tables 1, 3 and 7 of the paper), for the side-by-side table.
PAPER_SCENEFLOW: dict[str, dict[str, float]] = {
    "RAFT-Stereo": {"epe": 0.53, "epe_high": 34.00, "epe_low": 0.72, "epe_at_8": math.nan, "epe_at_32": 0.53},
    "Wavelet-RAFT": {"epe": 0.46, "epe_high": 26.48, "epe_low": 0.56, "epe_at_8": 0.52, "epe_at_32": 0.46},
}


def synthetic_test_set(num_scenes: int = TEST_SCENES, recipe: str = "small") -> Any:
    """The held-out synthetic test split, drawn like the recipe's training scenes.

    Same size (the recipe's crop plus 16 pixels), disparity range and generator options as the
    training scenes of ``kstereo train --recipe <recipe>``, from the ``split="test"`` seed stream, which
    no training set reaches.
    """
    from data_loaders.synthetic import SyntheticStereoDataset
    from kstereo.cli.train_data import build_training_data
    from kstereo.training.recipes import get_recipe

    train = build_training_data(get_recipe(recipe).config())[0][0]
    return SyntheticStereoDataset(
        num_scenes, train.height, train.width, seed=train.seed, split="test", **train.scene_kwargs
    )


def default_models() -> list[str]:
    """The models ``measure`` evaluates by default: both `MODELS` and the `ABLATIONS` that ship weights."""
    from kstereo.models import list_pretrained

    shipped = set(list_pretrained())
    return [name for name, _ in MODELS] + [name for name, _ in ABLATIONS if name in shipped]


def _load(name: str, checkpoint: str | None) -> torch.nn.Module:
    from kstereo.models import load_model

    model = load_model(checkpoint) if checkpoint else load_model(name, pretrained=True)
    if getattr(model, "model_name", name) != name:
        raise ValueError(f"{checkpoint} holds a {model.model_name!r} model, not {name!r}")
    return model.eval()


def evaluate(
    checkpoints: Mapping[str, str | None] | None = None,
    num_scenes: int = TEST_SCENES,
    iters: int = ITERS,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run SGBM and the small models on the synthetic test split and on Motorcycle.

    Args:
        checkpoints: ``{registry name: checkpoint path or None}`` (``None``: the shipped weights);
            default: the shipped weights of `default_models` (both `MODELS`, the shipped `ABLATIONS`).
        num_scenes: scenes of the synthetic test split.
        iters: evaluation iterations (the curves run 1..iters).
        out_dir: where the convergence plots go (none when ``None``).
        progress: show progress bars.

    Returns:
        ``{"datasets": {name: {"summary": ..., "convergence": ...}}, "models": {...}, "machine": ...}``.
    """
    from benchmark.methods import ModelMethod, make_method
    from benchmark.protocols import generic, get_protocol
    from benchmark.runner import run_benchmark
    from data_loaders import get_dataset

    checkpoints = dict(checkpoints or dict.fromkeys(default_models()))
    labels = LABELS
    models = {name: _load(name, path) for name, path in checkpoints.items()}
    synthetic = generic("synthetic", "test").with_regions("high", "low")
    sets = {
        "synthetic": (synthetic_test_set(num_scenes), synthetic),
        "motorcycle": (get_dataset("motorcycle"), get_protocol("motorcycle")),
    }
    out: dict[str, Any] = {"datasets": {}, "models": {}, "iters": iters, "machine": _machine()}
    for name, model in models.items():
        out["models"][name] = {
            "label": labels.get(name, name),
            "weights": str(getattr(model, "weights_info", "")),
            "checkpoint": checkpoints[name],
            "parameters": sum(p.numel() for p in model.parameters()),
        }
    for key, (dataset, protocol) in sets.items():
        methods = [make_method("sgbm", protocol=protocol)]
        methods += [ModelMethod(m, n, str(getattr(m, "weights_info", "")), iters) for n, m in models.items()]
        start = time.perf_counter()
        result = run_benchmark(dataset, methods, protocol, convergence=True, progress=progress)
        out["datasets"][key] = {
            "frames": len(dataset),
            "size": list(dataset[0].left.shape[-2:]),
            "seconds": time.perf_counter() - start,
            "summary": result.summary,
            "convergence": result.convergence,
        }
    if all(name in models for name, _ in MODELS):
        out["goals"] = goals(out)
    if out_dir is not None:
        plot_results(out, out_dir)
    return out


def _settings(results: Mapping[str, Any]) -> dict[str, Any]:
    """The measurement settings of a results file that ``measure --add`` must match."""
    return {"iters": results.get("iters"), "scenes": results.get("datasets", {}).get("synthetic", {}).get("frames")}


def merge_results(base: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the models measured in ``new`` added, or replacing their earlier figures.

    Lets the two models be measured in separate processes (one as soon as its run ends, the other
    later). SGBM's figures are taken from ``new`` (it is deterministic: both runs compute the same);
    the goals are recomputed. Both must be of the same test set and iterations.

    Raises:
        ValueError: if the two differ in iterations, datasets, frames or frame size.

    Examples:
        >>> def one(name, epe):
        ...     entry = {"name": name, "metrics": {"pooled": {"all": {"epe": epe}}}}
        ...     data = {"frames": 1, "size": [4, 4], "seconds": 1.0, "summary": {"methods": [entry]},
        ...             "convergence": {name: {}}}
        ...     return {"iters": 2, "models": {name: {}}, "datasets": {"d": data}, "machine": {}}
        >>> merged = merge_results(one("a", 1.0), one("b", 2.0))
        >>> [m["name"] for m in merged["datasets"]["d"]["summary"]["methods"]], merged["datasets"]["d"]["seconds"]
        (['a', 'b'], 2.0)
    """
    if base["iters"] != new["iters"]:
        raise ValueError(f"cannot merge results of {base['iters']} and {new['iters']} iterations")
    if set(base["datasets"]) != set(new["datasets"]):
        raise ValueError(f"cannot merge results of datasets {sorted(base['datasets'])} and {sorted(new['datasets'])}")
    out = json.loads(json.dumps(base, default=str))
    out["models"].update(new["models"])
    for key, data in new["datasets"].items():
        target = out["datasets"][key]
        if (target["frames"], list(target["size"])) != (data["frames"], list(data["size"])):
            raise ValueError(
                f"{key}: cannot merge {target['frames']} frame(s) of {target['size']} with "
                f"{data['frames']} frame(s) of {data['size']}"
            )
        entries = {e["name"]: e for e in target["summary"]["methods"]}
        entries.update({e["name"]: e for e in data["summary"]["methods"]})
        target["summary"]["methods"] = list(entries.values())
        target["convergence"].update(data["convergence"])
        target["seconds"] = float(target["seconds"]) + float(data["seconds"])
    if all(name in out["models"] for name, _ in MODELS):
        out["goals"] = goals(out)
    return out


def plot_results(results: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> None:
    """Write ``convergence_<dataset>.png`` (EPE against iterations, every model) into ``out_dir``."""
    from benchmark.convergence import plot_convergence

    labels = LABELS
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    for key, data in results["datasets"].items():
        named = {labels.get(n, n): c for n, c in data["convergence"].items()}
        plot_convergence(named, Path(out_dir) / f"convergence_{key}.png", title=f"{key}: EPE against iterations")


def _machine() -> dict[str, Any]:
    return {
        "cpu": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def _metrics(results: Mapping[str, Any], dataset: str, method: str) -> dict[str, dict[str, float]]:
    for entry in results["datasets"][dataset]["summary"]["methods"]:
        if entry["name"] == method:
            return entry["metrics"]["pooled"]
    raise KeyError(f"no method {method!r} on {dataset!r}")


def _curve(results: Mapping[str, Any], dataset: str, method: str, curve: str = "epe") -> list[float]:
    return list(results["datasets"][dataset]["convergence"][method]["pooled"][curve])


def iterations_to_reach(curve: Sequence[float], target: float) -> int | None:
    """The first iteration (1-based) whose value is at most ``target``; ``None`` if none is.

    Examples:
        >>> iterations_to_reach([3.0, 2.0, 1.5, 1.4], 1.5)
        3
        >>> iterations_to_reach([3.0, 2.0], 1.0) is None
        True
    """
    for i, value in enumerate(curve, start=1):
        if value <= target:
            return i
    return None


def goals(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The goals of the trained-models issue, each with its figures and whether it is reached."""
    raft, wave = (name for name, _ in MODELS)
    rows: list[dict[str, Any]] = []
    for dataset in results["datasets"]:
        r_high, w_high = _curve(results, dataset, raft, "epe_high"), _curve(results, dataset, wave, "epe_high")
        better = [w < r for w, r in zip(w_high, r_high, strict=True)]
        rows.append(
            {
                "dataset": dataset,
                "goal": "Wavelet-RAFT-small lower EPE-high than RAFT-Stereo-small at equal iterations",
                "figures": f"lower at {sum(better)} of {len(better)} iterations; at {len(better)}: "
                f"{w_high[-1]:.3f} vs {r_high[-1]:.3f}",
                "reached": all(better),
            }
        )
        r_epe, w_epe = _curve(results, dataset, raft), _curve(results, dataset, wave)
        at8 = w_epe[min(8, len(w_epe)) - 1]
        rows.append(
            {
                "dataset": dataset,
                "goal": "Wavelet-RAFT-small at 8 iterations no worse than RAFT-Stereo-small at 32 (EPE)",
                "figures": f"{at8:.3f} vs {r_epe[-1]:.3f}",
                "reached": at8 <= r_epe[-1],
            }
        )
    sgbm = _metrics(results, "motorcycle", "sgbm")["all"]
    for name, label in MODELS:
        m = _metrics(results, "motorcycle", name)["all"]
        rows.append(
            {
                "dataset": "motorcycle",
                "goal": f"{label} better than SGBM on Motorcycle (bad-2 and EPE)",
                "figures": f"bad-2 {m['bad2']:.2f} % vs {sgbm['bad2']:.2f} %, EPE {m['epe']:.3f} vs {sgbm['epe']:.3f}",
                "reached": m["bad2"] < sgbm["bad2"] and m["epe"] < sgbm["epe"],
            }
        )
    return rows


# ----------------------------------------------------------------------------------------------- package


def _git_commit() -> str:
    try:
        root = Path(__file__).resolve().parent.parent
        text = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True, timeout=30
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
        out: the file to write (default ``kstereo/models/weights/<model>.safetensors``).
        results: the ``measure`` results of that checkpoint; its figures for this model go into the header.
        commit: the commit the run trained with (default: this checkout's ``HEAD``).
        trained_on: where the steps ran, in words.
        overwrite: replace an existing file.

    Returns:
        The path written.

    Raises:
        ValueError: if the run has not finished (its newest checkpoint is before its last step).
        FileExistsError: if ``out`` exists and ``overwrite`` is false.
    """
    from kstereo.checkpoint import save_checkpoint
    from kstereo.cli.train_data import build_training_data
    from kstereo.models import load_model
    from kstereo.training.checkpointing import find_resumable_checkpoint
    from kstereo.training.config import TrainConfig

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
    target = (
        Path(out)
        if out is not None
        else Path(__file__).resolve().parent.parent / "kstereo/models/weights" / f"{name}.safetensors"
    )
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
    if results is not None:
        for dataset in results["datasets"]:
            evaluation[dataset] = {
                region: {k: v for k, v in metrics.items() if k in ("epe", "bad1", "bad2", "bad3")}
                for region, metrics in _metrics(results, dataset, name).items()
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
    target.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(model, target, extra=extra)
    return target


# -------------------------------------------------------------------------------------------------- page


def _fmt(value: float | None, digits: int = 3) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def render_page(results: Mapping[str, Any], image_dir: str = "img") -> str:
    """The Markdown of ``docs/reproduction.md`` for ``results`` (the ``measure`` output)."""
    labels = {**LABELS, "sgbm": "SGBM (OpenCV)"}
    iters = int(results["iters"])
    compared = [name for name in LABELS if name in results["models"]]
    ablations = [name for name, _ in ABLATIONS if name in results["models"]]
    lines = [
        "# Reproduction: the shipped small models",
        "",
        "<!-- Generated by `python -m benchmark.reproduction page`; edit benchmark/reproduction.py, not this file. -->",
        "",
        "kstereo ships two models trained here, on a 2-core CPU machine, with the project's own `kstereo train`:",
        "`raft_stereo_small` and `wavelet_raft_small` (`kstereo.create_model(name, pretrained=True)`). Both",
        "were trained identically (recipe `small`: same seeds, data order, steps and schedule) on the synthetic",
        "generator only, and differ only by the paper's components (E_l on LL, E_h, the HPU with IFA and",
        "HP-LSTM). This page measures them, and the paper's claim, at that scale.",
        *(
            [
                "The paper's `w/o HPU` ablation is measured beside them: "
                + "; ".join(f"`{n}` ({_weights_note(results['models'][n])})" for n in ablations)
                + ".",
            ]
            if ablations
            else []
        ),
        "",
        "## The models",
        "",
        "| model | parameters | weights |",
        "|---|---|---|",
    ]
    for name, info in results["models"].items():
        lines.append(f"| `{name}` | {info['parameters'] / 1e6:.2f} M | {info['weights']} |")
    for key, title in (
        ("synthetic", "Held-out synthetic test split"),
        ("motorcycle", "Middlebury 2014 Motorcycle (quarter size)"),
    ):
        data = results["datasets"][key]
        h, w = data["size"]
        lines += [
            "",
            f"## {title}",
            "",
            f"{data['frames']} frame(s) of {w}x{h}; models at {iters} iterations; SGBM "
            f"{_sgbm_note(data['summary'])}. Pixel-pooled over all frames; EPE-high / EPE-low are the EPE in the",
            "high- and low-frequency regions (Canny edges of the ground truth, the paper's masks).",
            "",
            "| method | EPE | bad-1 (%) | bad-2 (%) | bad-3 (%) | EPE-high | EPE-low |",
            "|---|---|---|---|---|---|---|",
        ]
        for entry in data["summary"]["methods"]:
            m = entry["metrics"]["pooled"]
            lines.append(
                f"| {labels.get(entry['name'], entry['name'])} | {_fmt(m['all']['epe'])} | {_fmt(m['all']['bad1'], 2)} "
                f"| {_fmt(m['all']['bad2'], 2)} | {_fmt(m['all']['bad3'], 2)} | {_fmt(m['high']['epe'])} "
                f"| {_fmt(m['low']['epe'])} |"
            )
        lines += ["", "EPE, EPE-high and EPE-low against iterations:", ""]
        lines += ["| iterations | " + " | ".join(f"{labels[n]} EPE / high / low" for n in compared) + " |"]
        lines += ["|---|" + "---|" * len(compared)]
        for k in sorted({1, 2, 4, 8, 12, 16, 24, iters}):
            if k > iters:
                continue
            cells = []
            for name in compared:
                c = [_curve(results, key, name, curve)[k - 1] for curve in ("epe", "epe_high", "epe_low")]
                cells.append(" / ".join(_fmt(v) for v in c))
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        (raft, _), (wave, _) = MODELS
        r_curve, w_curve = _curve(results, key, raft), _curve(results, key, wave)
        w_reach = iterations_to_reach(w_curve, r_curve[-1])
        r_reach = iterations_to_reach(r_curve, w_curve[-1])
        lines += [
            "",
            f"Iterations Wavelet-RAFT-small needs to reach RAFT-Stereo-small's {iters}-iteration EPE "
            f"({_fmt(r_curve[-1])}): **{w_reach if w_reach is not None else f'not within {iters}'}**; "
            f"iterations RAFT-Stereo-small needs to reach Wavelet-RAFT-small's ({_fmt(w_curve[-1])}): "
            f"**{r_reach if r_reach is not None else f'not within {iters}'}**.",
            "",
            "Lowest EPE of each curve: "
            + "; ".join(
                f"{labels[n]} {_fmt(min(c))} at iteration {c.index(min(c)) + 1}"
                for n, c in ((n, _curve(results, key, n)) for n in compared)
            )
            + f" (a curve that rises again before {iters} makes its {iters}-iteration EPE easy to reach).",
            "",
            f"![EPE against iterations, {key}]({image_dir}/reproduction_convergence_{key}.png)",
        ]
    lines += ["", "## Goals", "", "| data | goal | figures | reached |", "|---|---|---|---|"]
    for g in results["goals"]:
        lines.append(f"| {g['dataset']} | {g['goal']} | {g['figures']} | {'yes' if g['reached'] else '**no**'} |")
    lines += [
        "",
        "## Beside the paper",
        "",
        "The paper's figures are Scene Flow test EPEs of full-size models (RAFT-Stereo: 11 M parameters;",
        "Wavelet-RAFT larger still) trained for 200k steps at batch 8 on 35k Scene Flow pairs with two A6000",
        "GPUs. The models here have about 1.5-1.9 M parameters and saw a few thousand synthetic scenes for",
        "a thousand-odd steps at batch 4 on a CPU: absolute errors are not comparable, only the direction of",
        "the differences is.",
        "",
        "| | paper RAFT-Stereo | paper Wavelet-RAFT | here RAFT-Stereo-small | here Wavelet-RAFT-small |",
        "|---|---|---|---|---|",
    ]
    (raft, _), (wave, _) = MODELS
    here = {n: _metrics(results, "synthetic", n) for n in (raft, wave)}
    curves = {n: _curve(results, "synthetic", n) for n in (raft, wave)}
    p_r, p_w = PAPER_SCENEFLOW["RAFT-Stereo"], PAPER_SCENEFLOW["Wavelet-RAFT"]
    lines += [
        f"| EPE, {iters} iterations | {p_r['epe_at_32']} | {p_w['epe_at_32']} | {_fmt(here[raft]['all']['epe'])} "
        f"| {_fmt(here[wave]['all']['epe'])} |",
        f"| EPE, 8 iterations | – | {p_w['epe_at_8']} | {_fmt(curves[raft][7])} | {_fmt(curves[wave][7])} |",
        f"| EPE-high | {p_r['epe_high']} | {p_w['epe_high']} | {_fmt(here[raft]['high']['epe'])} "
        f"| {_fmt(here[wave]['high']['epe'])} |",
        f"| EPE-low | {p_r['epe_low']} | {p_w['epe_low']} | {_fmt(here[raft]['low']['epe'])} "
        f"| {_fmt(here[wave]['low']['epe'])} |",
        "",
    ]
    if ablations:
        lines += _ablation_section(results, ablations[0], iters)
    else:
        lines += [
            "The `w/o HPU` ablation was not trained: a third run of the same budget did not fit the machine's",
            "time (each small run is about three CPU-hours).",
            "",
        ]
    lines += [
        "The choices made before these runs (the generator's settings, the LSA's form) and the training",
        "step's time are measured on [Training the small models](results/training.md).",
        "",
        "## Regenerate",
        "",
        "```bash",
        "python -m benchmark.reproduction measure --out runs/repro       # the shipped weights",
        "python -m benchmark.reproduction page runs/repro/results.json   # this page and its plots",
        "```",
        "",
        f"Measured with torch {results['machine']['torch']} on {results['machine']['threads']} CPU thread(s); "
        f"synthetic split {results['datasets']['synthetic']['seconds'] / 60:.0f} min, Motorcycle "
        f"{results['datasets']['motorcycle']['seconds']:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def ablation_rows(results: Mapping[str, Any], ablation: str, iters_at: Sequence[int]) -> list[dict[str, Any]]:
    """Per dataset, the paper's ablation order checked: full model < ``ablation`` < baseline, in EPE.

    For each dataset and each iteration count of ``iters_at``, the EPE and EPE-high of the baseline
    (RAFT-Stereo-small), the ablation and the full model (Wavelet-RAFT-small), whether the full model
    beats the ablation (the HPU's own effect) and whether the three are in the paper's order.

    Examples:
        >>> def curves(*epe):
        ...     return {"pooled": {"epe": list(epe), "epe_high": [e * 2 for e in epe]}}
        >>> conv = {"raft_stereo_small": curves(3.0, 2.0), "gru": curves(2.5, 1.9)}
        >>> conv["wavelet_raft_small"] = curves(2.6, 1.8)
        >>> rows = ablation_rows({"datasets": {"d": {"convergence": conv}}}, "gru", [1, 2])
        >>> [(r["iterations"], r["hpu_better"], r["paper_order"]) for r in rows]
        [(1, False, False), (2, True, True)]
    """
    (raft, _), (wave, _) = MODELS
    rows = []
    for dataset in results["datasets"]:
        for k in iters_at:
            row: dict[str, Any] = {"dataset": dataset, "iterations": k}
            for role, name in (("baseline", raft), ("ablation", ablation), ("full", wave)):
                row[role] = {c: _curve(results, dataset, name, c)[k - 1] for c in ("epe", "epe_high")}
            row["hpu_better"] = row["full"]["epe"] < row["ablation"]["epe"]
            row["paper_order"] = row["full"]["epe"] < row["ablation"]["epe"] < row["baseline"]["epe"]
            rows.append(row)
    return rows


def _weights_note(info: Mapping[str, Any]) -> str:
    """Where a measured model's weights came from, from its ``results["models"]`` entry."""
    weights = info.get("weights") or "no weights label"
    if info.get("checkpoint"):
        return f"weights {weights}, from the checkpoint `{Path(str(info['checkpoint'])).name}`"
    return f"shipped weights: {weights}"


def _ablation_section(results: Mapping[str, Any], ablation: str, iters: int) -> list[str]:
    """The page's section on the ``w/o HPU`` ablation: its figures beside the paper's ablation table."""
    (_, raft_label), (wave, wave_label) = MODELS
    label = LABELS[ablation]
    paper = PAPER_ABLATION
    lines = [
        "## The `w/o HPU` ablation",
        "",
        f"`{ablation}` is `{wave}` with RAFT-Stereo's ConvGRU, fed with $F_h$ concatenated, in place of the HPU",
        "(no IFA, no HP-LSTM; the encoders and every other field equal); "
        f"{_weights_note(results['models'][ablation])}.",
        "The paper's ablation table (Scene Flow test set; its runs shorter than its main tables': batch 6,",
        "100k steps) replaces the HPU the same way:",
        f"EPE {paper['Baseline (RAFT-Stereo)'][0]} (RAFT-Stereo) → {paper['w/o HPU'][0]} (w/o HPU) → "
        f"{paper['Full model (Wavelet-RAFT)'][0]} px (Wavelet-RAFT), D1 {paper['Baseline (RAFT-Stereo)'][1]} → "
        f"{paper['w/o HPU'][1]} → {paper['Full model (Wavelet-RAFT)'][1]} %.",
        "",
        f"| data | iterations | {raft_label} EPE / high | {label} EPE / high | {wave_label} EPE / high "
        "| HPU lower EPE than w/o HPU | the paper's order |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ablation_rows(results, ablation, sorted({min(8, iters), iters})):
        cells = [f"{_fmt(r[role]['epe'])} / {_fmt(r[role]['epe_high'])}" for role in ("baseline", "ablation", "full")]
        lines.append(
            f"| {r['dataset']} | {r['iterations']} | "
            + " | ".join(cells)
            + f" | {'yes' if r['hpu_better'] else '**no**'} | {'yes' if r['paper_order'] else '**no**'} |"
        )
    counts = []
    for dataset in results["datasets"]:
        full, abl = _curve(results, dataset, wave), _curve(results, dataset, ablation)
        full_h, abl_h = _curve(results, dataset, wave, "epe_high"), _curve(results, dataset, ablation, "epe_high")
        lower = sum(f < a for f, a in zip(full, abl, strict=True))
        lower_h = sum(f < a for f, a in zip(full_h, abl_h, strict=True))
        counts.append(f"{dataset}: lower EPE at {lower} and lower EPE-high at {lower_h} of {len(full)} iterations")
    lines += [
        "",
        f"{wave_label} against {label}, iteration by iteration: " + "; ".join(counts) + ".",
        "",
    ]
    return lines


def _sgbm_note(summary: Mapping[str, Any]) -> str:
    for entry in summary["methods"]:
        if entry["name"] == "sgbm":
            return f"searching {entry['params']['num_disparities']} disparities ({entry.get('search_range', '')})"
    return "not run"


# --------------------------------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.reproduction", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("measure", help="evaluate SGBM and the small models; write results.json and plots")
    m.add_argument("--out", required=True, help="output folder (results.json, convergence_*.png)")
    m.add_argument("--raft", default=None, help="raft_stereo_small checkpoint (default: the shipped weights)")
    m.add_argument("--wavelet", default=None, help="wavelet_raft_small checkpoint (default: the shipped weights)")
    m.add_argument(
        "--gru",
        default=None,
        help="wavelet_raft_small_gru (w/o HPU) checkpoint (default: its shipped weights, where they ship)",
    )
    m.add_argument("--scenes", type=int, default=TEST_SCENES, help="synthetic test scenes (default %(default)s)")
    m.add_argument("--iters", type=int, default=ITERS, help="evaluation iterations (default %(default)s)")
    m.add_argument(
        "--models",
        nargs="+",
        choices=list(LABELS),
        default=None,
        help="measure only these (default: both models, and the ablation where its weights ship or --gru is given)",
    )
    m.add_argument("--overwrite", action="store_true", help="replace an existing results.json")
    m.add_argument(
        "--add",
        action="store_true",
        help="merge into an existing results.json (its other models kept; these replaced)",
    )
    p = sub.add_parser("package", help="write a finished run's weights into kstereo/models/weights")
    p.add_argument("run", help="the training run folder")
    p.add_argument("--results", default=None, help="the measure results.json of the run's final checkpoint")
    p.add_argument("--out", default=None, help="the weights file (default kstereo/models/weights/<model>.safetensors)")
    p.add_argument("--commit", default=None, help="the commit the run trained with (default HEAD)")
    p.add_argument("--trained-on", default="", help="where the steps ran, in words")
    p.add_argument("--overwrite", action="store_true", help="replace an existing weights file")
    g = sub.add_parser("page", help="write docs/reproduction.md from results.json")
    g.add_argument("results", help="a results.json written by measure")
    g.add_argument("--docs", default=str(Path(__file__).resolve().parent.parent / "docs"), help="the docs folder")
    args = parser.parse_args(argv)

    from kstereo.io import atomic_write

    if args.command == "measure":
        from benchmark.report import results_to_extend

        target = Path(args.out) / "results.json"
        try:
            base = results_to_extend(
                target, args.add, {"iters": args.iters, "scenes": args.scenes}, _settings, args.overwrite
            )
        except ValueError as error:
            print(error, file=sys.stderr)
            return 2
        given = {MODELS[0][0]: args.raft, MODELS[1][0]: args.wavelet, ABLATIONS[0][0]: args.gru}
        names = args.models or default_models() + ([ABLATIONS[0][0]] if args.gru else [])
        unused = [name for name, path in given.items() if path and name not in names]
        if unused:
            print(
                f"error: a checkpoint is given for {', '.join(unused)}, but --models {' '.join(names)} leaves it out: "
                "add it to --models or drop its checkpoint option",
                file=sys.stderr,
            )
            return 2
        ckpts = {name: given[name] for name in dict.fromkeys(names)}
        results = evaluate(ckpts, args.scenes, args.iters, None)
        if base is not None:
            try:
                results = merge_results(base, results)
            except ValueError as error:
                print(f"--add: {error}", file=sys.stderr)
                return 2
        plot_results(results, args.out)
        text = json.dumps(results, indent=1, default=str)
        atomic_write(target, lambda tmp: Path(tmp).write_text(text), make_parents=True)
        for row in results.get("goals", []):
            print(
                f"{'reached' if row['reached'] else 'NOT reached'}: {row['dataset']}: {row['goal']} ({row['figures']})"
            )
        print(f"wrote {target}")
        return 0
    if args.command == "package":
        results = json.loads(Path(args.results).read_text()) if args.results else None
        try:
            path = package_run(args.run, args.out, results, args.commit, args.trained_on, args.overwrite)
        except (ValueError, FileExistsError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)")
        return 0
    results = json.loads(Path(args.results).read_text())
    docs = Path(args.docs)
    (docs / "img").mkdir(exist_ok=True)
    for key in results["datasets"]:
        source = Path(args.results).parent / f"convergence_{key}.png"
        if source.is_file():
            shutil.copyfile(source, docs / "img" / f"reproduction_convergence_{key}.png")
    page = render_page(results)
    atomic_write(docs / "reproduction.md", lambda tmp: Path(tmp).write_text(page))
    print(f"wrote {docs / 'reproduction.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
