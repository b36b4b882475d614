"""Fast inference modes judged on trained weights: bf16 autocast and adaptive iterations.

For each small model (``raft_stereo_small``, ``wavelet_raft_small``: the shipped weights, or a
training run's checkpoint), every mode is run on the same frames by the benchmark harness
(`benchmark.runner.run_benchmark`, which times the methods frame by frame in turn, so that a load
change on the machine hits all of them alike):

- ``fp32``, 32 iterations (the reference);
- ``bf16`` autocast, 32 iterations (`kstereo.precision.inference_autocast`);
- ``fp32`` at 4, 8 and 16 iterations;
- adaptive: at most 32 iterations, stopped once an iteration's mean ``|Δd|`` (pixels of the update
  resolution) falls below each of `TOLERANCES`.

Data: the embedded Middlebury "Motorcycle" pair (repeated ``--repeats`` times, so that its time is a
median; the metrics of a repeated frame are its own) and the first ``--scenes`` scenes of the held-out
synthetic test split (`benchmark.reproduction.synthetic_test_set`). Metrics: EPE, bad-2 and the EPE
in the high- and low-frequency regions (the paper's Canny masks), pixel-pooled; time: the median
seconds per frame; for the adaptive modes the mean iterations that ran.

bf16 is judged against a stated bound (`BF16_BOUND`): it "moves the metrics less than the noise"
when ``|Δ bad-2|`` is at most 0.1 point and ``|Δ EPE|`` at most 0.01 px on every dataset.

Run::

    python -m benchmark.speed.trained_modes --out runs/modes                      # the shipped weights
    python -m benchmark.speed.trained_modes --out runs/modes --models raft_stereo_small --raft CKPT
    python -m benchmark.speed.trained_modes --out runs/modes --models wavelet_raft_small --add

Writes ``results.json``, ``trained_modes.md`` (the tables of the speed results page) and
``time_vs_epe_<dataset>.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from benchmark.reproduction import MODELS

__all__ = ["BF16_BOUND", "FIXED_ITERS", "TOLERANCES", "bf16_verdict", "measure_modes", "render_tables"]

#: Fixed iteration counts timed beside the reference 32.
FIXED_ITERS: tuple[int, ...] = (4, 8, 16)
#: Adaptive-mode tolerances (mean |Δd| in pixels of the update resolution).
TOLERANCES: tuple[float, ...] = (0.1, 0.03, 0.01)
#: What bf16 may move and still count as "within the noise": bad-2 in points, EPE in pixels.
BF16_BOUND: dict[str, float] = {"bad2": 0.1, "epe": 0.01}
#: The reference iterations.
REFERENCE_ITERS = 32


class _Repeat(torch.utils.data.Dataset):
    """``dataset`` with every frame ``times`` times in a row (frame ``i`` is ``dataset[i // times]``)."""

    def __init__(self, dataset: Any, times: int) -> None:
        self.dataset, self.times = dataset, times

    def __len__(self) -> int:
        return len(self.dataset) * self.times

    def __getitem__(self, index: int) -> Any:
        return self.dataset[index // self.times]


def _modes(model: torch.nn.Module, name: str) -> list[Any]:
    from benchmark.methods import ModelMethod

    weights = str(getattr(model, "weights_info", ""))
    modes = [
        ModelMethod(model, f"{name}@fp32/{REFERENCE_ITERS}", weights, REFERENCE_ITERS),
        ModelMethod(model, f"{name}@bf16/{REFERENCE_ITERS}", weights, REFERENCE_ITERS, precision="bf16"),
    ]
    modes += [ModelMethod(model, f"{name}@fp32/{k}", weights, k) for k in FIXED_ITERS]
    modes += [ModelMethod(model, f"{name}@fp32/tol{t:g}", weights, REFERENCE_ITERS, tolerance=t) for t in TOLERANCES]
    return modes


def measure_modes(
    checkpoints: Mapping[str, str | None], scenes: int = 50, repeats: int = 3, progress: bool = True
) -> dict[str, Any]:
    """Run every mode of every model on Motorcycle and the synthetic test split.

    Args:
        checkpoints: ``{registry name: checkpoint path or None}`` (``None``: the shipped weights).
        scenes: synthetic test scenes (the first ones of the split).
        repeats: how many times the Motorcycle frame is run (its time is the median of these).
        progress: show progress bars.

    Returns:
        ``{"datasets": {name: {model: {mode: figures}}}, "machine": ..., "models": ...}``, each mode's
        figures ``epe``, ``bad2``, ``epe_high``, ``epe_low``, ``time_s`` (median per frame),
        ``iterations`` (mean) and its ``precision``.
    """
    from benchmark.protocols import generic, get_protocol
    from benchmark.reproduction import _load, _machine, synthetic_test_set
    from benchmark.runner import run_benchmark
    from data_loaders import get_dataset

    models = {name: _load(name, path) for name, path in checkpoints.items()}
    sets = {
        "motorcycle": (_Repeat(get_dataset("motorcycle"), repeats), get_protocol("motorcycle")),
        "synthetic": (synthetic_test_set(scenes), generic("synthetic", "test").with_regions("high", "low")),
    }
    out: dict[str, Any] = {
        "machine": _machine(),
        "models": {
            n: {"checkpoint": checkpoints[n], "weights": str(getattr(m, "weights_info", ""))} for n, m in models.items()
        },
        "scenes": scenes,
        "repeats": repeats,
        "datasets": {},
    }
    for key, (dataset, protocol) in sets.items():
        out["datasets"][key] = {}
        for name, model in models.items():
            modes = _modes(model, name)
            result = run_benchmark(dataset, modes, protocol, progress=progress)
            table: dict[str, Any] = {}
            for method, entry in zip(modes, result.summary["methods"], strict=True):
                pooled = entry["metrics"]["pooled"]
                runs = method.iterations_run
                table[method.name.split("@", 1)[1]] = {
                    "epe": pooled["all"]["epe"],
                    "bad2": pooled["all"]["bad2"],
                    "epe_high": pooled["high"]["epe"],
                    "epe_low": pooled["low"]["epe"],
                    "time_s": entry["time_median_s"],
                    "iterations": sum(runs) / len(runs),
                    "precision": method.precision,
                }
            out["datasets"][key][name] = table
    return out


def merge(base: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the models of ``new`` added (or replaced); both of the same scenes and repeats.

    Raises:
        ValueError: if they were measured on different scenes or repeats.
    """
    if (base["scenes"], base["repeats"]) != (new["scenes"], new["repeats"]):
        raise ValueError(
            f"cannot merge {base['scenes']} scenes x {base['repeats']} repeats with "
            f"{new['scenes']} scenes x {new['repeats']} repeats"
        )
    out = json.loads(json.dumps(base))
    out["models"].update(new["models"])
    for key, tables in new["datasets"].items():
        out["datasets"].setdefault(key, {}).update(tables)
    return out


def bf16_verdict(table: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    """bf16 against fp32 (both at 32 iterations) for one model on one dataset.

    Returns:
        ``{"d_epe", "d_bad2", "d_epe_high", "d_epe_low", "speedup", "within"}``: the bf16 minus fp32
        differences, fp32 time over bf16 time, and whether both moves are inside `BF16_BOUND`.

    Examples:
        >>> fp32 = {"epe": 1.0, "bad2": 10.0, "epe_high": 3.0, "epe_low": 0.5, "time_s": 2.0}
        >>> bf16 = {"epe": 1.004, "bad2": 10.05, "epe_high": 3.1, "epe_low": 0.5, "time_s": 1.0}
        >>> v = bf16_verdict({"fp32/32": fp32, "bf16/32": bf16})
        >>> v["within"], v["speedup"], round(v["d_bad2"], 2)
        (True, 2.0, 0.05)
    """
    fp32, bf16 = table[f"fp32/{REFERENCE_ITERS}"], table[f"bf16/{REFERENCE_ITERS}"]
    d = {f"d_{k}": bf16[k] - fp32[k] for k in ("epe", "bad2", "epe_high", "epe_low")}
    within = abs(d["d_bad2"]) <= BF16_BOUND["bad2"] and abs(d["d_epe"]) <= BF16_BOUND["epe"]
    return {**d, "speedup": fp32["time_s"] / bf16["time_s"], "within": within}


LABELS = dict(MODELS)
TITLES = {"motorcycle": "Motorcycle (quarter size)", "synthetic": "synthetic test split"}


def render_tables(results: Mapping[str, Any]) -> str:
    """The Markdown tables: bf16 against fp32, and time against accuracy by iterations."""
    lines = [
        "### bf16 autocast against fp32 (32 iterations)",
        "",
        f'Bound for "within the noise": |Δ bad-2| ≤ {BF16_BOUND["bad2"]} point and |Δ EPE| ≤ {BF16_BOUND["epe"]} px.',
        "",
        "| data | model | EPE fp32 → bf16 | bad-2 (%) fp32 → bf16 | EPE-high Δ | EPE-low Δ | speed-up | within |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, tables in results["datasets"].items():
        for name, table in tables.items():
            v = bf16_verdict(table)
            f, b = table[f"fp32/{REFERENCE_ITERS}"], table[f"bf16/{REFERENCE_ITERS}"]
            lines.append(
                f"| {TITLES.get(key, key)} | {LABELS.get(name, name)} | {f['epe']:.3f} → {b['epe']:.3f} "
                f"| {f['bad2']:.2f} → {b['bad2']:.2f} | {v['d_epe_high']:+.3f} | {v['d_epe_low']:+.3f} "
                f"| {v['speedup']:.2f}x | {'yes' if v['within'] else '**no**'} |"
            )
    for key, tables in results["datasets"].items():
        lines += [
            "",
            f"### Time against accuracy, {TITLES.get(key, key)}",
            "",
            "| model | mode | iterations | s / frame | vs 32 | EPE | bad-2 (%) | EPE-high | EPE-low |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, table in tables.items():
            ref = table[f"fp32/{REFERENCE_ITERS}"]["time_s"]
            for mode, m in table.items():
                if mode.startswith("bf16"):
                    continue
                label = (
                    f"adaptive, tolerance {mode.split('tol')[1]} px" if "tol" in mode else f"fixed {mode.split('/')[1]}"
                )
                lines.append(
                    f"| {LABELS.get(name, name)} | {label} | {m['iterations']:.1f} | {m['time_s']:.2f} "
                    f"| {m['time_s'] / ref:.2f} | {m['epe']:.3f} | {m['bad2']:.2f} | {m['epe_high']:.3f} "
                    f"| {m['epe_low']:.3f} |"
                )
    machine = results["machine"]
    lines += [
        "",
        f"Measured with torch {machine['torch']} on {machine['threads']} CPU thread(s) ({machine['cpu']}); "
        f"Motorcycle run {results['repeats']} times (median time), the first {results['scenes']} synthetic "
        "test scenes.",
    ]
    return "\n".join(lines) + "\n"


def plot(results: Mapping[str, Any], out_dir: Path) -> None:
    """``time_vs_epe_<dataset>.png``: EPE against seconds per frame, one line per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for key, tables in results["datasets"].items():
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        for name, table in tables.items():
            fixed = [
                (m["time_s"], m["epe"], mode)
                for mode, m in table.items()
                if mode.startswith("fp32/") and "tol" not in mode
            ]
            fixed.sort()
            ax.plot([t for t, _, _ in fixed], [e for _, e, _ in fixed], "o-", label=f"{LABELS.get(name, name)}, fixed")
            for t, e, mode in fixed:
                ax.annotate(mode.split("/")[1], (t, e), textcoords="offset points", xytext=(3, 3), fontsize=7)
            adaptive = [(m["time_s"], m["epe"]) for mode, m in table.items() if "tol" in mode]
            ax.plot(*zip(*adaptive, strict=True), "x", markersize=8, label=f"{LABELS.get(name, name)}, adaptive")
        ax.set_xlabel("seconds per frame")
        ax.set_ylabel("EPE (px)")
        ax.set_title(f"{TITLES.get(key, key)}: time against accuracy")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / f"time_vs_epe_{key}.png", dpi=110)
        plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.speed.trained_modes", description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--raft", default=None, help="raft_stereo_small checkpoint (default: the shipped weights)")
    parser.add_argument("--wavelet", default=None, help="wavelet_raft_small checkpoint (default: the shipped weights)")
    parser.add_argument(
        "--models",
        nargs="+",
        choices=list(LABELS),
        default=list(LABELS),
        help="measure only these (default: both)",
    )
    parser.add_argument("--scenes", type=int, default=50, help="synthetic test scenes (default %(default)s)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of the Motorcycle frame (default %(default)s)")
    parser.add_argument("--add", action="store_true", help="merge into an existing results.json")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.scenes < 1 or args.repeats < 1:
        print(f"--scenes and --repeats must be at least 1, got {args.scenes} and {args.repeats}", file=sys.stderr)
        return 2
    from benchmark.report import results_to_extend

    out_dir = Path(args.out)
    target = out_dir / "results.json"
    try:
        base = results_to_extend(
            target,
            args.add,
            {"scenes": args.scenes, "repeats": args.repeats},
            lambda r: {"scenes": r.get("scenes"), "repeats": r.get("repeats")},
        )
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    given = {"raft_stereo_small": args.raft, "wavelet_raft_small": args.wavelet}
    results = measure_modes({n: given[n] for n in args.models}, args.scenes, args.repeats, not args.no_progress)
    if base is not None:
        try:
            results = merge(base, results)
        except ValueError as error:
            print(f"--add: {error}", file=sys.stderr)
            return 2
    from kstereo.io import atomic_write

    out_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(results, indent=1)
    atomic_write(target, lambda tmp: Path(tmp).write_text(text))
    tables = render_tables(results)
    atomic_write(out_dir / "trained_modes.md", lambda tmp: Path(tmp).write_text(tables))
    plot(results, out_dir)
    print(tables)
    print(f"wrote {target}, {out_dir / 'trained_modes.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
