"""Choose the test-time adaptation recipe on the validation pair, never on the evaluation pair.

Each *setting* adapts a copy of a shipped model on the Aloe pair (`data_loaders.aloe`, third size:
the project's real validation pair) with `benchmark.reproduction.adapt_on_pairs`, exactly as
``kstereo bench --adapt`` does (the SGBM proxy of `benchmark.baselines.sgbm_proxy`, the model's default
iterations, the default steps), changing one value of the recipe (`kstereo.training.adapt.ADAPT_DEFAULTS`),
and evaluates the adapted copy on the same pair with the ``aloe`` protocol. Motorcycle is not used.

Run from the repository root (a finished setting is skipped)::

    python tools/adaptation_study.py run --out runs/adapt --settings default lr_1e-4 lr_2e-4
    python tools/adaptation_study.py table --out runs/adapt

``run`` writes ``<out>/<model>/<setting>.json``; ``table`` prints a Markdown table of what it finds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ALOE_SCALE", "SETTINGS", "render_table", "run_setting"]

#: The settings: name -> the recipe values that differ from the defaults (``{}``: the defaults).
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {},
    "lr_1e-4": {"lr": 1e-4},
    "lr_2e-4": {"lr": 2e-4},
    "proxy_0.3": {"proxy_weight": 0.3},
    "no_proxy": {"proxy_weight": 0.0},
    "lr_2e-4_proxy_3": {"lr": 2e-4, "proxy_weight": 3.0},
}
#: The pair's scale: Middlebury's third size (427x370), disparities up to 71 px like Motorcycle's quarter size.
ALOE_SCALE = 1 / 3


def run_setting(model_name: str, setting: str, steps: int | None = None) -> dict[str, Any]:
    """Adapt ``model_name``'s shipped weights on Aloe with ``setting`` and evaluate them there.

    Returns:
        ``{"model", "setting", "overrides", "steps", "seconds", "before", "after"}``, the last two the
        pooled ``all``-region metrics (EPE, bad-1/2/3) of the plain and the adapted model.

    Raises:
        ValueError: for an unknown setting (naming the known ones).
    """
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; expected one of {', '.join(SETTINGS)}")
    from benchmark.baselines import DEFAULT_TTA_STEPS
    from benchmark.methods import ModelMethod
    from benchmark.protocols import get_protocol
    from benchmark.reproduction import adapt_on_pairs
    from benchmark.runner import run_benchmark
    from data_loaders.aloe import AloeDataset
    from kstereo.models import create_model

    dataset, protocol = AloeDataset(scale=ALOE_SCALE), get_protocol("aloe")
    model = create_model(model_name, pretrained=True).eval()
    iters = int(model.config.iters)

    def metrics(m: Any) -> dict[str, float]:
        method = ModelMethod(m, model_name, str(getattr(m, "weights_info", "")), iters)
        summary = run_benchmark(dataset, [method], protocol, progress=False).summary
        pooled = summary["methods"][0]["metrics"]["pooled"]["all"]
        return {k: float(pooled[k]) for k in ("epe", "bad1", "bad2", "bad3")}

    before = metrics(model)
    steps = DEFAULT_TTA_STEPS if steps is None else steps
    overrides = dict(SETTINGS[setting])
    start = time.perf_counter()
    adapted = adapt_on_pairs(model, dataset, steps, iters=iters, **overrides)
    seconds = time.perf_counter() - start
    return {
        "model": model_name,
        "setting": setting,
        "overrides": overrides,
        "steps": steps,
        "seconds": seconds,
        "before": before,
        "after": metrics(adapted),
    }


def render_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table of `run_setting` results, one row each, in the order given.

    Examples:
        >>> r = {"model": "m", "setting": "default", "steps": 100, "seconds": 300.0,
        ...      "before": {"epe": 2.0, "bad2": 25.0}, "after": {"epe": 1.5, "bad2": 15.0}}
        >>> print(render_table([r]).splitlines()[-1])
        | m | default | 100 | 2.000 | 25.00 | 1.500 | 15.00 | 5.0 |
    """
    lines = [
        "| model | setting | steps | EPE before | bad-2 % before | EPE adapted | bad-2 % adapted | minutes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        b, a = r["before"], r["after"]
        cells = [r["model"], r["setting"], str(r["steps"]), f"{b['epe']:.3f}", f"{b['bad2']:.2f}"]
        cells += [f"{a['epe']:.3f}", f"{a['bad2']:.2f}", f"{r['seconds'] / 60:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools/adaptation_study.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="adapt and evaluate settings")
    run.add_argument("--out", required=True)
    run.add_argument("--models", nargs="+", default=["wavelet_raft_small"])
    run.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    run.add_argument("--steps", type=int, default=None, help="adaptation steps (default: the --adapt default)")
    table = sub.add_parser("table", help="print the table of the results under --out")
    table.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.command == "table":
        rows = [json.loads(p.read_text()) for p in sorted(out.glob("*/*.json"))]
        if not rows:
            print(f"no results under {out}", file=sys.stderr)
            return 2
        print(render_table(rows))
        return 0
    if args.steps is not None and args.steps < 1:
        print(f"--steps must be at least 1, got {args.steps}", file=sys.stderr)
        return 2
    from kstereo.io import atomic_write_text

    for model_name in args.models:
        for setting in args.settings:
            target = out / model_name / f"{setting}.json"
            if target.is_file():
                print(f"{model_name} {setting}: done ({target})")
                continue
            record = run_setting(model_name, setting, args.steps)
            atomic_write_text(target, json.dumps(record, indent=1), make_parents=True)
            a = record["after"]
            minutes = record["seconds"] / 60
            print(f"{model_name} {setting}: EPE {a['epe']:.3f}, bad-2 {a['bad2']:.2f} % ({minutes:.1f} min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
