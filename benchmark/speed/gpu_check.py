"""One prepared GPU check: CUDA parity against the CPU, fp32/bf16 speed against the official code, peak memory.

Run once on a machine with a CUDA device (it also runs with ``--device cpu``, for checking the script
itself on a CPU machine at a small size). In one process:

1. **Parity.** Every checked model (`MODELS`: RAFT-Stereo, Wavelet-RAFT and IGEV-Stereo at their default
   configurations with seeded random weights, and every shipped small model with its weights) runs
   on the Motorcycle pair resized to ``--parity-size`` on the CPU in fp32 and on the device in fp32 and
   bf16 autocast; the script reports the maximum and mean absolute difference of the full-resolution
   disparities against the CPU's, and whether fp32 stays within `PARITY_BOUND` (1e-2 px max, 1e-3 px
   mean: other kernels and summation orders, iterated; TF32 is switched off so that fp32 means fp32).
2. **Speed.** At ``--height x --width`` and ``--iters`` iterations: kstereo's RAFT-Stereo, Wavelet-RAFT (at
   ``--iters`` and at 8) and IGEV-Stereo in fp32 and bf16, and the official RAFT-Stereo from a checkout
   given with ``--official-raft`` (same weights, `benchmark.speed.official_vs_kstereo.build_official`), timed
   **alternating** (`benchmark.timing.time_alternating`) after ``--warmup`` runs each, ``--runs`` times, with
   the device synchronized around every forward; medians and bests.
3. **Memory.** Each timed model's peak device memory over one forward (``torch.cuda.max_memory_allocated``
   after a reset; on a CPU device: not measured).

Writes ``gpu_check.json`` and ``gpu_check.md`` (the tables for the speed results page) into ``--out``.
The official code needs ``opt_einsum`` and ``scipy`` on that machine (as wheels if it has no index).

Usage::

    python -m benchmark.speed.gpu_check --out $OUT --official-raft third_party/raft-stereo
    python -m benchmark.speed.gpu_check --out /tmp/gc --device cpu --height 96 --width 192 --iters 2 \\
        --runs 1 --warmup 0 --parity-size 64 128                  # the script itself, on a CPU
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from benchmark.timing import Timings, time_alternating, warm_up

__all__ = ["MODELS", "PARITY_BOUND", "check_parity", "main", "render", "time_models"]

#: Models checked and timed: (label, registry name, pretrained).
MODELS: tuple[tuple[str, str, bool], ...] = (
    ("RAFT-Stereo", "raft_stereo", False),
    ("Wavelet-RAFT", "wavelet_raft", False),
    ("IGEV-Stereo", "igev_stereo", False),
    ("RAFT-Stereo-small (shipped)", "raft_stereo_small", True),
    ("Wavelet-RAFT-small (shipped)", "wavelet_raft_small", True),
    ("Wavelet-RAFT-small w/o HPU (shipped)", "wavelet_raft_small_gru", True),
)
#: fp32 device against fp32 CPU, in pixels: (max, mean).
PARITY_BOUND = (1e-2, 1e-3)
#: Iterations of the parity runs.
PARITY_ITERS = 8


def _build(name: str, pretrained: bool, seed: int) -> torch.nn.Module:
    import kstereo

    torch.manual_seed(seed)
    return kstereo.create_model(name, pretrained=pretrained).eval()


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _forward(model: Any, left: torch.Tensor, right: torch.Tensor, iters: int, bf16: bool) -> torch.Tensor:
    with torch.autocast(left.device.type, dtype=torch.bfloat16, enabled=bf16):
        return model(left, right, iters=iters).disparity.float()


def check_parity(device: torch.device, size: tuple[int, int], seed: int = 0) -> dict[str, Any]:
    """Each of `MODELS` on the CPU (fp32) and on ``device`` (fp32, bf16): differences of the disparities."""
    from benchmark.speed.official_vs_kstereo import load_images

    left, right = load_images(*size)
    out: dict[str, Any] = {}
    with torch.inference_mode():
        for label, name, pretrained in MODELS:
            model = _build(name, pretrained, seed)
            reference = _forward(model, left, right, PARITY_ITERS, False)
            model.to(device)
            row: dict[str, Any] = {"range_px": [reference.min().item(), reference.max().item()]}
            for mode, bf16 in (("fp32", False), ("bf16", True)):
                got = _forward(model, left.to(device), right.to(device), PARITY_ITERS, bf16).cpu()
                diff = (got - reference).abs()
                row[mode] = {"max_abs_px": diff.max().item(), "mean_abs_px": diff.mean().item()}
            row["fp32_within_bound"] = bool(
                row["fp32"]["max_abs_px"] <= PARITY_BOUND[0] and row["fp32"]["mean_abs_px"] <= PARITY_BOUND[1]
            )
            out[label] = row
            fp32, bf16 = row["fp32"]["max_abs_px"], row["bf16"]["max_abs_px"]
            print(f"parity {label}: fp32 max {fp32:.2e} px, bf16 max {bf16:.2e} px")
    return out


def _runners(args: argparse.Namespace, device: torch.device, left: Any, right: Any) -> dict[str, Callable[[], Any]]:
    runners: dict[str, Callable[[], Any]] = {}
    if args.official_raft:
        from benchmark.speed.official_vs_kstereo import build_official_pair

        official, ours = build_official_pair(Path(args.official_raft), args.seed)
        official.to(device)
        ours.to(device)

        def run_official(bf16: bool) -> Any:
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                return -official(255 * left, 255 * right, iters=args.iters, test_mode=True)[1][:, :1].float()

        runners["official RAFT-Stereo fp32"] = lambda: run_official(False)
        runners["official RAFT-Stereo bf16"] = lambda: run_official(True)
    else:
        ours = _build("raft_stereo", False, args.seed).to(device)
    wavelet = _build("wavelet_raft", False, args.seed).to(device)
    igev = _build("igev_stereo", False, args.seed).to(device)
    for mode, bf16 in (("fp32", False), ("bf16", True)):
        runners[f"kstereo RAFT-Stereo {mode}"] = lambda b=bf16: _forward(ours, left, right, args.iters, b)
        runners[f"kstereo Wavelet-RAFT {mode}"] = lambda b=bf16: _forward(wavelet, left, right, args.iters, b)
        runners[f"kstereo Wavelet-RAFT (8 it) {mode}"] = lambda b=bf16: _forward(wavelet, left, right, 8, b)
        runners[f"kstereo IGEV-Stereo {mode}"] = lambda b=bf16: _forward(igev, left, right, args.iters, b)
    return runners


def time_models(args: argparse.Namespace, device: torch.device) -> dict[str, Any]:
    """Alternating timed forwards of every runner and their peak device memory."""
    from benchmark.speed.official_vs_kstereo import load_images

    left, right = (x.to(device) for x in load_images(args.height, args.width))
    runners = _runners(args, device, left, right)
    outputs: dict[str, Any] = {}
    peaks: dict[str, float | None] = {}

    def keep(r: int, name: str, seconds: float, out: Any) -> None:
        outputs[name] = out

    def progress(r: int, timings: Timings) -> None:
        done = ", ".join(f"{k} {v[-1]:.3f} s" for k, v in timings.seconds.items())
        print(f"round {r + 1}/{args.runs}: {done}", flush=True)

    with torch.inference_mode():
        warm_up(runners, args.warmup)
        for name, fn in runners.items():
            if device.type == "cuda":
                torch.cuda.empty_cache()
                torch.cuda.reset_peak_memory_stats(device)
                base = torch.cuda.memory_allocated(device)
                fn()
                _sync(device)
                peaks[name] = (torch.cuda.max_memory_allocated(device) - base) / 2**20
            else:
                peaks[name] = None
        timings = time_alternating(
            runners, args.runs, sync=lambda: _sync(device), after_call=keep, after_round=progress
        )
    speed: dict[str, Any] = {
        name: {"median_s": timings.median(name), "best_s": timings.best(name), "times_s": t, "peak_mib": peaks[name]}
        for name, t in timings.seconds.items()
    }
    if "official RAFT-Stereo fp32" in outputs:  # the timed outputs, same weights: kstereo against the official
        for mode in ("fp32", "bf16"):
            diff = (outputs[f"kstereo RAFT-Stereo {mode}"] - outputs[f"official RAFT-Stereo {mode}"]).abs()
            speed[f"official RAFT-Stereo {mode}"]["kstereo_diff_px"] = [diff.max().item(), diff.mean().item()]
    return speed


def _device_info(device: torch.device) -> dict[str, Any]:
    info: dict[str, Any] = {"device": str(device), "torch": torch.__version__}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        info.update(name=props.name, memory_gib=round(props.total_memory / 2**30, 1), cuda=torch.version.cuda)
    return info


def render(result: dict[str, Any]) -> str:
    """The Markdown tables of a result: parity, then speed and memory.

    Examples:
        >>> r = {"device": {"device": "cpu"}, "input": [8, 16], "iters": 2, "runs": 1,
        ...      "parity": {"M": {"range_px": [0, 1], "fp32": {"max_abs_px": 0.0, "mean_abs_px": 0.0},
        ...                       "bf16": {"max_abs_px": 0.5, "mean_abs_px": 0.1}, "fp32_within_bound": True}},
        ...      "speed": {"a": {"median_s": 2.0, "best_s": 1.5, "peak_mib": None}}}
        >>> print(render(r).splitlines()[-1])
        | a | 2.000 | 1.500 | - | - |
    """
    dev = result["device"]
    lines = [
        f"Device: {dev.get('name', dev['device'])} (torch {dev.get('torch', '?')}, CUDA {dev.get('cuda', '-')}).",
        "",
        f"Parity: the device against the CPU, {PARITY_ITERS} iterations, "
        f"bound {PARITY_BOUND[0]:g} / {PARITY_BOUND[1]:g} px",
        "",
        "| model | disparity range px | fp32 max | fp32 mean | bf16 max | bf16 mean | fp32 within bound |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, row in result["parity"].items():
        lo, hi = row["range_px"]
        diffs = " | ".join(f"{row[m][k]:.2e}" for m in ("fp32", "bf16") for k in ("max_abs_px", "mean_abs_px"))
        lines.append(f"| {label} | {lo:.1f}-{hi:.1f} | {diffs} | {'yes' if row['fp32_within_bound'] else 'no'} |")
    h, w = result["input"]
    speed = result["speed"]
    official = speed.get("official RAFT-Stereo fp32")
    lines += [
        "",
        f"Speed: {h}x{w}, {result['iters']} iterations unless named, {result['runs']} alternating runs (median, best)",
        "",
        "| model | median s | best s | official fp32 / this | peak MiB |",
        "|---|---|---|---|---|",
    ]
    for name, s in speed.items():
        ratio = f"{official['median_s'] / s['median_s']:.2f}x" if official else "-"
        peak = f"{s['peak_mib']:.0f}" if s["peak_mib"] is not None else "-"
        lines.append(f"| {name} | {s['median_s']:.3f} | {s['best_s']:.3f} | {ratio} | {peak} |")
    for name, s in speed.items():
        if "kstereo_diff_px" in s:
            hi, mean = s["kstereo_diff_px"]
            lines.append(f"\nkstereo against {name} on the timed input: max {hi:.2e} px, mean {mean:.2e} px")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmark.speed.gpu_check", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--device", default="cuda", help="default cuda; cpu checks the script itself")
    parser.add_argument("--official-raft", help="an official RAFT-Stereo checkout (core/raft_stereo.py)")
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--iters", type=int, default=32)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--parity-size", type=int, nargs=2, default=(256, 512), metavar=("H", "W"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    device = torch.device(args.device)
    torch.backends.cuda.matmul.allow_tf32 = False  # fp32 means fp32 (PyTorch lets cuDNN use TF32 by default)
    torch.backends.cudnn.allow_tf32 = False
    if device.type == "cuda" and not torch.cuda.is_available():
        print(
            "--device cuda: no CUDA device here (torch.cuda.is_available() is False); use --device cpu", file=sys.stderr
        )
        return 2
    result: dict[str, Any] = {
        "device": _device_info(device),
        "input": [args.height, args.width],
        "iters": args.iters,
        "runs": args.runs,
        "parity_size": list(args.parity_size),
    }
    result["parity"] = check_parity(device, tuple(args.parity_size), args.seed)
    result["speed"] = time_models(args, device)
    from kstereo.io import atomic_write_text

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "gpu_check.json", json.dumps(result, indent=1))
    text = render(result)
    atomic_write_text(out / "gpu_check.md", text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
