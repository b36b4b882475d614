r"""High- and low-frequency regions of a disparity map (Canny masks) and the EPE over each.

Frequency masks follow the Wavelet-Stereo paper's appendix "Frequency Convergence Inconsistency
Experiment": OpenCV's Canny detector with thresholds 100/200 on the ground-truth disparity marks
the high-frequency region $M$; its complement is the low-frequency region, and
``EPE_high``/``EPE_low`` are the EPE (`kstereo.metrics.pixel.end_point_error`) over
$M \cap \Omega$ and $\bar M \cap \Omega$, with $\Omega$ the counted pixels of the metrics'
Convention (``valid`` and finite ground truth). See `disparity_to_uint8` for the 8-bit conversion
Canny needs. Canny runs on the CPU (NumPy/OpenCV), so the masks are not differentiable; they come
back on the input's device.

Examples:
    >>> d = torch.zeros(1, 1, 8, 8)
    >>> d[..., 4:] = 50.0  # a step between columns 3 and 4
    >>> high, low = frequency_masks(d)
    >>> int(high.sum()), int(low.sum())
    (8, 56)
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from kstereo.checks import check_float_image
from kstereo.metrics._core import check_mask
from kstereo.metrics.pixel import Reduction, end_point_error

__all__ = ["canny_edge_mask", "disparity_to_uint8", "frequency_epe", "frequency_masks", "image_edge_mask"]


_CONVERSIONS = ("minmax", "clip")


def disparity_to_uint8(disparity: Tensor, valid: Tensor | None = None, conversion: str = "minmax") -> np.ndarray:
    r"""Convert one disparity map to the 8-bit image that OpenCV's Canny needs.

    ``"minmax"`` (default) maps the counted range linearly onto ``0..255``,
    $u = \mathrm{round}(255 (d - d_{min}) / (d_{max} - d_{min}))$ with the extremes taken over
    the counted pixels (a constant map gives zeros), so that the Canny thresholds 100/200 mean the
    same on every dataset whatever its disparity range. ``"clip"`` keeps pixel units,
    $u = \mathrm{round}(\mathrm{clip}(d, 0, 255))$. Pixels that are not counted (``valid`` false
    or non-finite) become 0 in both cases, so a sparse map gets edges along its holes: use the
    image source of `frequency_masks` for sparse ground truth.

    Args:
        disparity: one map.
        valid: bool mask of the same shape, or ``None``.
        conversion: ``"minmax"`` or ``"clip"``.

    Returns:
        A ``uint8`` NumPy array of shape $(H, W)$.

    Raises:
        ValueError: for an unknown conversion or a map that is not $(H, W)$ / $(1, H, W)$.

    Shape:
        - disparity, valid: $(H, W)$ or $(1, H, W)$

    Examples:
        >>> disparity_to_uint8(torch.tensor([[10.0, 20.0, 30.0]]))
        array([[  0, 128, 255]], dtype=uint8)
        >>> disparity_to_uint8(torch.tensor([[10.0, 20.0, 300.0]]), conversion="clip")
        array([[ 10,  20, 255]], dtype=uint8)
    """
    if conversion not in _CONVERSIONS:
        raise ValueError(f"conversion must be one of {', '.join(map(repr, _CONVERSIONS))}, got {conversion!r}")
    d = disparity.detach().to("cpu", torch.float64)
    if d.ndim == 3 and d.shape[0] == 1:
        d = d[0]
    if d.ndim != 2:
        raise ValueError(f"disparity_to_uint8: expected a (H, W) or (1, H, W) map, got {tuple(disparity.shape)}")
    m = torch.isfinite(d)
    if valid is not None:
        m &= valid.detach().to("cpu").reshape(d.shape)
    if conversion == "minmax":
        if m.any():
            lo, hi = d[m].min(), d[m].max()
            scaled = (d - lo) / (hi - lo) * 255.0 if hi > lo else torch.zeros_like(d)
        else:
            scaled = torch.zeros_like(d)
    else:
        scaled = d.clamp(0.0, 255.0)
    u8 = torch.where(m, scaled.round(), torch.zeros_like(d)).clamp(0, 255)
    return u8.numpy().astype(np.uint8)


def _canny(u8: np.ndarray, low: float, high: float) -> np.ndarray:
    import cv2

    return cv2.Canny(u8, float(low), float(high)) > 0


def canny_edge_mask(
    disparity: Tensor,
    valid: Tensor | None = None,
    low_threshold: float = 100.0,
    high_threshold: float = 200.0,
    conversion: str = "minmax",
) -> Tensor:
    """Canny edges of disparity maps (the paper's high-frequency mask $M$).

    Each map is converted to 8 bits with `disparity_to_uint8` and passed to
    ``cv2.Canny(u8, low_threshold, high_threshold)`` (3x3 Sobel aperture, L1 gradient: OpenCV's
    defaults).

    Args:
        disparity: disparity maps.
        valid: bool mask of the counted pixels (used by the conversion), or ``None``.
        low_threshold: Canny's hysteresis low threshold.
        high_threshold: Canny's hysteresis high threshold.
        conversion: ``"minmax"`` or ``"clip"`` (see `disparity_to_uint8`).

    Returns:
        Bool edge masks on the device of ``disparity``.

    Raises:
        TypeError: for a non-float map or non-bool mask.
        ValueError: for wrong shapes or an unknown conversion.

    Shape:
        - disparity, valid: $(B, 1, H, W)$
        - Output: $(B, 1, H, W)$

    Examples:
        >>> d = torch.zeros(1, 1, 8, 8)
        >>> d[..., 4:] = 50.0  # a step between columns 3 and 4
        >>> canny_edge_mask(d)[0, 0, 2].nonzero().flatten().tolist()  # OpenCV marks the lower side
        [3]
    """
    d = check_float_image(disparity, "disparity", channels=(1,))
    if valid is not None:
        check_mask(valid, d)
    edges = [
        _canny(disparity_to_uint8(d[b], None if valid is None else valid[b], conversion), low_threshold, high_threshold)
        for b in range(d.shape[0])
    ]
    return torch.from_numpy(np.stack(edges))[:, None].to(d.device)


def image_edge_mask(image: Tensor, low_threshold: float = 100.0, high_threshold: float = 200.0) -> Tensor:
    """Canny edges of images (the optional image-based high-frequency mask).

    The image is converted to 8 bits as ``round(255 * clip(x, 0, 1))``, RGB to gray with OpenCV's
    ``COLOR_RGB2GRAY`` (0.299 R + 0.587 G + 0.114 B), then ``cv2.Canny``.

    Args:
        image: float images in ``[0, 1]``, RGB or grayscale.
        low_threshold: Canny's hysteresis low threshold.
        high_threshold: Canny's hysteresis high threshold.

    Returns:
        Bool edge masks on the device of ``image``.

    Raises:
        TypeError: for a non-float image.
        ValueError: for a shape other than $(B, 1|3, H, W)$.

    Shape:
        - image: $(B, 3, H, W)$ or $(B, 1, H, W)$
        - Output: $(B, 1, H, W)$

    Examples:
        >>> img = torch.zeros(1, 3, 8, 8)
        >>> img[..., 4:, :] = 1.0  # a horizontal edge between rows 3 and 4
        >>> image_edge_mask(img)[0, 0, :, 2].nonzero().flatten().tolist()
        [3]
    """
    import cv2

    x = check_float_image(image, "image", channels=(1, 3))
    u8 = (x.detach().clamp(0, 1) * 255).round().to("cpu", torch.uint8).permute(0, 2, 3, 1).numpy()
    edges = []
    for b in range(u8.shape[0]):
        gray = cv2.cvtColor(np.ascontiguousarray(u8[b]), cv2.COLOR_RGB2GRAY) if u8.shape[-1] == 3 else u8[b, ..., 0]
        edges.append(_canny(np.ascontiguousarray(gray), low_threshold, high_threshold))
    return torch.from_numpy(np.stack(edges))[:, None].to(x.device)


_SOURCES = ("disparity", "image", "both")


def frequency_masks(
    target: Tensor,
    valid: Tensor | None = None,
    image: Tensor | None = None,
    source: str = "disparity",
    low_threshold: float = 100.0,
    high_threshold: float = 200.0,
    conversion: str = "minmax",
) -> tuple[Tensor, Tensor]:
    """High- and low-frequency pixel masks from Canny edges (the Wavelet-Stereo paper's frequency split).

    The edge map $M$ comes from the ground truth (``source="disparity"``, the paper's choice),
    from the left image (``"image"``) or from their union (``"both"``). The masks are
    $M \\cap \\Omega$ and $\\bar M \\cap \\Omega$ with $\\Omega$ = ``valid`` and finite
    ground truth, so together they partition the counted pixels.

    Args:
        target: ground-truth disparity.
        valid: bool mask of the counted pixels, or ``None``.
        image: the left image, needed for ``"image"`` and ``"both"``.
        source: ``"disparity"``, ``"image"`` or ``"both"``.
        low_threshold: Canny's low threshold.
        high_threshold: Canny's high threshold.
        conversion: disparity-to-8-bit rule, ``"minmax"`` or ``"clip"`` (`disparity_to_uint8`).

    Returns:
        ``(high, low)`` bool masks.

    Raises:
        TypeError: for non-float maps or non-bool masks.
        ValueError: for an unknown source, a missing or mis-sized image, or wrong shapes.

    Shape:
        - target, valid: $(B, 1, H, W)$; image: $(B, 3, H, W)$
        - Output: two $(B, 1, H, W)$ masks

    Examples:
        >>> d = torch.zeros(1, 1, 8, 8)
        >>> d[..., 4:] = 50.0
        >>> high, low = frequency_masks(d)
        >>> int(high.sum()), int(low.sum())
        (8, 56)
    """
    if source not in _SOURCES:
        raise ValueError(f"source must be one of {', '.join(map(repr, _SOURCES))}, got {source!r}")
    t = check_float_image(target, "target", channels=(1,))
    counted = torch.isfinite(t) if valid is None else check_mask(valid, t) & torch.isfinite(t)
    edges = torch.zeros_like(counted)
    if source in ("disparity", "both"):
        edges |= canny_edge_mask(t, counted, low_threshold, high_threshold, conversion)
    if source in ("image", "both"):
        if image is None:
            raise ValueError(f"frequency_masks: source={source!r} needs the left image, got image=None")
        img = check_float_image(image, "image", channels=(1, 3))
        if img.shape[0] != t.shape[0] or img.shape[-2:] != t.shape[-2:]:
            raise ValueError(
                f"frequency_masks: expected an image of batch {t.shape[0]} and size {tuple(t.shape[-2:])}, "
                f"got {tuple(img.shape)}"
            )
        edges |= image_edge_mask(img, low_threshold, high_threshold).to(edges.device)
    return edges & counted, ~edges & counted


def frequency_epe(
    pred: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    image: Tensor | None = None,
    source: str = "disparity",
    reduction: Reduction = "pooled",
    low_threshold: float = 100.0,
    high_threshold: float = 200.0,
    conversion: str = "minmax",
) -> dict[str, Tensor]:
    """``EPE_high`` and ``EPE_low``: the EPE over the high- and low-frequency masks of `frequency_masks`.

    Args:
        pred: predicted disparity.
        target: ground-truth disparity.
        valid: bool mask of the counted pixels, or ``None``.
        image: the left image, for ``source="image"`` or ``"both"``.
        source: where the edges come from: ``"disparity"`` (paper), ``"image"`` or ``"both"``.
        reduction: ``"pooled"``, ``"per_image"`` or ``"image_mean"``.
        low_threshold: Canny's low threshold.
        high_threshold: Canny's high threshold.
        conversion: disparity-to-8-bit rule (`disparity_to_uint8`).

    Returns:
        ``{"epe_high": ..., "epe_low": ...}``.

    Raises:
        TypeError: for non-float maps or non-bool masks.
        ValueError: as `frequency_masks` and `end_point_error`.

    Shape:
        - pred, target, valid: $(B, 1, H, W)$

    Examples:
        >>> d = torch.zeros(1, 1, 8, 8)
        >>> d[..., 4:] = 50.0
        >>> out = frequency_epe(d + 1.0, d)
        >>> out["epe_high"].item(), out["epe_low"].item()
        (1.0, 1.0)
    """
    high, low = frequency_masks(target, valid, image, source, low_threshold, high_threshold, conversion)
    return {
        "epe_high": end_point_error(pred, target, high, reduction),
        "epe_low": end_point_error(pred, target, low, reduction),
    }
