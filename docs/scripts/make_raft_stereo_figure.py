"""Draw the data flow of RAFT-Stereo with kstereo's module names (docs/img/models/raft_stereo_flow.png).

The figure of the page "Stereo matching in one page" (docs/explanation/stereo_matching.md); it has the
layout and colours of docs/scripts/make_wavelet_raft_figure.py, so that the two can be compared.

Run from the repository root: ``python docs/scripts/make_raft_stereo_figure.py``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

OUT = Path(__file__).resolve().parents[1] / "img" / "models" / "raft_stereo_flow.png"

#: key: (x, y, height, text, colour) of a box of width W, (x, y) its lower left corner
BOXES = {
    "left": (0.2, 3.9, 1.2, "left image $I_L$", "#dddddd"),
    "right": (0.2, 6.3, 1.2, "right image $I_R$", "#dddddd"),
    "ef": (3.2, 5.3, 1.3, "FeatureEncoder $E_f$\nboth views\n256-d at 1/4", "#cfe2f3"),
    "corr": (6.2, 5.3, 1.3, "Correlation1D\nall pairs, 4-level\npyramid $C$", "#cfe2f3"),
    "cnet": (3.2, 2.3, 1.3, "ContextEncoder\n(left view)\n1/4, 1/8, 1/16", "#d9ead3"),
    "init": (6.2, 2.3, 1.3, "initial_state\n$h^0$ = tanh,\ncontext biases", "#d9ead3"),
    "update": (
        9.4,
        3.6,
        1.9,
        "update x $n_k$:\nlookup corr_fn($d_{k-1}$),\nMotionEncoder,\nConvGRU\n1/16 → 1/8 → 1/4",
        "#ead1dc",
    ),
    "head": (12.6, 3.9, 1.3, "DisparityHead\n$d_k = d_{k-1} + \\Delta d_k$", "#fff2cc"),
    "up": (12.6, 1.2, 1.3, "UpsampleMaskHead,\nconvex_upsample:\nx4, full resolution", "#fff2cc"),
}
W = 2.5
ARROWS = [
    ("left", "ef"),
    ("right", "ef"),
    ("ef", "corr"),
    ("left", "cnet"),
    ("cnet", "init"),
    ("corr", "update"),
    ("init", "update"),
    ("update", "head"),
    ("head", "up"),
]


def _edge(box: tuple[float, float, float], towards: tuple[float, float], gap: float = 0.12) -> tuple[float, float]:
    """Where the line from the centre of ``box`` (x, y, height) to ``towards`` leaves the box, plus a gap."""
    x, y, height = box
    cx, cy = x + W / 2, y + height / 2
    dx, dy = towards[0] - cx, towards[1] - cy
    t = min(abs((W / 2 + gap) / dx) if dx else float("inf"), abs((height / 2 + gap) / dy) if dy else float("inf"))
    return cx + t * dx, cy + t * dy


def main() -> None:
    """Render and save the figure."""
    fig, ax = plt.subplots(figsize=(12.5, 5.0))
    centers, frames = {}, {}
    for key, (x, y, height, text, color) in BOXES.items():
        ax.add_patch(FancyBboxPatch((x, y), W, height, boxstyle="round,pad=0.05", fc=color, ec="#444444"))
        ax.text(x + W / 2, y + height / 2, text, ha="center", va="center", fontsize=8.5)
        centers[key], frames[key] = (x + W / 2, y + height / 2), (x, y, height)
    for a, b in ARROWS:
        start, end = _edge(frames[a], centers[b]), _edge(frames[b], centers[a])
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=12, shrinkA=0, shrinkB=0))
    loop = {"arrowstyle": "-|>", "connectionstyle": "arc3,rad=0.45", "mutation_scale": 12}
    ax.annotate("", xy=(10.9, 5.65), xytext=(13.85, 5.35), arrowprops=loop)
    ax.text(10.7, 6.55, "next iteration: look $C$ up around $d_k$", fontsize=8)
    ax.text(9.3, 1.5, "eval mode upsamples the last\niteration only; training, every one", fontsize=8)
    ax.set_xlim(0, 15.3)
    ax.set_ylim(0.9, 7.9)
    ax.axis("off")
    ax.set_title("RAFT-Stereo data flow (kstereo.models.RAFTStereo)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110, bbox_inches="tight")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
