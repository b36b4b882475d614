"""The Middlebury 2006 "Aloe" pair with ground truth, embedded in the package (the validation pair, no download).

The three files in ``data_loaders/data/aloe/`` are OpenCV's ``samples/data/aloeL.jpg``, ``aloeR.jpg``
and ``aloeGT.png`` (as packaged by Debian ``opencv-doc`` 4.6.0), originally the full-size "Aloe" scene
of the Middlebury 2006 dataset (Hirschmüller & Scharstein, CVPR 2007); the folder's ``README.md``
gives their origin and checksums. The images are 1282 x 1110 RGB JPEG; the ground truth is an 8-bit
PNG whose value is the left-view disparity in full-size pixels (integers, 0 = unknown, 3.45 % of the
pixels; at most 211).

Aloe is the project's real **validation** pair: settings may be chosen on it (Motorcycle,
`data_loaders.motorcycle`, stays the evaluation pair). It is never a training set or a texture source.

`load_aloe` gives it at full size, half size (the default, 641 x 555, disparities up to 105.5 px,
comparable to Motorcycle's quarter size) or a third (427 x 370, Middlebury's own small size). The
reduced sizes cut the full-size pair into ``k x k`` blocks (``k = 2`` or ``3``; the right column and
bottom rows that do not fill a block are dropped: 1282 = 3 * 427 + 1): each image pixel is its block's
mean (``cv2.INTER_AREA`` at an integer factor), and each ground-truth pixel is its block's mean
disparity divided by ``k`` where all ``k * k`` pixels are known and differ by at most 1 full-size
pixel, else unknown, so that depth edges are unknown rather than blended (`_downsample_disparity`).
There is no occlusion mask (``nonocc`` all true) and no right-view ground truth.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import torch

from data_loaders._base import EmbeddedPairDataset, Transform, make_sample
from kstereo.types import StereoSample

__all__ = ["ALOE_SCALES", "AloeDataset", "load_aloe"]

#: The folder of the embedded files (``aloeL.jpg``, ``aloeR.jpg``, ``aloeGT.png``, ``README.md``).
ALOE_DIR = Path(__file__).resolve().parent / "data" / "aloe"
#: The accepted scales and their names: full size, half, a third.
ALOE_SCALES: dict[float, str] = {1.0: "full", 0.5: "half", 1 / 3: "third"}
#: The largest full-size ground-truth disparity (211) plus one: ``meta["ndisp"]`` is this bound scaled.
_FULL_NDISP = 212


def _check_scale(scale: float) -> tuple[float, int]:
    """The accepted scale nearest ``scale`` (within 1e-6) and its block size ``k = 1 / scale``."""
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        for accepted in ALOE_SCALES:
            if abs(float(scale) - accepted) < 1e-6:
                return accepted, round(1 / accepted)
    raise ValueError(f"Aloe: scale must be 1.0 (full size), 0.5 (half) or 1/3 (a third), got {scale!r}")


def _downsample_disparity(gt: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a full-size disparity map (0 = unknown) by ``k x k`` blocks; the partial last blocks are dropped.

    A block's disparity is its mean divided by ``k`` where all ``k * k`` pixels are known (``> 0``) and
    their maximum and minimum differ by at most 1 full-size pixel; elsewhere it is unknown (0, not valid).

    Args:
        gt: ``(H, W)`` full-size disparity, 0 where unknown.
        k: the block size (the scale is ``1 / k``).

    Returns:
        ``(disparity, valid)``, float32 and bool, both ``(H // k, W // k)``.

    Examples:
        >>> gt = np.array([[4, 4, 9, 0], [5, 5, 9, 9]], dtype=np.uint8)
        >>> d, v = _downsample_disparity(gt, 2)
        >>> d.tolist(), v.tolist()
        ([[2.25, 0.0]], [[True, False]])
    """
    h, w = gt.shape[0] // k, gt.shape[1] // k
    blocks = gt[: h * k, : w * k].astype(np.float32).reshape(h, k, w, k)
    known = (blocks > 0).all(axis=(1, 3))
    flat = (blocks.max(axis=(1, 3)) - blocks.min(axis=(1, 3))) <= 1.0
    valid = known & flat
    disparity = np.where(valid, blocks.mean(axis=(1, 3)) / k, 0.0).astype(np.float32)
    return disparity, valid


def _read(name: str, flags: int) -> np.ndarray:
    import cv2

    path = ALOE_DIR / name
    array = cv2.imread(str(path), flags)
    if array is None:
        raise FileNotFoundError(f"Aloe: cannot read the embedded file {path} (the package data is incomplete)")
    return array


@functools.cache
def _load_arrays(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Left and right float32 RGB ``(h, w, 3)`` in ``[0, 1]``, disparity float32 and valid bool ``(h, w)``."""
    import cv2

    def rgb(name: str) -> np.ndarray:  # OpenCV decodes to BGR
        return np.asarray(cv2.cvtColor(_read(name, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB), dtype=np.float32) / 255.0

    left, right = rgb("aloeL.jpg"), rgb("aloeR.jpg")
    gt = _read("aloeGT.png", cv2.IMREAD_UNCHANGED)
    if gt.shape != left.shape[:2] or right.shape != left.shape:
        raise ValueError(
            f"Aloe: the embedded files differ in size: left {left.shape[:2]}, right {right.shape[:2]}, "
            f"ground truth {gt.shape}"
        )
    if k == 1:
        disparity, valid = gt.astype(np.float32), gt > 0
    else:
        full_h, full_w = gt.shape
        disparity, valid = _downsample_disparity(gt, k)
        h, w = disparity.shape
        if (w, h) != (round(full_w / k), round(full_h / k)):
            raise ValueError(f"Aloe: the {k}x{k} block grid {w}x{h} is not the rounded 1/{k} size of {full_w}x{full_h}")
        # INTER_AREA at an integer factor is the block mean: image and ground truth share the k x k blocks.
        left, right = (
            np.asarray(cv2.resize(a[: h * k, : w * k], (w, h), interpolation=cv2.INTER_AREA)) for a in (left, right)
        )
    for array in (left, right, disparity, valid):
        array.setflags(write=False)
    return left, right, disparity, valid


def load_aloe(scale: float = 0.5) -> StereoSample:
    """The Aloe pair as a [`StereoSample`][kstereo.types.StereoSample], at full size, half size or a third.

    At ``scale = 1 / k`` (``k = 2`` or ``3``) the full-size pair is cut into ``k x k`` blocks, the right
    column and bottom rows that do not fill a block dropped, so the reduced size ``(W // k, H // k)``
    equals ``(round(W * scale), round(H * scale))``: 641 x 555 at 0.5, 427 x 370 at 1/3 (one column of
    the 1282 dropped). Each image pixel is its block's mean (``cv2.INTER_AREA``) and each disparity its
    block's mean divided by ``k`` where the whole block is known and spans at most 1 full-size pixel,
    else unknown: depth edges are unknown, not blended. At full size the ground truth is the file's,
    valid where it is nonzero.

    Args:
        scale: ``1.0``, ``0.5`` (the default) or ``1/3``.

    Returns:
        A sample with ``left``/``right`` float32 ``(3, h, w)`` RGB in ``[0, 1]``, ``disparity``
        ``(1, h, w)`` (0 where unknown), ``valid``, ``nonocc`` all true (no occlusion mask ships), and
        ``meta = {"dataset": "middlebury2006", "scene": "Aloe", "ndisp": ceil(212 * scale), "split": "train"}``:
        ``ndisp`` is the largest full-size ground-truth disparity (211 px) plus one, scaled
        (212, 106, 71). The scale is not in ``meta``, whose keys are `data_loaders.META_KEYS` for every
        loader (so that datasets collate together); `AloeDataset` holds it as ``scale``.

    Raises:
        ValueError: for any other scale (the message names the accepted ones and the one given).

    Shape:
        - left, right: $(3, h, w)$: ``(3, 1110, 1282)``, ``(3, 555, 641)`` or ``(3, 370, 427)``.
        - disparity, valid, nonocc: $(1, h, w)$.

    Examples:
        >>> s = load_aloe()
        >>> s.left.shape, s.meta["ndisp"], round(float(s.valid.float().mean()), 3)
        (torch.Size([3, 555, 641]), 106, 0.944)
        >>> load_aloe(1 / 3).disparity.shape
        torch.Size([1, 370, 427])
    """
    accepted, k = _check_scale(scale)
    left, right, disparity, valid = _load_arrays(k)

    def image(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(a.transpose(2, 0, 1).copy())

    meta = {
        "dataset": "middlebury2006",
        "scene": "Aloe",
        "ndisp": math.ceil(_FULL_NDISP * accepted - 1e-9),
        "split": "train",
    }
    return make_sample(image(left), image(right), meta, disparity.copy(), valid.copy())


class AloeDataset(EmbeddedPairDataset):
    """A one-sample dataset holding the embedded Aloe validation pair (see `load_aloe`).

    Args:
        scale: ``1.0``, ``0.5`` (the default, 641 x 555) or ``1/3``.
        transform: optional callable applied to the sample.

    Raises:
        ValueError: for a scale other than those three.

    Examples:
        >>> ds = AloeDataset()
        >>> len(ds), ds[0].meta["scene"], ds
        (1, 'Aloe', AloeDataset(scale=0.5, frames=1))
    """

    def __init__(self, scale: float = 0.5, transform: Transform | None = None) -> None:
        super().__init__(transform)
        self.scale, _ = _check_scale(scale)

    def _load(self) -> StereoSample:
        return load_aloe(self.scale)

    def __repr__(self) -> str:
        scale = "1/3" if self.scale == 1 / 3 else f"{self.scale}"
        return f"AloeDataset(scale={scale}, frames=1)"
