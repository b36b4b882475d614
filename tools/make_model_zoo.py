"""Write ``docs/results/model_zoo.md``: a row per registered model with what it costs and where it comes from.

Run from the repository root:

    python tools/make_model_zoo.py --no-time            # FLOPs and memory of every model; timings kept
    python tools/make_model_zoo.py --time raft_stereo_small wavelet_raft_small --rounds 3
    python tools/make_model_zoo.py                      # time every model (slow on a small CPU), then write
    python tools/make_model_zoo.py --time raft_stereo --no-page   # record a timing run only

Per model (`kstereo.models.list_models`): parameters; GFLOPs of one evaluation-mode forward at 384x1248
(batch 1) with the model's default iterations, per stage (`kstereo.models.cost.count_forward_flops`);
the peak memory of that forward's tensors (`kstereo.training.memory.trace_peak_memory`, a meta-device
count: nothing is allocated); CPU seconds of one forward at two threads; where weights come from
(shipped in the package, the official checkpoints through an importer, or none); whether the model is
exact against the official code (which fixture of ``../shared/fixtures``, which test, what tolerance);
and its paper. Model cards follow for the models whose weights ship, from their safetensors header.

FLOPs and memory are deterministic and recomputed on every run. CPU times depend on the machine and
its load: ``--time`` measures the named models (all of them without names) side by side in one run,
interleaved (round 1 times every model once, then round 2, ...; the median is kept), prints the load
average and the machine, and records the run in ``docs/results/model_zoo_timings.json``; the page
shows the latest run of each model and says under which load it was measured. ``--no-time`` keeps the
recorded times.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import sys
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "results" / "model_zoo.md"
TIMINGS = REPO / "docs" / "results" / "model_zoo_timings.json"
FIXTURES = REPO.parent / "shared" / "fixtures"
SIZE = (384, 1248)
THREADS = 2

#: the official-code parity fixtures: file under ``../shared/fixtures``, the test that compares with it,
#: and what it compares (the tolerance is `TOLERANCE`, asserted in that test)
EXACTNESS = {
    "raft_stereo_official/raftstereo-default-random.pth": (
        "tests/kstereo/models/test_official.py",
        "every iteration of 6 and the 1/4-resolution disparity, 160x320 pair",
    ),
    "raft_stereo_official/raftstereo-realtime-random.pth": (
        "tests/kstereo/models/test_official.py",
        "every iteration of 4 and the 1/8-resolution disparity, 160x320 pair",
    ),
    "igev_stereo_official/igev-sceneflow-config-random.pth": (
        "tests/kstereo/models/test_igev_stereo.py",
        "the initial disparity and every iteration of 6, 160x320 pair",
    ),
    "selective_raft_official/selective-raft-random.pth": (
        "tests/kstereo/models/test_selective_raft.py",
        "every iteration and the 1/4-resolution disparity, 160x320 pair",
    ),
}
#: the tolerance of every parity test above, as its assertions read (one `assert` per bound)
TOLERANCE = "diff.max() < 1e-3 and diff.mean() < 1e-4"

#: the paper and the official code of each model class
PAPERS = {
    "RAFTStereo": "RAFT-Stereo (Lipson et al., 3DV 2021; [code](https://github.com/princeton-vl/RAFT-Stereo))",
    "IGEVStereo": "IGEV-Stereo (Xu et al., CVPR 2023; [code](https://github.com/gangweiX/IGEV))",
    "SelectiveRAFT": "Selective-Stereo (Wang et al., CVPR 2024; [code](https://github.com/Windsrain/Selective-Stereo))",
    "WaveletRAFT": "Wavelet-Stereo (Wei et al., preprint; [citation](../citation.md)) on RAFT-Stereo",
    "WaveletIGEV": "Wavelet-Stereo (Wei et al., preprint; [citation](../citation.md)) on IGEV-Stereo",
}
#: model classes whose official code is not public (nothing to be exact against)
NO_OFFICIAL_CODE = {"WaveletRAFT", "WaveletIGEV"}


# ------------------------------------------------------------------------------------------ measurements


def machine() -> str:
    """One line: the CPU model, its logical cores, the OS and torch."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, torch {torch.__version__}"


def load_average() -> float | None:
    """The 1-minute load average, where the OS tells it."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def official_models(fixtures: Path) -> dict[str, list[tuple[str, str, list[str]]]]:
    """``{model name: [(fixture, format label, config fields that differ from the preset)]}``.

    Each fixture checkpoint is read (no unpickling) and resolved by the registered checkpoint formats,
    exactly as `kstereo.load_model` does, so the model a fixture checks is the one the importer builds.
    """
    from kstereo.models import get_model_entry, list_checkpoint_formats, read_state_dict

    found: dict[str, list[tuple[str, str, list[str]]]] = {}
    for fixture in EXACTNESS:
        path = fixtures / fixture
        if not path.is_file():
            raise FileNotFoundError(f"missing the official fixture {path} (the shared reference data, ../shared)")
        sd = read_state_dict(path)
        fmt = next((f for f in list_checkpoint_formats() if f.identify(sd)), None)
        if fmt is None:
            raise ValueError(f"{path}: no registered checkpoint format reads it")
        name, overrides = fmt.resolve(sd)
        preset = get_model_entry(name).config
        differ = sorted(k for k, v in overrides.items() if not _same(getattr(preset, k, v), v))
        found.setdefault(name, []).append((fixture, fmt.label, differ))
    return found


def _same(preset: Any, read: Any) -> bool:
    """Whether a config value read off a checkpoint is the preset's (per-level widths over the levels both have)."""
    if isinstance(preset, tuple | list) and isinstance(read, tuple | list):
        n = min(len(preset), len(read))
        return tuple(preset[:n]) == tuple(read[:n])
    return bool(preset == read)


def measure(name: str, size: tuple[int, int]) -> dict[str, Any]:
    """Parameters, FLOPs per stage and peak memory of ``name`` (deterministic)."""
    import kstereo
    from kstereo.models.cost import count_forward_flops
    from kstereo.training.memory import trace_peak_memory

    model = kstereo.create_model(name).eval()
    flops = count_forward_flops(model, size)
    return {
        "parameters": sum(p.numel() for p in model.parameters()),
        "flops": flops,
        "memory": trace_peak_memory(model, batch=1, image_size=size, iters=flops.iters, training=False),
        "class": type(model).__name__,
        "size_divisor": int(getattr(model, "size_divisor", 1)),
    }


def time_models(names: list[str], size: tuple[int, int], threads: int, rounds: int) -> dict[str, Any]:
    """CPU seconds of one forward per model, side by side: every round times each model once, in turn."""
    import kstereo
    from kstereo.models.cost import time_forward

    models = {name: kstereo.create_model(name).eval() for name in names}
    print(f"machine: {machine()}", flush=True)
    print(f"load average before: {load_average()}; {threads} threads, {size[0]}x{size[1]}, {rounds} round(s)")
    for model in models.values():  # warm-up: one iteration of each, untimed
        time_forward(model, size, iters=1, threads=threads, repeats=1, warmup=False)
    seconds: dict[str, list[float]] = {name: [] for name in names}
    loads: list[float] = []
    for r in range(rounds):
        for name, model in models.items():
            seconds[name] += time_forward(model, size, threads=threads, repeats=1, warmup=False)
            loads.append(load_average() or float("nan"))
            print(f"round {r + 1}: {name:<24}{seconds[name][-1]:8.2f} s   load average {loads[-1]:.2f}", flush=True)
    return {
        "date": datetime.date.today().isoformat(),
        "machine": machine(),
        "threads": threads,
        "size": list(size),
        "rounds": rounds,
        "load_average": [min(loads), max(loads)],
        "seconds": seconds,
    }


# ------------------------------------------------------------------------------------------------- page


def _gflops(flops: float) -> str:
    from kstereo.models.cost import format_gflops

    return format_gflops(flops)


def _weights(name: str, shipped: set[str], official: dict[str, Any]) -> str:
    if name in shipped:
        from kstereo.checkpoint import read_checkpoint_header
        from kstereo.models import weights_path

        extra = read_checkpoint_header(weights_path(name)).get("extra", {})
        return f"shipped ([card](#{name})): trained, {extra.get('recipe')}, {extra.get('step')} steps"
    if name in official:
        labels = sorted({label for _, label, _ in official[name]})
        return f"official importer ({', '.join(labels)} `.pth`, `kstereo.load_model`)"
    return "none"


def _exactness(name: str, cls: str, official: dict[str, Any]) -> str:
    from kstereo.models import get_model_entry

    if name in official:
        parts = []
        for fixture, _, differ in official[name]:
            test, compared = EXACTNESS[fixture]
            read = f"; config read off the checkpoint: {', '.join(differ)}" if differ else ""
            parts.append(f"`{fixture}`: {compared}, max 1e-3 px, mean 1e-4 px (`{test}`){read}")
        return "; ".join(parts)
    if cls in NO_OFFICIAL_CODE:
        return "no official code is public"
    hosts = sorted(n for n in official if get_model_entry(n).model_cls.__name__ == cls)
    if hosts:
        return f"no fixture at these widths; same code as {', '.join(f'`{h}`' for h in hosts)}"
    return "no fixture"


def _time_cell(name: str, runs: list[dict[str, Any]]) -> tuple[str, str | None]:
    for i, run in reversed(list(enumerate(runs))):
        if name in run["seconds"]:
            seconds, letter = run["seconds"][name], chr(ord("A") + i)
            spread = f"{min(seconds):.1f}-{max(seconds):.1f}, " if len(seconds) > 1 else ""
            return f"{statistics.median(seconds):.1f} s ({spread}{letter})", letter
    return "not timed", None


def render(results: dict[str, dict[str, Any]], runs: list[dict[str, Any]], official: dict[str, Any]) -> str:
    """The page's markdown."""
    from kstereo.checkpoint import read_checkpoint_header
    from kstereo.models import get_model_entry, list_pretrained, weights_path
    from kstereo.training.memory import format_bytes

    shipped = set(list_pretrained())
    h, w = SIZE
    lines = [
        "# Model zoo: what each model costs, and where it comes from",
        "",
        "<!-- Generated by `python tools/make_model_zoo.py`; edit the script, not this page. -->",
        "",
        f"Every registered model (`kstereo.list_models()`), at {h}x{w} (KITTI, padded), batch 1, in evaluation",
        "mode, with its default update iterations. `kstereo info NAME` prints the same figures for one model, at",
        "any `--size` and `--iters`.",
        "",
        "- **GFLOPs**: convolutions and matrix products of one forward, 2 FLOPs per multiply-add (GMACs are",
        "  half), counted by `torch.utils.flop_counter.FlopCounterMode` on the meta device",
        "  (`kstereo.models.cost.count_forward_flops`); element-wise operations, normalisation, activations and",
        "  interpolation are not counted. The stages follow the forward: encoders (feature and context),",
        "  correlation (the volume's build; for IGEV-Stereo the group-wise volume with its aggregation and",
        "  regression), one update iteration (lookup, update operator, disparity head; every iteration costs",
        "  the same) and the upsampling (once, after the last iteration). They sum to the total.",
        "- **Peak memory**: the largest sum of live tensor storages during that forward, parameters",
        "  excluded (`kstereo.training.memory.trace_peak_memory`: counted on the meta device, nothing",
        "  allocated; equal to the count of a real CPU forward). The process's resident size is larger",
        "  (parameters, the allocator's slack, library workspaces).",
        f"- **CPU time**: one forward at {THREADS} threads, the median (and the range) of the rounds of one run",
        "  in which the models were timed side by side, interleaved; the letter names the run (below). The",
        "  [speed page](speed.md) has the stage times of the full models on an otherwise idle machine.",
        "",
        "Regenerate: `python tools/make_model_zoo.py --no-time` (FLOPs and memory; the recorded times are",
        "kept), `python tools/make_model_zoo.py --time NAME ... --rounds 3` (a timing run, then the page).",
        "",
        "## Cost",
        "",
        "| model | parameters | iterations | GFLOPs | encoders | correlation | per iteration | upsampling | "
        f"peak memory | CPU time, {THREADS} threads |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    used_runs: set[str] = set()
    for name, r in results.items():
        f = r["flops"]
        each = f.per_iteration[0] if len(set(f.per_iteration)) == 1 else max(f.per_iteration)
        cell, run = _time_cell(name, runs)
        if run:
            used_runs.add(run)
        memory = format_bytes(r["memory"]) if r["memory"] else "not counted"
        lines.append(
            f"| `{name}` | {r['parameters'] / 1e6:.2f} M | {f.iters} | {_gflops(f.total)} | {_gflops(f.encoders)} | "
            f"{_gflops(f.correlation)} | {_gflops(each)} | {_gflops(f.upsampling)} | {memory} | {cell} |"
        )
    lines += ["", "Timing runs (`python tools/make_model_zoo.py --time ...`):", ""]
    timed_any = False
    for i, run in enumerate(runs):
        letter = chr(ord("A") + i)
        if letter not in used_runs:
            continue
        timed_any = True
        lo, hi = run["load_average"]
        rates = [
            statistics.median(sec) / (results[n]["flops"].total / 1e12)
            for n, sec in run["seconds"].items()
            if n in results
        ]
        rate = f"; {min(rates):.1f}-{max(rates):.1f} s per TFLOP across its models" if rates else ""
        lines.append(
            f"- **{letter}** ({run['date']}): {', '.join(f'`{n}`' for n in run['seconds'])}; {run['threads']} threads, "
            f"{run['rounds']} round(s), {run['size'][0]}x{run['size'][1]}; {run['machine']}; 1-minute load average "
            f"{lo:.1f}-{hi:.1f} during the run{rate}."
        )
    if timed_any:
        lines += [
            "",
            "Other processes (training runs) shared the two cores and their load came and went: a forward is",
            "up to a few times slower under load than on an idle machine, and a one-round run has one forward",
            "per model. Read these times as what a forward took here, under that load, and compare rows of one",
            "run only. The seconds per TFLOP of a run's models mix the load's changes with how well each model's",
            "layers use the CPU (the narrow small presets use it worst).",
        ]
    if not timed_any:
        lines.append("- none yet: every row is 'not timed'.")
    untimed = [n for n in results if _time_cell(n, runs)[1] is None]
    if untimed and timed_any:
        lines += [
            "",
            f"Not timed here: {', '.join(f'`{n}`' for n in untimed)} (a full-size forward at {h}x{w} takes minutes",
            "on this loaded 2-core machine; `kstereo info NAME` times one).",
        ]
    lines += [
        "",
        "## Weights, exactness, paper",
        "",
        "Weights: *shipped* inside the package (`kstereo.create_model(name, pretrained=True)`), *official",
        "importer* (the published checkpoints of the official code load exactly through `kstereo.load_model`,",
        "see [the how-to](../how-to/official_checkpoints.md)), or *none* (random initialisation; train it with",
        "`kstereo train`). Exactness: the official code was run on random weights and a fixed pair; the test",
        "named loads that checkpoint through the importer and asserts every compared map within the tolerance",
        "(maximum and mean absolute difference, in pixels).",
        "",
        "| model | weights | exact against the official code | paper |",
        "|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| `{name}` | {_weights(name, shipped, official)} | {_exactness(name, r['class'], official)} | "
            f"{PAPERS.get(r['class'], '–')} |"
        )
    for name in sorted(shipped & set(results)):
        lines += _card(name, results[name], read_checkpoint_header(weights_path(name)), get_model_entry(name))
    return "\n".join(lines) + "\n"


def _stage_lines(stages: list[dict[str, Any]]) -> list[str]:
    """One line per stage of training a header records (weights fine-tuned from earlier packaged ones)."""
    lines, first = [], 1
    for k, stage in enumerate(stages, 1):
        last = first + int(stage["steps"]) - 1
        start = f", from `{stage['init'].split(' sha256 ')[0]}`" if stage.get("init") else ""
        lr = f", peak lr {stage['lr']:g}" if stage.get("lr") is not None else ""
        lines.append(
            f"- Stage {k}, steps {first}-{last}{start}{lr}, seed {stage.get('seed')}, commit "
            f"`{str(stage.get('commit'))[:10]}`: {stage.get('data')}; machine: {stage.get('trained_on')}"
        )
        first = last + 1
    return lines


def _training_lines(extra: dict[str, Any]) -> list[str]:
    """The card's training record: the recipe line, then one line per stage, or the data and machine."""
    recipe = f"- Recipe `{extra.get('recipe')}`: {extra.get('step')} steps"
    iters = f"batch {extra.get('batch_size')}, {extra.get('train_iters')} iterations"
    stages = extra.get("stages")
    if stages:
        return [f"{recipe} in {len(stages)} stages, {iters}", *_stage_lines(stages)]
    return [
        f"{recipe}, {iters}, seed {extra.get('seed')}, commit `{str(extra.get('commit'))[:10]}`",
        f"- Data: {extra.get('data')}",
        f"- Machine: {extra.get('trained_on')}",
    ]


def _card(name: str, r: dict[str, Any], header: dict[str, Any], entry: Any) -> list[str]:
    f = r["flops"]
    extra = header.get("extra", {})
    evaluation = extra.get("evaluation", {})
    size_bytes = (REPO / "kstereo" / "models" / "weights" / f"{name}.safetensors").stat().st_size
    crop = extra.get("crop_size", [])
    lines = [
        "",
        f"## {name}",
        "",
        f"{entry.description}.",
        "",
        "**Model details**",
        "",
        "- Model type: stereo matching (left-view disparity, pixels), iterative.",
        f"- Parameters (M): {r['parameters'] / 1e6:.2f}",
        f"- GMACs: {f.total / 2e9:.1f} at {f.image_size[0]}x{f.image_size[1]} with {f.iters} iterations "
        f"({f.per_iteration[0] / 2e9:.2f} per iteration)",
        f"- Image size: any (padded inside to a multiple of {r['size_divisor']}); trained on {crop[0]}x{crop[1]} crops"
        if len(crop) == 2
        else "- Image size: any",
        f"- Weights: `kstereo/models/weights/{name}.safetensors` ({size_bytes / 2**20:.1f} MiB, safetensors, "
        "no pickle); `kstereo.create_model(" + repr(name) + ", pretrained=True)`",
        f"- Paper: {PAPERS.get(r['class'], '–')}",
        "",
        "**Training** (the safetensors header's record)",
        "",
        *_training_lines(extra),
        "",
        "**Evaluation** (the header's record, the [reproduction page](../reproduction.md)'s runs, at "
        + (
            f"{extra['evaluation_iters']} iterations, the model's default; "
            if "evaluation_iters" in extra
            else f"the {header.get('config', {}).get('iters')} iterations of the header's config; the model runs its "
            f"{extra.get('train_iters')} training iterations by default; "
        )
        + "see that page's EPE against iterations)",
        "",
        "| data | region | EPE (px) | bad-1 (%) | bad-2 (%) | bad-3 (%) |",
        "|---|---|---|---|---|---|",
    ]
    for data, regions in evaluation.items():
        for region, m in regions.items():
            lines.append(
                f"| {data} | {region} | {m['epe']:.3f} | {m['bad1']:.2f} | {m['bad2']:.2f} | {m['bad3']:.2f} |"
            )
    lines += [
        "",
        "*synthetic*: the held-out split of the synthetic generator; *motorcycle*: Middlebury 2014 Motorcycle,",
        "quarter size (the evaluation pair); *aloe*: Middlebury 2006 Aloe, a third of its size (the validation",
        "pair). Regions: all valid pixels, non-occluded, and the high- and low-frequency regions (Canny edges of",
        "the ground truth, the paper's masks).",
        "",
        "**Limitations**",
        "",
        f"- A research-scale model: {r['parameters'] / 1e6:.1f} M parameters, {extra.get('step')} steps on a "
        "2-core CPU, synthetic scenes only",
        "  (their disparity range is in the data above): it has seen no real image and no large disparity,",
        "  and SGBM beats it on the Motorcycle pair ([reproduction page](../reproduction.md)).",
        "- Use it to learn, test and compare the components on one host, not for deployment; for real images",
        "  load the official checkpoints of a full-size model.",
    ]
    return lines


# ------------------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    """Measure, time and write the page; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-time", action="store_true", help="no timing: keep the recorded times")
    parser.add_argument("--time", nargs="*", metavar="NAME", help="time these models (none named: every model)")
    parser.add_argument("--rounds", type=int, default=1, help="timing rounds (default 1)")
    parser.add_argument("--threads", type=int, default=THREADS, help=f"timing threads (default {THREADS})")
    parser.add_argument("--fixtures", type=Path, default=FIXTURES, help="the official fixtures (../shared/fixtures)")
    parser.add_argument("--out", type=Path, default=PAGE, help="the page to write")
    parser.add_argument("--no-page", action="store_true", help="only record the timing run, do not write the page")
    args = parser.parse_args(argv)

    from kstereo.models import list_models

    names = list_models()
    if args.rounds < 1 or args.threads < 1:
        parser.error(f"--rounds and --threads must be at least 1, got {args.rounds} and {args.threads}")
    unknown = sorted(set(args.time or []) - set(names))
    if unknown:
        parser.error(f"--time: unknown models {unknown}; registered: {names}")
    runs: list[dict[str, Any]] = json.loads(TIMINGS.read_text()) if TIMINGS.is_file() else []
    if not args.no_time:
        runs.append(time_models(args.time or names, SIZE, args.threads, args.rounds))
        TIMINGS.write_text(json.dumps(runs, indent=1) + "\n")
        print(f"recorded the run in {TIMINGS.relative_to(REPO)}")
    if args.no_page:
        return 0
    official = official_models(args.fixtures)
    results = {}
    for name in names:
        results[name] = measure(name, SIZE)
        print(f"{name:<24}{_gflops(results[name]['flops'].total):>10} GFLOPs", flush=True)
    args.out.write_text(render(results, runs, official))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
