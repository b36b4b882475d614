"""The shipped small models measured against SGBM and against each other: ``python -m benchmark.reproduction``.

``measure`` evaluates SGBM and the small models (``raft_stereo_small``, ``wavelet_raft_small``, and the
``w/o HPU`` ablation ``wavelet_raft_small_gru`` where its weights ship or ``--gru`` names a checkpoint) on
three data sets (`DATASETS`, ``--datasets`` picks among them): a held-out synthetic test split
(`SyntheticStereoDataset` with ``split="test"``: a seed stream no training set reaches), the embedded
Middlebury 2014 "Motorcycle" pair (quarter size: the *evaluation* pair, on which no setting is chosen)
and the embedded Middlebury 2006 "Aloe" pair at a third of its size (427x370, disparities up to about
71 px: the *validation* pair, on which settings such as the training world and the adaptation recipe
may be chosen). It uses the benchmark harness (`benchmark.runner.run_benchmark`): EPE, bad-1/2/3, EPE in
the high- and low-frequency regions (`kstereo.metrics.frequency_masks`: the paper's Canny masks), and
the per-iteration curves 1..32 (`benchmark.convergence`).

Each model's figures are those of its default iterations (``model.config.iters``: the 8 it was trained
with), recorded per model in ``results.json``; the curves run on to ``--iters`` (32). Both come from one
forward of ``--iters`` iterations: the prediction after iteration ``k`` of a longer run is the
``k``-iteration prediction, exactly, so the tables' figures are read off the sequence at the model's
default iterations (`AtIterationsMethod`).

``--adapt [STEPS]`` adds, on each real pair, each learned model adapted on that pair itself
(`adapt_on_pairs`: test-time adaptation as ``kstereo bench --adapt`` does it, self-supervised with the
SGBM proxy, no ground truth; ``STEPS`` defaults to `benchmark.baselines.DEFAULT_TTA_STEPS`) as a method
of its own, with the adaptation's wall time. Not on the synthetic split: one adaptation per scene would
take hours. It writes ``results.json`` and the convergence plots into ``--out``. The models are the
shipped weights (``create_model(name, pretrained=True)``) unless ``--raft`` / ``--wavelet`` / ``--gru``
name checkpoints (a training run's ``model.safetensors``).

Run::

    python -m benchmark.reproduction measure --adapt --out runs/repro

The models can be measured apart (for instance each as soon as its training run ends):
``measure --models raft_stereo_small --out runs/repro`` and then
``measure --models wavelet_raft_small --out runs/repro --add`` (`merge_results`).

What the repository makes of the results lives outside the package, in ``tools/``: the Reproduction
page with the paper's figures beside these and the goals it checks (``tools/make_reproduction_page.py``),
and the packaging of a finished training run as shipped weights (``tools/package_weights.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from benchmark.methods import ModelMethod, Prediction
from kstereo.types import StereoSample

__all__ = [
    "ABLATIONS",
    "ALOE_SCALE",
    "DATASETS",
    "ITERS",
    "LABELS",
    "MODELS",
    "REAL_PAIRS",
    "TEST_SCENES",
    "AtIterationsMethod",
    "adapt_on_pairs",
    "adaptation_pairs",
    "adapted_name",
    "convergence_curve",
    "default_iters",
    "default_models",
    "evaluate",
    "load_data_set",
    "merge_results",
    "plot_results",
    "pooled_metrics",
    "synthetic_test_set",
]

#: The compared models: (registry name, label).
MODELS: tuple[tuple[str, str], ...] = (
    ("raft_stereo_small", "RAFT-Stereo-small"),
    ("wavelet_raft_small", "Wavelet-RAFT-small"),
)
#: The paper's ablations trained at the same scale: (registry name, label); measured where they ship weights.
ABLATIONS: tuple[tuple[str, str], ...] = (("wavelet_raft_small_gru", "Wavelet-RAFT-small w/o HPU"),)
#: Labels of every model measured here.
LABELS: dict[str, str] = dict(MODELS + ABLATIONS)
#: Scenes of the held-out synthetic test split.
TEST_SCENES = 200
#: Iterations of the curves (1..ITERS); the tables are at each model's default iterations.
ITERS = 32
#: The data sets ``measure`` evaluates, in the page's order.
DATASETS: tuple[str, ...] = ("synthetic", "motorcycle", "aloe")
#: The real pairs, with their role: settings may be chosen on the validation pair, never on the evaluation pair.
REAL_PAIRS: dict[str, str] = {"motorcycle": "evaluation", "aloe": "validation"}
#: The size Aloe is measured at: a third (427x370, disparities up to about 71 px).
ALOE_SCALE = 1 / 3


def synthetic_test_set(num_scenes: int = TEST_SCENES, recipe: str = "small") -> Any:
    """The held-out synthetic test split, drawn like the recipe's training scenes.

    Same size (the recipe's crop plus 16 pixels), disparity range and generator options as the
    training scenes of ``kstereo train --recipe <recipe>``, from the ``split="test"`` seed stream, which
    no training set reaches.
    """
    from benchmark.training_data import build_training_data
    from data_loaders.synthetic import SyntheticStereoDataset
    from kstereo.training.recipes import get_recipe

    train = build_training_data(get_recipe(recipe).config())[0][0]
    return SyntheticStereoDataset(
        num_scenes, train.height, train.width, seed=train.seed, split="test", **train.scene_kwargs
    )


def load_data_set(key: str, num_scenes: int = TEST_SCENES) -> tuple[Any, Any]:
    """One of `DATASETS` and the protocol it is scored with: ``(dataset, protocol)``.

    ``synthetic``: `synthetic_test_set` of ``num_scenes`` scenes, the generic protocol with the
    high/low-frequency regions. ``motorcycle``: the embedded pair and its protocol (SGBM keeps its 64
    disparities there: the reference figures). ``aloe``: the embedded pair at `ALOE_SCALE` and its
    protocol, SGBM searching the pair's ``ndisp`` (71 px at a third) rounded up to a multiple of 16.

    Raises:
        ValueError: for a name not in `DATASETS`.

    Examples:
        >>> dataset, protocol = load_data_set("aloe")
        >>> tuple(dataset[0].left.shape), protocol.name, protocol.search_max
        ((3, 370, 427), 'aloe', 80)
    """
    from benchmark.baselines import frame_ndisp, round_up_disparities
    from benchmark.protocols import generic, get_protocol
    from data_loaders import get_dataset

    if key == "synthetic":
        return synthetic_test_set(num_scenes), generic("synthetic", "test").with_regions("high", "low")
    if key == "motorcycle":
        return get_dataset("motorcycle"), get_protocol("motorcycle")
    if key == "aloe":
        dataset = get_dataset("aloe", scale=ALOE_SCALE)
        ndisp = frame_ndisp(dataset[0].meta)
        protocol = get_protocol("aloe")
        if ndisp is not None:
            protocol = dataclasses.replace(protocol, search_max=round_up_disparities(ndisp))
        return dataset, protocol
    raise ValueError(f"unknown data set {key!r}: expected one of {', '.join(DATASETS)}")


def default_models() -> list[str]:
    """The models ``measure`` evaluates by default: both `MODELS` and the `ABLATIONS` that ship weights."""
    from kstereo.models import list_pretrained

    shipped = set(list_pretrained())
    return [name for name, _ in MODELS] + [name for name, _ in ABLATIONS if name in shipped]


def default_iters(model: torch.nn.Module) -> int:
    """A model's default update iterations, ``model.config.iters`` (for shipped weights: those trained with).

    Raises:
        ValueError: if the model has no positive ``config.iters``.

    Examples:
        >>> import kstereo
        >>> default_iters(kstereo.create_model("raft_stereo", iters=6))
        6
    """
    value = getattr(getattr(model, "config", None), "iters", None)
    if not isinstance(value, int) or value < 1:
        raise ValueError(f"{type(model).__name__}: expected a config with positive iters (the default), got {value!r}")
    return value


def adapted_name(name: str) -> str:
    """The method name of ``name`` adapted on the test pair (`adapt_on_pairs`) in ``results.json``.

    Examples:
        >>> adapted_name("wavelet_raft_small")
        'wavelet_raft_small+adapted'
    """
    return f"{name}+adapted"


class AtIterationsMethod(ModelMethod):
    """A model run to ``curve_iters`` iterations whose scored disparity is that of iteration ``iters``.

    The per-iteration sequence (the convergence curves) runs to ``curve_iters``; the disparity the
    harness scores is the one after iteration ``iters``, which is exactly what a run of ``iters``
    iterations returns (the update of an iteration does not depend on how many follow). One forward
    gives both, at the cost of ``curve_iters`` iterations.

    Args:
        model: the model.
        name: report name.
        weights: provenance of the weights.
        iters: the iteration whose disparity is scored (the model's default).
        curve_iters: iterations of the forward and the curves (at least ``iters``).

    Raises:
        ValueError: if ``iters`` is not in ``1..curve_iters``.

    Examples:
        >>> import kstereo
        >>> model = kstereo.create_model("raft_stereo", hidden_dims=(16,) * 3, context_dims=(16,) * 3)
        >>> s = StereoSample.create(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64))
        >>> pred = AtIterationsMethod(model, "m", "random", iters=2, curve_iters=4).predict(s, 0, return_sequence=True)
        >>> two = ModelMethod(model, "m", "random", iters=2).predict(s, 0).disparity
        >>> len(pred.sequence), torch.equal(pred.disparity, two)
        (4, True)
    """

    def __init__(self, model: torch.nn.Module, name: str, weights: str, iters: int, curve_iters: int) -> None:
        if not 1 <= iters <= curve_iters:
            raise ValueError(
                f"{name}: its tables' iterations ({iters}) must lie within the curves' 1..{curve_iters}; "
                f"pass --iters {iters} or more"
            )
        super().__init__(model, name, weights, curve_iters)
        #: the iteration whose disparity is scored
        self.scored_iters = iters

    def predict(
        self, sample: StereoSample, index: int, pad_multiple: int = 32, return_sequence: bool = False
    ) -> Prediction:
        """Run ``curve_iters`` iterations; the disparity is iteration ``iters``'s, the sequence all of them."""
        pred = super().predict(sample, index, pad_multiple, return_sequence=True)
        curve_iters = int(self.iters or 0)
        sequence = pred.sequence  # initial predictions (IGEV-Stereo's), then one per iteration
        scored = sequence[len(sequence) - curve_iters + self.scored_iters - 1]
        return Prediction(scored, pred.unfilled, sequence if return_sequence else [])

    def describe(self) -> dict[str, Any]:
        """`ModelMethod.describe` with ``iters`` the scored iteration and ``curve_iters`` those of the forward."""
        info = super().describe()
        info["curve_iters"] = info["iters"]
        info["iters"] = self.scored_iters
        return info


def adapt_on_pairs(
    model: torch.nn.Module,
    dataset: Any,
    steps: int,
    *,
    iters: int | None = None,
    progress: bool = False,
    **overrides: Any,
) -> torch.nn.Module:
    """A copy of ``model`` adapted on every pair of ``dataset``, as ``kstereo bench --adapt`` does.

    `kstereo.training.adapt.UnlabeledPairs` of the pairs with `benchmark.baselines.sgbm_proxy` as the
    proxy matcher (ground truth is dropped there, before the adaptation sees a pair), then
    `kstereo.training.adapt.adapt_model` for ``steps`` steps at ``iters`` iterations,
    ``on="the test pairs"``. ``model`` is left as it was.

    Args:
        model: the model (not modified).
        dataset: a map-style dataset (or list) of `StereoSample`; or an `UnlabeledPairs` made once for
            several models (its cached proxy labels are then reused).
        steps: adaptation steps (`benchmark.baselines.DEFAULT_TTA_STEPS` is the default of ``--adapt``).
        iters: update iterations during adaptation (default: the model's ``config.iters``).
        progress: show the engine's progress bar.
        **overrides: recipe values that differ from `kstereo.training.adapt.ADAPT_DEFAULTS` (``lr``, ...).

    Returns:
        The adapted copy in eval mode (``weights_info``: ``"<weights>; adapted <steps> self-supervised on
        the test pairs"``; ``adaptation``: the recipe's values).
    """
    from kstereo.training.adapt import UnlabeledPairs, adapt_model

    pairs = dataset if isinstance(dataset, UnlabeledPairs) else adaptation_pairs(dataset)
    return adapt_model(model, pairs, steps, iters=iters, on="the test pairs", progress=progress, **overrides)


def adaptation_pairs(dataset: Any, frames: int | None = None, proxy: bool = True) -> Any:
    """The pairs of ``dataset`` to adapt on: their views only, with SGBM's proxy labels (cached per pair).

    Args:
        dataset: a map-style dataset (or list) of `StereoSample`.
        frames: only the first ``frames`` pairs (default: all).
        proxy: label the confident pixels with `benchmark.baselines.sgbm_proxy` (``False``: photometric only).

    Returns:
        A `kstereo.training.adapt.UnlabeledPairs` (ground truth is dropped there).

    Examples:
        >>> from data_loaders.synthetic import make_scene
        >>> scenes = [make_scene(32, 48, max_disparity=8, seed=s) for s in range(3)]
        >>> len(adaptation_pairs(scenes, frames=2, proxy=False))
        2
    """
    from benchmark.baselines import sgbm_proxy
    from kstereo.training.adapt import UnlabeledPairs

    count = len(dataset) if frames is None else min(len(dataset), frames)
    return UnlabeledPairs([dataset[i] for i in range(count)], sgbm_proxy() if proxy else None)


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
    datasets: Sequence[str] = DATASETS,
    adapt_steps: int | None = None,
) -> dict[str, Any]:
    """Run SGBM and the small models on ``datasets`` (of `DATASETS`), adapted on the real pairs with ``adapt_steps``.

    Each model is scored at its default iterations (`default_iters`; `AtIterationsMethod`), its curves
    run 1..``iters``. With ``adapt_steps``, on each of `REAL_PAIRS` measured, each model is also
    adapted on that pair (`adapt_on_pairs`, at its default iterations) and the copy scored as the
    method `adapted_name` the same way.

    Args:
        checkpoints: ``{registry name: checkpoint path or None}`` (``None``: the shipped weights);
            default: the shipped weights of `default_models` (both `MODELS`, the shipped `ABLATIONS`).
        num_scenes: scenes of the synthetic test split.
        iters: iterations of the curves (at least every model's default).
        out_dir: where the convergence plots go (none when ``None``).
        progress: show progress bars.
        datasets: the data sets, names of `DATASETS`.
        adapt_steps: test-time adaptation steps on the real pairs (``None``: no adapted methods).

    Returns:
        ``{"datasets": {name: {"frames", "size", "seconds", "role", "summary", "convergence",
        "adapted": {method: {"model", "label", "steps", "seconds", "weights", "adaptation"}}}},
        "models": {name: {"label", "weights", "checkpoint", "parameters", "iters"}}, "iters": iters,
        "machine": ...}``.

    Raises:
        ValueError: for an unknown data set, ``adapt_steps < 1``, or a model whose default iterations
            exceed ``iters``.
    """
    from benchmark.methods import make_method
    from benchmark.runner import run_benchmark

    unknown = [d for d in datasets if d not in DATASETS]
    if unknown:
        raise ValueError(f"unknown data set(s) {', '.join(unknown)}: expected some of {', '.join(DATASETS)}")
    if adapt_steps is not None and adapt_steps < 1:
        raise ValueError(f"adapt_steps: expected at least 1 step, got {adapt_steps}")
    checkpoints = dict(checkpoints or dict.fromkeys(default_models()))
    models = {name: _load(name, path) for name, path in checkpoints.items()}
    defaults = {name: default_iters(model) for name, model in models.items()}
    for name, k in defaults.items():
        if k > iters:
            raise ValueError(
                f"{name} runs {k} iterations by default: the curves must reach them, pass --iters {k} or more "
                f"(got {iters})"
            )
    out: dict[str, Any] = {"datasets": {}, "models": {}, "iters": iters, "machine": _machine()}
    for name, model in models.items():
        out["models"][name] = {
            "label": LABELS.get(name, name),
            "weights": str(getattr(model, "weights_info", "")),
            "checkpoint": checkpoints[name],
            "parameters": sum(p.numel() for p in model.parameters()),
            "iters": defaults[name],
        }
    for key in (d for d in DATASETS if d in datasets):
        dataset, protocol = load_data_set(key, num_scenes)
        methods = [make_method("sgbm", protocol=protocol)]
        methods += [
            AtIterationsMethod(m, n, str(getattr(m, "weights_info", "")), defaults[n], iters) for n, m in models.items()
        ]
        adapted: dict[str, Any] = {}
        if adapt_steps is not None and key in REAL_PAIRS:
            pairs = adaptation_pairs(dataset)  # one set for every model: the SGBM proxy is computed once per pair
            for n, m in models.items():
                print(f"measure: adapting {n} on {key}, {adapt_steps} steps", file=sys.stderr)
                start = time.perf_counter()
                tuned = adapt_on_pairs(m, pairs, adapt_steps, iters=defaults[n], progress=progress)
                seconds = time.perf_counter() - start
                weights = str(getattr(tuned, "weights_info", ""))
                methods.append(AtIterationsMethod(tuned, adapted_name(n), weights, defaults[n], iters))
                adapted[adapted_name(n)] = {
                    "model": n,
                    "label": f"{LABELS.get(n, n)}, adapted {adapt_steps} steps on the test pair",
                    "steps": adapt_steps,
                    "seconds": seconds,
                    "weights": weights,
                    "adaptation": dict(getattr(tuned, "adaptation", {})),
                }
        start = time.perf_counter()
        result = run_benchmark(dataset, methods, protocol, convergence=True, progress=progress)
        out["datasets"][key] = {
            "frames": len(dataset),
            "size": list(dataset[0].left.shape[-2:]),
            "seconds": time.perf_counter() - start,
            "role": REAL_PAIRS.get(key, "test split"),
            "summary": result.summary,
            "convergence": result.convergence,
            "adapted": adapted,
        }
    if out_dir is not None:
        plot_results(out, out_dir)
    return out


def _settings(results: Mapping[str, Any]) -> dict[str, Any]:
    """The measurement settings of a results file that ``measure --add`` must match."""
    return {
        "iters": results.get("iters"),
        "scenes": results.get("datasets", {}).get("synthetic", {}).get("frames"),
        "datasets": sorted(results.get("datasets", {})),
    }


def merge_results(base: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the models measured in ``new`` added, or replacing their earlier figures.

    Lets the two models be measured in separate processes (one as soon as its run ends, the other
    later). SGBM's figures are taken from ``new`` (it is deterministic: both runs compute the same);
    a model of ``new`` replaces every figure of that model in ``base``, its adapted copies' included
    (an adapted row of older weights is dropped, not kept beside the new ones); a goal verdict of an
    older results file is dropped (the page computes them). Both must be of the same data sets and
    iterations.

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
        adapted = dict(target.get("adapted", {}))
        stale = {name for name, info in adapted.items() if info.get("model") in new["models"]}
        stale |= set(new["models"])
        entries = {e["name"]: e for e in target["summary"]["methods"] if e["name"] not in stale}
        entries.update({e["name"]: e for e in data["summary"]["methods"]})
        target["summary"]["methods"] = list(entries.values())
        target["convergence"] = {n: c for n, c in target["convergence"].items() if n not in stale}
        target["convergence"].update(data["convergence"])
        target["adapted"] = {n: a for n, a in adapted.items() if n not in stale}
        target["adapted"].update(data.get("adapted", {}))
        target["seconds"] = float(target["seconds"]) + float(data["seconds"])
    out.pop("goals", None)
    return out


def plot_results(results: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> None:
    """Write ``convergence_<dataset>.png`` (EPE against iterations of every plain model) into ``out_dir``.

    The adapted copies' curves stay in ``results`` only: the plots compare the models as shipped.
    """
    from benchmark.convergence import plot_convergence

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    for key, data in results["datasets"].items():
        named = {LABELS.get(n, n): c for n, c in data["convergence"].items() if n in results["models"]}
        plot_convergence(named, Path(out_dir) / f"convergence_{key}.png", title=f"{key}: EPE against iterations")


def _machine() -> dict[str, Any]:
    return {
        "cpu": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def pooled_metrics(results: Mapping[str, Any], dataset: str, method: str) -> dict[str, dict[str, float]]:
    """The pixel-pooled figures ``{region: {metric: value}}`` of one method on one dataset of ``results``.

    Raises:
        KeyError: if ``results`` holds no such method on that dataset.

    Examples:
        >>> entry = {"name": "sgbm", "metrics": {"pooled": {"all": {"epe": 1.5}}}}
        >>> pooled_metrics({"datasets": {"d": {"summary": {"methods": [entry]}}}}, "d", "sgbm")
        {'all': {'epe': 1.5}}
    """
    for entry in results["datasets"][dataset]["summary"]["methods"]:
        if entry["name"] == method:
            return entry["metrics"]["pooled"]
    raise KeyError(f"no method {method!r} on {dataset!r}")


def convergence_curve(results: Mapping[str, Any], dataset: str, method: str, curve: str = "epe") -> list[float]:
    """One method's pixel-pooled ``curve`` (``"epe"``, ``"epe_high"``, ...) against iterations 1..n.

    Examples:
        >>> conv = {"m": {"pooled": {"epe": [3.0, 2.0]}}}
        >>> convergence_curve({"datasets": {"d": {"convergence": conv}}}, "d", "m")
        [3.0, 2.0]
    """
    return list(results["datasets"][dataset]["convergence"][method]["pooled"][curve])


# --------------------------------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> int:
    from benchmark.baselines import DEFAULT_TTA_STEPS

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
    m.add_argument(
        "--iters",
        type=int,
        default=ITERS,
        help="iterations of the curves (default %(default)s); the tables are at each model's default iterations",
    )
    m.add_argument(
        "--datasets",
        nargs="+",
        choices=DATASETS,
        default=list(DATASETS),
        help="the data sets (default: all three; aloe is the validation pair, motorcycle the evaluation pair)",
    )
    m.add_argument(
        "--adapt",
        nargs="?",
        type=int,
        const=DEFAULT_TTA_STEPS,
        default=None,
        metavar="STEPS",
        help="also adapt a copy of each model on each real pair itself (self-supervised, no ground truth) for "
        f"STEPS steps and measure it (default {DEFAULT_TTA_STEPS}: about 5 minutes a model on Motorcycle on a "
        "2-core CPU); not on the synthetic split",
    )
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
    args = parser.parse_args(argv)

    from benchmark.report import results_to_extend
    from kstereo.io import atomic_write_text

    datasets = [d for d in DATASETS if d in args.datasets]
    if args.adapt is not None and args.adapt < 1:
        print(f"error: --adapt: expected at least 1 step, got {args.adapt}", file=sys.stderr)
        return 2
    if args.adapt is not None and not any(d in REAL_PAIRS for d in datasets):
        print(
            f"error: --adapt adapts on the real pairs ({', '.join(REAL_PAIRS)}); --datasets {' '.join(datasets)} "
            "has none",
            file=sys.stderr,
        )
        return 2
    target = Path(args.out) / "results.json"
    settings = {
        "iters": args.iters,
        "scenes": args.scenes if "synthetic" in datasets else None,
        "datasets": sorted(datasets),
    }
    try:
        base = results_to_extend(target, args.add, settings, _settings, args.overwrite)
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
    try:
        results = evaluate(ckpts, args.scenes, args.iters, None, datasets=datasets, adapt_steps=args.adapt)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if base is not None:
        try:
            results = merge_results(base, results)
        except ValueError as error:
            print(f"--add: {error}", file=sys.stderr)
            return 2
    plot_results(results, args.out)
    text = json.dumps(results, indent=1, default=str)
    atomic_write_text(target, text, make_parents=True)
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
