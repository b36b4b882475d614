"""Generate the figure of the Getting started page from the shipped weights.

Run from the repository root::

    python docs/scripts/make_getting_started_figures.py

writes ``docs/img/getting_started/motorcycle.png``: the Middlebury 2014 "Motorcycle" pair's left
image and ground truth, then for the shipped ``wavelet_raft_small`` (32 iterations, padded to a
multiple of 32 as the benchmark protocol does) and for OpenCV SGBM (`benchmark.methods.make_method`'s
data-range SGBM, as ``kstereo bench`` runs it) the predicted disparity and the KITTI-style error map
(`benchmark.visualize.error_image`), titled with EPE and bad-2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

import kstereo
from benchmark.methods import make_method
from benchmark.protocols import get_protocol
from benchmark.visualize import error_image
from data_loaders import get_dataset
from kstereo.metrics import disparity_metrics
from kstereo.types import collate_samples
from kstereo.visualize import colorize_disparity

OUT = Path(__file__).resolve().parents[1] / "img" / "getting_started"

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_benchmark_figures import _save  # noqa: E402  (the 256-colour PNG writer of the figure scripts)


def main() -> None:
    """Write the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="output folder (default: docs/img/getting_started)")
    args = parser.parse_args()

    sample = get_dataset("motorcycle")[0]
    gt, valid = sample.disparity[None], sample.valid[None]
    model = kstereo.create_model("wavelet_raft_small", pretrained=True).eval()
    with torch.inference_mode():
        learned = model(sample.left[None], sample.right[None], iters=32, pad_to=32).disparity
    sgbm = make_method("sgbm", protocol=get_protocol("motorcycle"))
    classical = sgbm.predict(collate_samples([sample]), 0).disparity
    top = float(gt[valid].max())

    fig, axes = plt.subplots(3, 2, figsize=(8.5, 8.4))
    axes[0, 0].imshow(sample.left.permute(1, 2, 0).numpy())
    axes[0, 0].set_title("left image (Middlebury 2014 Motorcycle, quarter size)", fontsize=10)
    axes[0, 1].imshow(colorize_disparity(gt[0, 0], top, valid[0, 0]))
    axes[0, 1].set_title("ground truth (black: unknown)", fontsize=10)
    for row, (name, disp) in enumerate((("wavelet_raft_small, 32 iterations", learned), ("SGBM", classical)), 1):
        m = disparity_metrics(disp, gt, valid)
        axes[row, 0].imshow(colorize_disparity(disp[0, 0], top))
        axes[row, 0].set_title(f"{name}: disparity", fontsize=10)
        axes[row, 1].imshow(error_image(disp[0, 0].numpy(), gt[0, 0].numpy(), valid[0, 0].numpy()))
        axes[row, 1].set_title(f"error: EPE {m['epe'].item():.2f} px, bad-2 {m['bad2'].item():.1f} %", fontsize=10)
    for ax in axes.flat:
        ax.axis("off")
    fig.tight_layout()
    _save(fig, args.out / "motorcycle.png")


if __name__ == "__main__":
    main()
