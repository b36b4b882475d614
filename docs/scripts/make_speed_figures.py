"""Plot and tabulate the scaling measurements of ``benchmark.speed.scaling`` for docs/results/speed.md.

Reads the JSON files the measurement wrote (default: every ``docs/img/speed/scaling_*.json``), writes
``docs/img/speed/scaling.png`` (time of a forward with 8 and 32 iterations and peak memory against the
number of pixels, both correlation implementations) and prints the markdown table of the page.

Usage (from the repository root)::

    python -m benchmark.speed.scaling --threads 1 --clock cpu --json docs/img/speed/scaling_1thread_cpu.json
    python docs/scripts/make_speed_figures.py
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from kstereo.io import atomic_write

ROOT = Path(__file__).resolve().parents[2]
IMG = ROOT / "docs" / "img" / "speed"


def forward_time(r: dict, iters: int) -> float:
    """The model ``T(n) = T_enc + n T_it + T_up``."""
    return r["t_enc_s"] + iters * r["t_it_s"] + r["t_up_s"]


def table(rows: list[dict]) -> str:
    """The markdown table of one measurement file."""
    lines = [
        "| input | correlation | T_enc (s) | T_it (s) | T(8) (s) | T(32) (s) | peak RSS (GiB) | forward, measured |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['height']}x{r['width']} | {r['implementation']} | failed | | | | | |")
            continue
        check = ""
        if "verify_s" in r:
            check = f"{r['verify_iters']} it: {r['verify_s']:.1f} s (model {r['model_s']:.1f} s)"
        lines.append(
            f"| {r['height']}x{r['width']} | {r['implementation']} | {r['t_enc_s']:.2f} | {r['t_it_s']:.3f} | "
            f"{forward_time(r, 8):.1f} | {forward_time(r, 32):.1f} | {r['peak_rss_mb'] / 1024:.2f} | {check} |"
        )
    return "\n".join(lines)


def plot(datasets: dict[str, list[dict]], out: Path) -> None:
    """Time (T(8), T(32)) and peak memory against megapixels, one line per implementation and file."""
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    styles = {"volume": "-", "light": "--"}
    for label, rows in datasets.items():
        for impl in ("volume", "light"):
            rs = sorted(
                (r for r in rows if r["implementation"] == impl and "error" not in r),
                key=lambda r: r["height"] * r["width"],
            )
            if not rs:
                continue
            mp = [r["height"] * r["width"] / 1e6 for r in rs]
            for iters, marker in ((8, "o"), (32, "s")):
                ax_t.plot(
                    mp,
                    [forward_time(r, iters) for r in rs],
                    styles[impl],
                    marker=marker,
                    ms=4,
                    label=f"{impl}, {iters} it ({label})",
                )
            ax_m.plot(
                mp, [r["peak_rss_mb"] / 1024 for r in rs], styles[impl], marker="o", ms=4, label=f"{impl} ({label})"
            )
    for ax in (ax_t, ax_m):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("input megapixels")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax_t.set_ylabel("forward time (s)")
    ax_t.set_title("RAFT-Stereo forward time, T_enc + n T_it + T_up")
    ax_m.set_ylabel("peak RSS (GiB)")
    ax_m.set_title("peak resident memory of the forward")
    ax_m.axhline(24, color="grey", lw=0.8)
    ax_m.text(0.07, 24 * 1.05, "24 GiB", fontsize=7, color="grey")
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def main() -> None:
    """Read the measurements, write the plot, print the tables."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "files", nargs="*", type=Path, help="scaling JSON files (default: docs/img/speed/scaling_*.json)"
    )
    args = parser.parse_args()
    files = args.files or sorted(IMG.glob("scaling_*.json"))
    datasets = {}
    for f in files:
        rows = json.loads(f.read_text())
        r0 = next(r for r in rows if "error" not in r)
        label = f"{r0['threads']} thread{'s' if r0['threads'] > 1 else ''}, {r0.get('clock', 'wall')} time"
        datasets[label] = rows
        print(f"### {label} ({f.name})\n\n{table(rows)}\n")
    plot(datasets, IMG / "scaling.png")
    print(f"wrote {IMG / 'scaling.png'}")


if __name__ == "__main__":
    main()
