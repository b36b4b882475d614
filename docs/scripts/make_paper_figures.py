"""Generate the figures of the paper page (docs/explanation/paper.md) from the shipped small models.

Run from the repository root::

    OMP_NUM_THREADS=1 python docs/scripts/make_paper_figures.py

(about 20 s at one thread on a 2-core CPU; longer while other jobs share it). Everything is computed from
``kstereo.create_model(name, pretrained=True)`` of ``raft_stereo_small`` and ``wavelet_raft_small`` on the
Middlebury 2014 "Motorcycle" pair (``data_loaders.motorcycle``: scikit-image's copy, quarter size, with ground
truth), so when the shipped weights change, rerunning this script is all it takes. The models run at their
default iterations (``config.iters``) with ``pad_to=32``, as the Motorcycle benchmark protocol runs them.
Writes, into ``docs/img/paper/`` (all of them or none: one atomic group write):

- ``frequency_mask.png``: the paper's high/low-frequency split of the scene, `kstereo.metrics.frequency_masks`
  on the ground truth (the masks behind EPE-high and EPE-low), with the two crops of the next figures;
- ``iterations_<crop>.png`` for each crop of `CROPS`: the disparity and its absolute error after iterations
  1, 2, 4 and the last, ``raft_stereo_small`` above ``wavelet_raft_small``;
- ``internals.png``: ``wavelet_raft_small``'s internal maps at the finest update level (1/4): $F_h$
  (channel-mean ``|F_h|`` per level, ``state.extras["f_h"]``), the IFA's attention (the HSA's spatial maps,
  before their saturating sigmoid, and the LSA's channel weights) and the HP-LSTM's forget gate (channel
  mean), captured during the forward.
"""

from __future__ import annotations

import argparse
import io
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
import torch.nn.functional as F
from matplotlib.patches import Rectangle
from PIL import Image
from torch import Tensor

import kstereo
from data_loaders import get_dataset
from kstereo.io import atomic_write_group
from kstereo.metrics import frequency_masks
from kstereo.upsample import pad_to_multiple, unpad

OUT = Path(__file__).resolve().parents[1] / "img" / "paper"
#: the two compared shipped models (pinned, not ``list_pretrained()``: the "w/o HPU" ablation that also ships is
#: not in these figures)
MODELS = ("raft_stereo_small", "wavelet_raft_small")
#: the Motorcycle protocol's padding (`benchmark.protocols`: ``pad_multiple=32``)
PAD_TO = 32
#: name -> (top, left, height, width, what it shows), in pixels of the 500x741 quarter-size pair
CROPS: dict[str, tuple[int, int, int, int, str]] = {
    "fork": (70, 450, 170, 170, "handlebar, mirror, headlight and fork"),
    "wheel": (210, 45, 170, 170, "rear wheel and spokes, a leg of the bench"),
}
ERROR_TOP = 8.0  # px: the top of the error colour bar (larger errors are clipped for display)


# ------------------------------------------------------------------------------------------ capture


@contextmanager
def _wrapped(obj: Any, name: str, store: list[Any], inputs: list[Any] | None = None) -> Iterator[None]:
    """Wrap the method ``obj.name`` on this instance: keep what it returns (and its first argument in ``inputs``).

    The update block calls the IFA attentions' ``attend`` directly (not their modules), so forward hooks on
    them never fire; an instance attribute shadows the class's method for the duration, then is deleted.
    """
    method = getattr(obj, name)

    def wrapper(*args: Any) -> Any:
        if inputs is not None:
            inputs.append(args[0].detach().clone())
        result = method(*args)
        store.append(result.detach().clone() if isinstance(result, Tensor) else result)
        return result

    setattr(obj, name, wrapper)
    try:
        yield
    finally:
        delattr(obj, name)


def run_with_internals(model: Any, left: Tensor, right: Tensor) -> tuple[Any, dict[str, Any]]:
    """One forward (default iterations, every iteration returned) that also keeps the finest level's internals.

    Returns the `StereoOutput` and ``maps``: ``f_h`` (E_h's output per level, once per forward: what ``prepare``
    puts in ``state.extras["f_h"]``), ``forget``
    (the HP-LSTM's forget gate $\\sigma(W_f * [h, x] + c_f)$ at 1/4, one per iteration), ``lsa`` and ``hsa``
    (what each LSA / HSA round of the 1/4 level's IFA computed, in call order: every iteration runs all rounds)
    and ``hsa_logit`` (the HSA before its sigmoid, recomputed from its convolution and checked against ``hsa``).
    """
    block = model.update_block
    adapter = block.adapters[0]
    if adapter.rounds < 2:
        raise ValueError(f"expected an IFA with an LSA and an HSA round (rounds >= 2), got rounds={adapter.rounds}")
    maps: dict[str, Any] = {"f_h": [], "bias": [], "forget": [], "lsa": [], "hsa": [], "hsa_logit": []}
    hsa_inputs: list[Tensor] = []

    def keep_f_h(module: Any, args: Any, output: Any) -> None:
        maps["f_h"].append([f.detach().clone() for f in output])

    def keep_bias(module: Any, args: Any, output: Tensor) -> None:  # (c_i, c_f, c_g, c_o), once per forward
        maps["bias"].append(output.chunk(4, dim=1)[1].detach().clone())

    def keep_forget(module: Any, args: Any, output: Tensor) -> None:
        # the gate pre-activations (i, f, g, o); computed here, before the cell turns them into gates in place
        maps["forget"].append(torch.sigmoid(output.chunk(4, dim=1)[1] + maps["bias"][-1]))

    hooks = [
        model.high_encoder.register_forward_hook(keep_f_h),
        model.context_proj[0].register_forward_hook(keep_bias),
        block.cells[0].conv.register_forward_hook(keep_forget),
    ]
    try:
        with ExitStack() as stack:
            for j, attention in enumerate(adapter.attentions):  # round j + 1: LSA when odd, HSA when even
                if j % 2 == 0:
                    stack.enter_context(_wrapped(attention, "attend", maps["lsa"]))
                else:
                    stack.enter_context(_wrapped(attention, "attend", maps["hsa"], hsa_inputs))
            stack.enter_context(torch.inference_mode())
            out = model(left, right, pad_to=PAD_TO, return_sequence=True)
    finally:
        for hook in hooks:
            hook.remove()
    # the HSA's logit z (HSA = sigmoid(z)) from its parts: its 7x7 conv on the channel-wise max and mean of the
    # F_h it was given; the sigmoid saturates on these weights, z shows where the attention points
    rounds_hsa = len(adapter.attentions) // 2
    with torch.inference_mode():
        for n, f in enumerate(hsa_inputs):
            conv = adapter.attentions[2 * (n % rounds_hsa) + 1].conv
            pooled = torch.cat([f.amax(dim=1, keepdim=True), f.mean(dim=1, keepdim=True)], dim=1)
            z = F.conv2d(pooled, conv.weight, conv.bias, padding=conv.padding)
            if not torch.allclose(torch.sigmoid(z), maps["hsa"][n], atol=1e-5):
                raise RuntimeError("the HSA recomputed from its parts differs from what the model computed")
            maps["hsa_logit"].append(z)
    return out, maps


# ------------------------------------------------------------------------------------------ drawing


def _png(fig: plt.Figure) -> bytes:
    """The figure as a PNG (72 dpi, 256 colours: keeps each figure small)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72, bbox_inches="tight")
    plt.close(fig)
    buf.seek(0)
    small = io.BytesIO()
    Image.open(buf).convert("RGB").quantize(256).save(small, format="PNG", optimize=True)
    return small.getvalue()


def _masked(x: Tensor, valid: Tensor) -> np.ma.MaskedArray:
    return np.ma.masked_array(x.numpy(), mask=~valid.numpy())


def _cmap(name: str, bad: str = "0.55") -> matplotlib.colors.Colormap:
    cmap = matplotlib.colormaps[name].copy()
    cmap.set_bad(bad)
    return cmap


def _crop(x: Tensor, box: tuple[int, int, int, int, str]) -> Tensor:
    top, left, h, w, _ = box
    return x[..., top : top + h, left : left + w]


def _to_image(level_map: Tensor, scale: int, pads: tuple[int, int, int, int]) -> Tensor:
    """A map of the padded input at ``1 / scale`` as an image-size map (nearest: the level's resolution shows)."""
    return unpad(F.interpolate(level_map, scale_factor=float(scale), mode="nearest"), pads)


def mask_figure(sample: Any, high: Tensor, low: Tensor) -> plt.Figure:
    """The image with the high-frequency region, the ground truth, and the mask with the crops marked."""
    gt, valid = sample.disparity[0], sample.valid[0]
    image = sample.left.permute(1, 2, 0).numpy()
    counted = int(valid.sum())
    h, lo = high[0, 0], low[0, 0]
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.9), layout="constrained")
    over = image * 0.5  # dimmed, so that the one-pixel edges show
    over[h.numpy()] = (1.0, 0.85, 0.0)
    axes[0].imshow(over)
    axes[0].set_title("left image (dimmed), high-frequency region in yellow", fontsize=10)
    shown = axes[1].imshow(_masked(gt, valid), cmap=_cmap("turbo"))
    fig.colorbar(shown, ax=axes[1], fraction=0.04, pad=0.02, label="disparity (px)")
    axes[1].set_title("ground truth (grey: unknown)", fontsize=10)
    regions = np.full(gt.shape, 0.35)
    regions[lo.numpy()] = 0.0
    regions[h.numpy()] = 1.0
    axes[2].imshow(regions, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    axes[2].set_title(
        f"high {100 * int(h.sum()) / counted:.1f} % (white), low {100 * int(lo.sum()) / counted:.1f} % (black) "
        "of the counted pixels\ngrey: not counted (no ground truth)",
        fontsize=10,
    )
    for name, (top, left, hh, ww, _) in CROPS.items():
        for ax in (axes[0], axes[2]):
            ax.add_patch(Rectangle((left, top), ww, hh, fill=False, ec="#00e5ff", lw=1.5))
        axes[2].text(left + 3, top - 6, name, color="black", fontsize=9, bbox={"fc": "#00e5ff", "ec": "none", "pad": 1})
    for ax in axes:
        ax.set_axis_off()
    fig.suptitle(
        "Motorcycle: the frequency split of kstereo.metrics.frequency_masks (Canny 100/200 on the ground truth)",
        fontsize=11,
    )
    return fig


def iterations_figure(
    name: str, sample: Any, high: Tensor, sequences: dict[str, list[Tensor]], shown: list[int]
) -> plt.Figure:
    """One crop: image, ground truth and mask; then per model the disparity and |error| after each shown iteration."""
    box = CROPS[name]
    gt, valid = _crop(sample.disparity[0], box), _crop(sample.valid[0], box)
    edge = _crop(high[0, 0], box)
    lo, hi = float(gt[valid].min()), float(gt[valid].max())
    cols = len(shown) + 1
    fig, axes = plt.subplots(2 * len(sequences), cols, figsize=(2.35 * cols + 1.2, 2.3 * 2 * len(sequences)))
    fig.subplots_adjust(wspace=0.18, hspace=0.25)
    axes[0, 0].imshow(_crop(sample.left, box).permute(1, 2, 0).numpy())
    axes[0, 0].set_title("left image", fontsize=9)
    axes[1, 0].imshow(_masked(gt, valid), cmap=_cmap("turbo"), vmin=lo, vmax=hi)
    axes[1, 0].set_title("ground truth", fontsize=9)
    axes[2, 0].imshow(edge.numpy(), cmap="gray", interpolation="nearest")
    axes[2, 0].set_title("high-frequency region", fontsize=9)
    for row, (model_name, sequence) in enumerate(sequences.items()):
        for col, k in enumerate(shown, start=1):
            d = _crop(sequence[k - 1][0, 0], box)
            error = (d - gt).abs()
            epe = float(error[valid].mean())
            epe_high = float(error[edge & valid].mean()) if bool((edge & valid).any()) else float("nan")
            disp_im = axes[2 * row, col].imshow(d.numpy(), cmap=_cmap("turbo"), vmin=lo, vmax=hi)
            axes[2 * row, col].set_title(f"iteration {k}", fontsize=9)
            err_im = axes[2 * row + 1, col].imshow(
                _masked(error.clamp(max=ERROR_TOP), valid), cmap=_cmap("magma"), vmin=0, vmax=ERROR_TOP
            )
            axes[2 * row + 1, col].set_title(f"EPE {epe:.2f}, high {epe_high:.2f} px", fontsize=9)
        for r, what in ((2 * row, "disparity"), (2 * row + 1, "|error|")):
            axes[r, 1].text(
                -0.06,
                0.5,
                f"{model_name}\n{what}",
                transform=axes[r, 1].transAxes,
                rotation=90,
                ha="right",
                va="center",
                fontsize=9,
            )
        fig.colorbar(disp_im, ax=axes[2 * row, :].tolist(), fraction=0.02, pad=0.01, label="disparity (px)")
        fig.colorbar(
            err_im,
            ax=axes[2 * row + 1, :].tolist(),
            fraction=0.02,
            pad=0.01,
            label=f"|error| (px, clipped at {ERROR_TOP:g})",
        )
    for ax in axes.flat:
        ax.set_axis_off()
    fig.suptitle(
        f"Motorcycle, {box[4]} ({box[2]}x{box[3]} px at {box[0]}, {box[1]}): the estimate after each iteration "
        "(grey: no ground truth)",
        fontsize=10,
        y=0.95,
    )
    return fig


def _map_panel(fig: plt.Figure, ax: plt.Axes, x: Tensor, title: str, cmap: str, label: str) -> None:
    values = x.numpy()
    lo, hi = np.percentile(values, (1, 99))
    shown = ax.imshow(values, cmap=cmap, vmin=lo, vmax=max(hi, lo + 1e-6))
    fig.colorbar(shown, ax=ax, fraction=0.035, pad=0.02, label=label)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def internals_figure(
    maps: dict[str, Any], pads: tuple[int, int, int, int], iterations: int, image: Tensor
) -> plt.Figure:
    """F_h per level, the HSA maps and the forget gate (first and last iteration), the LSA channel weights."""
    f_h = maps["f_h"][0]
    rounds_lsa = len(maps["lsa"]) // iterations  # LSA rounds per iteration (odd rounds)
    rounds_hsa = len(maps["hsa"]) // iterations  # HSA rounds per iteration (even rounds)
    fig, axes = plt.subplots(3, 4, figsize=(17, 8.2), layout="constrained")
    axes[0, 0].imshow(image.permute(1, 2, 0).numpy())
    axes[0, 0].set_title("left image", fontsize=9)
    axes[0, 0].set_axis_off()
    for level, f in enumerate(f_h):
        scale = 4 * 2**level
        _map_panel(
            fig,
            axes[0, level + 1],
            _to_image(f.abs().mean(1, keepdim=True), scale, pads)[0, 0],
            f"$F_h$ at 1/{scale}: channel-mean $|F_h|$",
            "magma",
            "mean |F_h|",
        )
    # the HSA saturates (most of its values are 1.0 in float32): its logit shows where it points
    for col, (k, j) in enumerate([(0, 0), (0, rounds_hsa - 1), (iterations - 1, 0), (iterations - 1, rounds_hsa - 1)]):
        n = k * rounds_hsa + j
        hsa = _to_image(maps["hsa"][n], 4, pads)[0, 0]
        saturated = 100 * float((hsa > 0.999).float().mean())
        _map_panel(
            fig,
            axes[1, col],
            _to_image(maps["hsa_logit"][n], 4, pads)[0, 0],
            f"IFA: HSA of round {2 * j + 2}, iteration {k + 1} (weights of $F_l$)\n"
            f"HSA min {float(hsa.min()):.3f}, above 0.999 at {saturated:.1f} % of pixels",
            "viridis",
            "logit z, HSA = sigmoid(z)",
        )
    for col, k in enumerate((0, iterations - 1)):
        _map_panel(
            fig,
            axes[2, col],
            _to_image(maps["forget"][k].mean(1, keepdim=True), 4, pads)[0, 0],
            f"HP-LSTM forget gate, iteration {k + 1}\n(channel mean: share of $F_h'$ kept)",
            "cividis",
            "mean f",
        )
    for col, j in enumerate((0, rounds_lsa - 1), start=2):
        weights = torch.stack([maps["lsa"][k * rounds_lsa + j][0, :, 0, 0] for k in range(iterations)], dim=1)
        ax = axes[2, col]
        shown = ax.imshow(weights.numpy(), cmap="viridis", aspect="auto", interpolation="nearest")
        fig.colorbar(shown, ax=ax, fraction=0.035, pad=0.02, label="LSA")
        ax.set_title(f"IFA: LSA of round {2 * j + 1} (weights of $F_h$'s channels)", fontsize=9)
        ax.set_xticks(range(iterations), [str(k + 1) for k in range(iterations)], fontsize=8)
        ax.set_xlabel("iteration", fontsize=9)
        ax.set_ylabel("channel", fontsize=9)
    return fig


# ------------------------------------------------------------------------------------------ main


def shown_iterations(iterations: int) -> list[int]:
    """Iterations 1, 2, 4, ... below ``iterations``, and the last one.

    Examples:
        >>> shown_iterations(8), shown_iterations(12), shown_iterations(1)
        ([1, 2, 4, 8], [1, 2, 4, 8, 12], [1])
    """
    powers = [2**p for p in range(iterations.bit_length()) if 2**p < iterations]
    return [*powers, iterations]


def make_figures() -> dict[str, bytes]:
    """Run the two compared shipped models on Motorcycle and draw every figure; returns ``{file name: PNG bytes}``."""
    sample = get_dataset("motorcycle")[0]
    left, right = sample.left[None], sample.right[None]
    high, low = frequency_masks(sample.disparity[None], sample.valid[None])
    sequences: dict[str, list[Tensor]] = {}
    maps: dict[str, Any] = {}
    iterations = 0
    for name in MODELS:
        start = time.perf_counter()
        model = kstereo.create_model(name, pretrained=True).eval()
        if name.startswith("wavelet"):
            out, maps = run_with_internals(model, left, right)
        else:
            with torch.inference_mode():
                out = model(left, right, pad_to=PAD_TO, return_sequence=True)
        sequences[name] = out.sequence
        iterations = out.iterations
        print(f"{name}: {out.iterations} iterations ({model.weights_info}) in {time.perf_counter() - start:.1f} s")
    if len({len(s) for s in sequences.values()}) != 1:
        raise RuntimeError(f"the models ran different iterations: { {k: len(s) for k, s in sequences.items()} }")
    _, pads = pad_to_multiple(left, PAD_TO)
    draw: dict[str, Callable[[], plt.Figure]] = {
        "frequency_mask.png": lambda: mask_figure(sample, high, low),
        **{
            f"iterations_{crop}.png": (
                lambda crop=crop: iterations_figure(crop, sample, high, sequences, shown_iterations(iterations))
            )
            for crop in CROPS
        },
        "internals.png": lambda: internals_figure(maps, pads, iterations, sample.left),
    }
    return {file: _png(make()) for file, make in draw.items()}


def main() -> None:
    """Write the figures (all of them or none)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="output folder (default: docs/img/paper)")
    args = parser.parse_args()
    start = time.perf_counter()
    figures = make_figures()

    def writer(data: bytes) -> Callable[[str], None]:
        def write(tmp: str) -> None:
            Path(tmp).write_bytes(data)

        return write

    atomic_write_group([(args.out / file, writer(data)) for file, data in figures.items()], make_parents=True)
    for file, data in figures.items():
        print(f"wrote {args.out / file} ({len(data) // 1024} kB)")
    print(f"done in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
