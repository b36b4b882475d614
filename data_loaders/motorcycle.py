"""The Middlebury 2014 "Motorcycle" pair embedded in scikit-image (quarter size, no download).

``skimage.data.stereo_motorcycle()`` returns the left and right images (500 x 741, uint8 RGB) and
the left ground truth, downsampled by 4 from the full-size ``Motorcycle-perfect`` dataset; unknown
disparities are non-finite (the scikit-image docs say NaN; the file holds ``inf``) and never valid.
scikit-image documents the quarter-size focal length (994.978 px), principal point (311.193,
254.877) px, ``doffs`` (31.086 px) and baseline (193.001 mm), but not ``ndisp``: the official
full-size ``calib.txt`` has ``ndisp=270`` (width 2964, height 2000), so the quarter-size bound is
``ceil(270 / 4) = 68`` (`MOTORCYCLE_CALIB`, the full calibration scaled by 1/4). There is no
occlusion mask (``nonocc`` all true) and no right-view ground truth.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from data_loaders._base import EmbeddedPairDataset, make_sample
from data_loaders.formats import MiddleburyCalib
from kstereo.types import StereoSample

__all__ = ["MOTORCYCLE_CALIB", "MOTORCYCLE_FULL_CALIB", "MotorcycleDataset", "load_motorcycle"]

#: The official ``calib.txt`` of Middlebury 2014 ``Motorcycle-perfect`` (full size).
MOTORCYCLE_FULL_CALIB = MiddleburyCalib(
    cam0=((3979.911, 0.0, 1244.772), (0.0, 3979.911, 1019.507), (0.0, 0.0, 1.0)),
    cam1=((3979.911, 0.0, 1369.115), (0.0, 3979.911, 1019.507), (0.0, 0.0, 1.0)),
    doffs=124.343,
    baseline=193.001,
    width=2964,
    height=2000,
    ndisp=270,
    isint=0,
    vmin=23.0,
    vmax=245.0,
    dyavg=0.0,
    dymax=0.0,
)
#: The calibration of the quarter-size pair scikit-image ships (``ndisp = 68``, 741 x 500).
MOTORCYCLE_CALIB = MOTORCYCLE_FULL_CALIB.scaled(0.25)


@functools.cache
def _load_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import skimage.data

    left, right, disp = skimage.data.stereo_motorcycle()
    return left, right, disp


def load_motorcycle() -> StereoSample:
    """The Motorcycle pair as a [`StereoSample`][kstereo.types.StereoSample].

    Returns:
        A sample with ``left``/``right`` float32 ``(3, 500, 741)`` in ``[0, 1]``, ``disparity``
        ``(1, 500, 741)`` (0 where unknown), ``valid`` its finite pixels, ``nonocc`` all true, and
        ``meta = {"dataset": "middlebury2014", "scene": "Motorcycle", "ndisp": 68, "split": "train"}``.

    Examples:
        >>> s = load_motorcycle()
        >>> s.left.shape, s.meta["ndisp"], round(float(s.valid.float().mean()), 3)
        (torch.Size([3, 500, 741]), 68, 0.927)
    """
    left, right, disp = _load_arrays()

    def image(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1))).to(torch.float32) / 255.0

    d = np.asarray(disp, dtype=np.float32)
    meta = {"dataset": "middlebury2014", "scene": "Motorcycle", "ndisp": MOTORCYCLE_CALIB.ndisp, "split": "train"}
    return make_sample(image(left), image(right), meta, d)  # valid: the finite pixels


class MotorcycleDataset(EmbeddedPairDataset):
    """A one-sample dataset holding the embedded Motorcycle pair (see `load_motorcycle`).

    Args:
        transform: optional callable applied to the sample.

    Examples:
        >>> ds = MotorcycleDataset()
        >>> len(ds), ds[0].meta["scene"]
        (1, 'Motorcycle')
    """

    def _load(self) -> StereoSample:
        return load_motorcycle()

    def calib(self, index: int = 0) -> MiddleburyCalib:
        """The quarter-size calibration, `MOTORCYCLE_CALIB`."""
        return MOTORCYCLE_CALIB

    def __repr__(self) -> str:
        return "MotorcycleDataset(frames=1)"
