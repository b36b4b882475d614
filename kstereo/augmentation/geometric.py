"""Geometric stereo augmentations: scale, crop, flips and the right-image perturbation.

Every transform moves every key of the sample consistently, so that the right image warped by the
transformed disparity still reproduces the left image on valid, non-occluded pixels.

Convention:
    - Disparity is positive, left view: ``left(y, x)`` shows the point ``right(y, x - d)``.
    - Resizing maps pixel centres as ``x' = (x + 0.5) * f_x - 0.5`` (``align_corners=False``, the
      convention of OpenCV's ``INTER_LINEAR`` and ``torch.nn.functional.interpolate``). The factor
      actually applied is the ratio of the sizes, $f_x = W' / W$, and disparities are
      multiplied by it. Images are resampled bilinearly (no antialiasing, as OpenCV and
      RAFT-Stereo), masks with nearest neighbour (``nearest-exact``).
    - Dense disparity (``sparse=False``): normalised bilinear interpolation over the valid pixels
      only; an output pixel is valid when at least 99.9 % of its bilinear weight falls on valid
      input pixels. Sparse disparity (``sparse=True``, KITTI): every valid pixel is moved to
      ``round(x'), round(y')`` and keeps its value times $f_x$ exactly; nothing is
      interpolated, and where several land on one pixel the last in raster order wins
      (RAFT-Stereo's ``resize_sparse_flow_map``, except that it maps ``x * f`` without the half-pixel
      shift and drops row and column 0); the masks of a moved point (``nonocc``, ``obj_map``) move with it.
    - Crops are integer and exact. A left pixel whose match ``x - d`` leaves the cropped right
      image is no longer non-occluded (``nonocc`` false).
    - Horizontal flip mirrors both views **and swaps them**: the new left is the mirrored old right
      and its disparity is the mirrored ``extras["disparity_right"]`` (required); the old left view's
      ground truth becomes the right view's (``valid_right`` and ``nonocc_right`` are added when
      absent), so flipping twice is the identity. Vertical flip
      mirrors both views; disparities keep their values.
    - The right-image perturbation (vertical shift, rotation, scale) moves the right image and the
      right-view extras only; ``disparity``, ``valid`` and ``nonocc`` stay the ground truth of the
      unperturbed left view.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from kornia.geometry.transform import get_rotation_matrix2d, hflip, resize, vflip, warp_affine
from torch import Tensor

from kstereo.augmentation.base import StereoAugmentationBase, randint, select_samples, uniform
from kstereo.types import StereoSample

__all__ = [
    "RandomCrop",
    "RandomHorizontalFlip",
    "RandomRightPerturbation",
    "RandomScale",
    "RandomVerticalFlip",
    "crop_stereo",
    "hflip_stereo",
    "perturb_right",
    "resize_disparity",
    "resize_mask",
    "resize_stereo",
    "right_view_nonocc",
    "vflip_stereo",
]

#: Fraction of the bilinear weight that must fall on valid pixels for a resized dense disparity to be valid.
_DENSE_VALID_WEIGHT = 0.999
#: Core fields and their right-view counterparts in ``extras``.
_CORE_RIGHT = {"disparity": "disparity_right", "valid": "valid_right", "nonocc": "nonocc_right"}


def _coord_dtype(t: Tensor) -> torch.dtype:
    return torch.float32 if t.device.type == "mps" else torch.float64


def resize_mask(mask: Tensor, size: tuple[int, int]) -> Tensor:
    """Resize a mask (or any map) with nearest-neighbour interpolation, keeping its dtype.

    Args:
        mask: bool, integer or float maps.
        size: output ``(height, width)``.

    Returns:
        The resized maps, same dtype.

    Shape:
        - mask: $(B, K, H, W)$; output $(B, K, H', W')$.

    Examples:
        >>> resize_mask(torch.tensor([[[[True, False]]]]), (1, 4)).tolist()
        [[[[True, True, False, False]]]]
    """
    size = (int(size[0]), int(size[1]))
    if tuple(mask.shape[-2:]) == size:
        return mask
    work = mask if mask.is_floating_point() else mask.to(torch.float32)
    out = resize(work, size, interpolation="nearest-exact")
    if mask.dtype == torch.bool:
        return out > 0.5
    return out if mask.is_floating_point() else out.round().to(mask.dtype)


def _scatter_sparse(disparity: Tensor, valid: Tensor, size: tuple[int, int]) -> tuple[Tensor, Tensor, Tensor]:
    # Also returns, per output pixel, the flat index of the input pixel that landed there (-1: none).
    b, _, h, w = disparity.shape
    h2, w2 = size
    fx, fy = w2 / w, h2 / h
    bi, _, yi, xi = valid.nonzero(as_tuple=True)
    ct = _coord_dtype(disparity)
    x2 = torch.round((xi.to(ct) + 0.5) * fx - 0.5).long()
    y2 = torch.round((yi.to(ct) + 0.5) * fy - 0.5).long()
    keep = (x2 >= 0) & (x2 < w2) & (y2 >= 0) & (y2 < h2)
    src = ((bi * h + yi) * w + xi)[keep]
    tgt = ((bi * h2 + y2) * w2 + x2)[keep]
    winner = torch.full((b * h2 * w2,), -1, dtype=torch.long, device=disparity.device)
    winner = winner.scatter_reduce(0, tgt, src, reduce="amax")
    has = winner >= 0
    values = disparity.reshape(-1)[winner.clamp_min(0)] * fx
    out = torch.where(has, values, torch.zeros_like(values))
    return out.view(b, 1, h2, w2), has.view(b, 1, h2, w2), winner


def _follow_scatter(mask: Tensor, winner: Tensor | None, size: tuple[int, int]) -> Tensor:
    """Resample a map the way `_scatter_sparse` moved the valid pixels.

    Where a valid pixel landed, the map's value at that pixel's source; elsewhere nearest neighbour
    (everywhere when ``winner`` is ``None``: dense ground truth, nothing was scattered).
    """
    if winner is None:
        return resize_mask(mask, size)
    b, k = mask.shape[:2]
    h2, w2 = size
    near = resize_mask(mask, size)
    flat = mask.transpose(0, 1).reshape(k, -1)
    moved = flat[:, winner.clamp_min(0)].view(k, b, h2, w2).transpose(0, 1)
    return torch.where((winner >= 0).view(b, 1, h2, w2), moved, near)


def _resize_disparity(
    disparity: Tensor, valid: Tensor, size: tuple[int, int], sparse: bool
) -> tuple[Tensor, Tensor, Tensor | None]:
    """`resize_disparity`, plus the scatter sources of the sparse case (``None`` when dense or unchanged)."""
    if disparity.ndim != 4 or disparity.shape[1] != 1 or valid.shape != disparity.shape:
        raise ValueError(
            "resize_disparity: expected disparity and valid of one shape (B, 1, H, W), "
            f"got {tuple(disparity.shape)} and {tuple(valid.shape)}"
        )
    size = (int(size[0]), int(size[1]))
    if tuple(disparity.shape[-2:]) == size:
        return disparity, valid, None
    if sparse:
        return _scatter_sparse(disparity, valid, size)
    fx = size[1] / disparity.shape[-1]
    weight = valid.to(disparity.dtype)
    num = resize(disparity * weight, size, interpolation="bilinear", align_corners=False)
    den = resize(weight, size, interpolation="bilinear", align_corners=False)
    ok = den >= _DENSE_VALID_WEIGHT
    out = torch.where(ok, num / den.clamp_min(_DENSE_VALID_WEIGHT) * fx, torch.zeros_like(num))
    return out, ok, None


def resize_disparity(
    disparity: Tensor, valid: Tensor, size: tuple[int, int], *, sparse: bool = False
) -> tuple[Tensor, Tensor]:
    """Resize a left-view disparity map and its validity, scaling the values by ``W' / W``.

    Args:
        disparity: disparities in pixels (``0`` where invalid).
        valid: bool validity of ``disparity``.
        size: output ``(height, width)``.
        sparse: scatter the valid pixels (KITTI-like ground truth) instead of interpolating.

    Returns:
        ``(disparity, valid)`` at the new size; disparity is ``0`` where invalid.

    Raises:
        ValueError: if ``disparity`` and ``valid`` are not ``(B, 1, H, W)`` of one shape.

    Shape:
        - disparity, valid: $(B, 1, H, W)$; outputs $(B, 1, H', W')$.

    Examples:
        >>> d = torch.tensor([[[[4.0, 0.0, 0.0, 8.0]]]])
        >>> out, ok = resize_disparity(d, d > 0, (1, 2), sparse=True)
        >>> out.tolist(), ok.tolist()
        ([[[[2.0, 4.0]]]], [[[[True, True]]]])
    """
    out, ok, _ = _resize_disparity(disparity, valid, size, sparse)
    return out, ok


def _right_valid(sample: StereoSample) -> Tensor:
    extras = sample.extras
    if "valid_right" in extras:
        return extras["valid_right"]
    d = extras["disparity_right"]
    return torch.isfinite(d) & (d > 0)


def resize_stereo(sample: StereoSample, size: tuple[int, int], *, sparse: bool = False) -> StereoSample:
    """Resize every key of a batched stereo sample to ``size``.

    Images bilinear, disparities with `resize_disparity` (values times ``W' / W``), masks and
    unknown extras with `resize_mask`. ``extras["disparity_right"]`` is resized as a
    disparity with ``extras["valid_right"]`` (default: ``disparity_right > 0``). With ``sparse=True``
    the masks follow the scattered ground truth: at an output pixel that received a valid point,
    ``nonocc`` and the left-view extras (e.g. ``obj_map``) take that point's own values
    (``nonocc_right`` those of the right-view point), and nearest neighbour elsewhere.

    Args:
        sample: a batched sample.
        size: output ``(height, width)``.
        sparse: treat the ground truth as sparse (scatter, never interpolate).

    Returns:
        The resized sample; the same object when ``size`` is its size.

    Examples:
        >>> s = StereoSample.create(torch.rand(1, 3, 4, 8), torch.rand(1, 3, 4, 8), torch.full((1, 1, 4, 8), 2.0))
        >>> out = resize_stereo(s, (8, 12))
        >>> out.left.shape, out.disparity[0, 0, 3, 5].item()
        (torch.Size([1, 3, 8, 12]), 3.0)
    """
    size = (int(size[0]), int(size[1]))
    if tuple(sample.left.shape[-2:]) == size:
        return sample

    def image(x: Tensor) -> Tensor:
        return resize(x, size, interpolation="bilinear", align_corners=False)

    # Sparse ground truth is scattered, and the masks of a moved point move with it (the region a point
    # counts in, "noc" or a KITTI obj_map label, stays its own); `winner` is None when dense.
    disparity, valid, winner = _resize_disparity(sample.disparity, sample.valid, size, sparse)
    nonocc = _follow_scatter(sample.nonocc, winner, size)
    extras: dict[str, Tensor] = {}
    winner_right = None
    if "disparity_right" in sample.extras:
        d_r, v_r, winner_right = _resize_disparity(sample.extras["disparity_right"], _right_valid(sample), size, sparse)
        extras["disparity_right"] = d_r
        if "valid_right" in sample.extras:
            extras["valid_right"] = v_r
    for key, value in sample.extras.items():
        if key in extras:
            continue
        if key == "nonocc_right":
            extras[key] = _follow_scatter(value, winner_right, size)
        elif key.endswith("_right"):
            extras[key] = resize_mask(value, size)
        else:
            extras[key] = _follow_scatter(value, winner, size)
    return sample._replace(
        left=image(sample.left),
        right=image(sample.right),
        disparity=disparity,
        valid=valid,
        nonocc=nonocc,
        extras={k: extras[k] for k in sample.extras},
    )


def _gather_window(x: Tensor, top: Tensor, left: Tensor, size: tuple[int, int]) -> Tensor:
    b = x.shape[0]
    rows = top.view(b, 1) + torch.arange(size[0], device=x.device)
    cols = left.view(b, 1) + torch.arange(size[1], device=x.device)
    batch = torch.arange(b, device=x.device).view(b, 1, 1)
    out = x.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]
    return out.permute(0, 3, 1, 2).contiguous()


def crop_stereo(
    sample: StereoSample,
    top: Tensor,
    left: Tensor,
    size: tuple[int, int],
    *,
    right_top: Tensor | None = None,
) -> StereoSample:
    """Crop a batched stereo sample at integer offsets, per sample (exact, no interpolation).

    Both views are cropped at the same columns, so disparities keep their values. The right view
    and the right-view extras may be cropped at other rows (``right_top``: RAFT-Stereo's
    "y-jitter", a vertical misalignment of the right image); the left-view ground truth stays that
    of the unperturbed left view. Left pixels whose match ``x - d`` falls left of the crop lose
    ``nonocc``; right pixels whose match ``x + d_right`` falls right of it lose ``nonocc_right``.

    Args:
        sample: a batched sample.
        top: first row of the crop per sample, ``(B,)`` integers.
        left: first column per sample, ``(B,)``.
        size: crop ``(height, width)``.
        right_top: first row of the right view's crop per sample; default ``top``.

    Returns:
        The cropped sample.

    Raises:
        ValueError: if a crop window leaves the image.

    Examples:
        >>> s = StereoSample.create(torch.arange(24.0).view(1, 1, 4, 6), torch.zeros(1, 1, 4, 6))
        >>> crop_stereo(s, torch.tensor([1]), torch.tensor([2]), (2, 3)).left[0, 0].tolist()
        [[8.0, 9.0, 10.0], [14.0, 15.0, 16.0]]
    """
    h, w = sample.left.shape[-2:]
    size = (int(size[0]), int(size[1]))
    device = sample.left.device
    top, left = top.to(device=device, dtype=torch.long), left.to(device=device, dtype=torch.long)
    rtop = top if right_top is None else right_top.to(device=device, dtype=torch.long)
    for name, rows in (("top", top), ("right_top", rtop)):
        if bool(((rows < 0) | (rows + size[0] > h)).any()) or bool(((left < 0) | (left + size[1] > w)).any()):
            raise ValueError(
                f"crop_stereo: a {size[0]}x{size[1]} crop at rows {rows.tolist()} ({name}) and columns "
                f"{left.tolist()} leaves the {h}x{w} image"
            )

    def lcrop(x: Tensor) -> Tensor:
        return _gather_window(x, top, left, size)

    def rcrop(x: Tensor) -> Tensor:
        return _gather_window(x, rtop, left, size)

    disparity, valid = lcrop(sample.disparity), lcrop(sample.valid)
    xs = torch.arange(size[1], device=device, dtype=disparity.dtype).view(1, 1, 1, -1)
    nonocc = lcrop(sample.nonocc) & ~(valid & (xs - disparity < 0))
    extras = {k: rcrop(v) if k.endswith("_right") else lcrop(v) for k, v in sample.extras.items()}
    if "nonocc_right" in extras and "disparity_right" in extras:
        d_r = extras["disparity_right"]
        v_r = extras["valid_right"] if "valid_right" in extras else torch.isfinite(d_r) & (d_r > 0)
        extras["nonocc_right"] = extras["nonocc_right"] & ~(v_r & (xs + d_r > size[1] - 1))
    return sample._replace(
        left=lcrop(sample.left),
        right=rcrop(sample.right),
        disparity=disparity,
        valid=valid,
        nonocc=nonocc,
        extras=extras,
    )


def right_view_nonocc(
    disparity_right: Tensor, valid_right: Tensor, disparity: Tensor, valid: Tensor, tolerance: float = 1.0
) -> Tensor:
    """Non-occlusion of the right view from a left-right consistency check of the two ground truths.

    A right pixel ``(y, x)`` is visible in the left view when its match ``x + d_right`` is inside
    the image, both disparities are valid there and they agree within ``tolerance`` pixels.

    Args:
        disparity_right: right-view disparity.
        valid_right: its validity.
        disparity: left-view disparity.
        valid: its validity.
        tolerance: largest disagreement in pixels.

    Returns:
        Bool mask of the right pixels visible in both views.

    Shape:
        - all inputs and the output: $(B, 1, H, W)$.

    Examples:
        >>> d = torch.tensor([[[[0.0, 1.0, 1.0, 1.0]]]])
        >>> d_r = torch.tensor([[[[1.0, 1.0, 1.0, 1.0]]]])
        >>> right_view_nonocc(d_r, d_r > 0, d, d > 0).tolist()
        [[[[True, True, True, False]]]]
    """
    w = disparity.shape[-1]
    xs = torch.arange(w, device=disparity.device, dtype=disparity.dtype).view(1, 1, 1, -1)
    match = torch.round(xs + disparity_right)
    inside = (match >= 0) & (match <= w - 1)
    idx = match.clamp(0, w - 1).long()
    d_at = torch.gather(disparity, 3, idx)
    ok_at = torch.gather(valid, 3, idx)
    return valid_right & inside & ok_at & ((d_at - disparity_right).abs() <= tolerance)


def _flip_pairs(sample: StereoSample) -> dict[str, str]:
    """Map each extras key to the key it becomes after a swap of the views (or raise)."""
    keys = set(sample.extras)
    if "disparity_right" not in keys:
        raise ValueError(
            "hflip_stereo: a horizontal flip swaps the views and needs the right-view disparity: expected "
            f"extras['disparity_right'], got extras keys {sorted(keys)}; use a vertical flip or drop the flip"
        )
    pairs: dict[str, str] = {}
    unpaired: list[str] = []
    for key in sorted(keys):
        if key.endswith("_right"):
            base = key[: -len("_right")]
            if base in _CORE_RIGHT:
                continue
            if base in keys:
                pairs[key], pairs[base] = base, key
            else:
                unpaired.append(key)
        elif f"{key}_right" not in keys:
            unpaired.append(key)
    if unpaired:
        raise ValueError(
            "hflip_stereo: after the swap of the views these extras would describe the wrong view: "
            f"{unpaired}; provide both '<key>' (left view) and '<key>_right' (right view), or drop them"
        )
    return pairs


def _with_right_view_masks(sample: StereoSample) -> StereoSample:
    """Add the right view's ``valid_right`` and ``nonocc_right`` to a sample with ``disparity_right``.

    A missing ``valid_right`` is ``isfinite(disparity_right) & (disparity_right > 0)``, a missing
    ``nonocc_right`` the left-right consistency check `right_view_nonocc`; present keys are kept.
    """
    ex = sample.extras
    if "valid_right" in ex and "nonocc_right" in ex:
        return sample
    valid_right = _right_valid(sample)
    extras = {**ex, "valid_right": valid_right}
    if "nonocc_right" not in ex:
        extras["nonocc_right"] = right_view_nonocc(ex["disparity_right"], valid_right, sample.disparity, sample.valid)
    return sample._replace(extras=extras)


def hflip_stereo(sample: StereoSample) -> StereoSample:
    """Mirror a batched stereo sample horizontally and swap its views.

    The new left image is the mirrored old right image, its disparity the mirrored
    ``extras["disparity_right"]``, its validity the mirrored ``extras["valid_right"]`` (default
    ``disparity_right > 0``) and its ``nonocc`` the mirrored ``extras["nonocc_right"]`` (default
    the left-right consistency check `right_view_nonocc`); the old left view's ``disparity``,
    ``valid`` and ``nonocc`` become the new ``disparity_right``, ``valid_right`` and
    ``nonocc_right``. ``valid_right`` and ``nonocc_right`` are therefore **added** to the extras
    when the sample lacks them, so that nothing of the left view's ground truth is lost and flipping
    twice gives every field back exactly. Every other extras key needs its partner: ``k`` (left
    view) and ``k_right`` (right view) are swapped and mirrored.

    Args:
        sample: a batched sample with ``extras["disparity_right"]``.

    Returns:
        The flipped sample; its extras are the sample's plus ``valid_right`` and ``nonocc_right``.

    Raises:
        ValueError: if ``disparity_right`` is missing or an extras key has no partner in the other view.

    Examples:
        >>> left, right = torch.rand(1, 3, 2, 4), torch.rand(1, 3, 2, 4)
        >>> d, d_r = torch.full((1, 1, 2, 4), 1.0), torch.full((1, 1, 2, 4), 2.0)
        >>> s = StereoSample.create(left, right, d, extras={"disparity_right": d_r})
        >>> out = hflip_stereo(s)
        >>> bool((out.left == right.flip(-1)).all()), out.disparity[0, 0, 0, 0].item()
        (True, 2.0)
        >>> sorted(out.extras)
        ['disparity_right', 'nonocc_right', 'valid_right']
    """
    pairs = _flip_pairs(sample)
    sample = _with_right_view_masks(sample)
    ex = sample.extras
    extras: dict[str, Tensor] = {key: hflip(ex[pairs[key]]) for key in ex if key in pairs}
    extras["disparity_right"] = hflip(sample.disparity)
    extras["valid_right"] = hflip(sample.valid)
    extras["nonocc_right"] = hflip(sample.nonocc)
    return sample._replace(
        left=hflip(sample.right),
        right=hflip(sample.left),
        disparity=hflip(ex["disparity_right"]),
        valid=hflip(ex["valid_right"]),
        nonocc=hflip(ex["nonocc_right"]),
        extras={k: extras[k] for k in ex},
    )


def vflip_stereo(sample: StereoSample) -> StereoSample:
    """Mirror every key of a batched stereo sample vertically (disparity values unchanged).

    Examples:
        >>> s = StereoSample.create(torch.arange(4.0).view(1, 1, 2, 2), torch.zeros(1, 1, 2, 2))
        >>> vflip_stereo(s).left[0, 0].tolist()
        [[2.0, 3.0], [0.0, 1.0]]
    """
    return sample._replace(
        left=vflip(sample.left),
        right=vflip(sample.right),
        disparity=vflip(sample.disparity),
        valid=vflip(sample.valid),
        nonocc=vflip(sample.nonocc),
        extras={k: vflip(v) for k, v in sample.extras.items()},
    )


def _shift_rows(x: Tensor, shift: Tensor, outside: str) -> Tensor:
    """``out[..., y, :] = x[..., y - shift, :]`` per sample; rows from outside follow ``outside``.

    ``outside`` is ``"border"`` (replicate), ``"zeros"`` or ``"reflection"`` (about the border rows).
    """
    h = x.shape[-2]
    rows = torch.arange(h, device=x.device).view(1, h) - shift.view(-1, 1).to(x.device)
    inside = (rows >= 0) & (rows < h)
    if outside == "reflection" and h > 1:
        period = 2 * (h - 1)
        rows = rows.remainder(period)
        rows = torch.where(rows > h - 1, period - rows, rows)
    idx = rows.clamp(0, h - 1)
    out = torch.gather(x, 2, idx[:, None, :, None].expand(-1, x.shape[1], -1, x.shape[3]))
    if outside == "zeros":
        out = torch.where(inside[:, None, :, None], out, torch.zeros_like(out))
    return out


def _warp(x: Tensor, matrix: Tensor, mode: str, padding_mode: str) -> Tensor:
    work = x if x.is_floating_point() else x.to(torch.float32)
    out = warp_affine(work, matrix.to(work), (x.shape[-2], x.shape[-1]), mode=mode, padding_mode=padding_mode)
    if x.dtype == torch.bool:
        return out > 0.5
    return out if x.is_floating_point() else out.round().to(x.dtype)


def perturb_right(
    sample: StereoSample,
    shift: Tensor,
    angle: Tensor | None = None,
    scale: Tensor | None = None,
    *,
    padding_mode: str = "border",
) -> StereoSample:
    """Perturb the right view of a batched sample: vertical shift, rotation and scale.

    The right image (bilinear) and the right-view extras (nearest, zero outside) move by
    ``dst = s R(a) (src - c) + c + (0, shift)`` about the image centre ``c``, with kornia's
    `warp_affine`; the integer part of the shift is applied
    exactly by moving rows, so a purely integer shift is exact. A positive shift moves the
    content down; a positive angle turns it counter-clockwise on screen (kornia's convention).
    The left view and its ground truth are unchanged: the disparity stays that of the unperturbed
    left view, which is what simulates an imperfect rectification.

    Args:
        sample: a batched sample.
        shift: vertical shift in pixels per sample, ``(B,)``.
        angle: rotation in degrees per sample, ``(B,)``; default 0.
        scale: scale factor per sample, ``(B,)``; default 1.
        padding_mode: how the right image is filled where it has no data: ``"border"``
            (replicate), ``"zeros"`` or ``"reflection"``.

    Returns:
        The sample with the right view perturbed.

    Raises:
        ValueError: for an unknown ``padding_mode``.

    Examples:
        >>> s = StereoSample.create(torch.rand(1, 3, 4, 4), torch.arange(16.0).view(1, 1, 4, 4).expand(1, 3, 4, 4))
        >>> perturb_right(s, torch.tensor([1.0])).right[0, 0, :, 0].tolist()
        [0.0, 0.0, 4.0, 8.0]
    """
    if padding_mode not in ("border", "zeros", "reflection"):
        raise ValueError(f"perturb_right: padding_mode must be 'border', 'zeros' or 'reflection', got {padding_mode!r}")
    right = sample.right
    b, _, h, w = right.shape
    device = right.device
    shift = shift.to(device=device, dtype=torch.float64 if device.type != "mps" else torch.float32)
    angle = torch.zeros(b, device=device) if angle is None else angle.to(device)
    scale = torch.ones(b, device=device) if scale is None else scale.to(device)
    whole = torch.round(shift)
    frac = (shift - whole).to(right.dtype)
    extras = dict(sample.extras)
    right_keys = [k for k in extras if k.endswith("_right")]
    warped = ((frac != 0) | (angle != 0) | (scale != 1)).nonzero().squeeze(1)
    if warped.numel() > 0:
        centre = torch.tensor([[(w - 1) / 2.0, (h - 1) / 2.0]], device=device, dtype=right.dtype)
        n = warped.numel()
        matrix = get_rotation_matrix2d(
            centre.expand(n, 2), angle[warped].to(right.dtype), scale[warped].to(right.dtype).view(n, 1).expand(n, 2)
        )
        matrix = matrix.clone()
        matrix[:, 1, 2] = matrix[:, 1, 2] + frac[warped]
        right = right.index_copy(0, warped, _warp(right[warped], matrix, "bilinear", padding_mode))
        for key in right_keys:
            value = extras[key]
            extras[key] = value.index_copy(0, warped, _warp(value[warped], matrix, "nearest", "zeros"))
    whole = whole.long()
    if bool((whole != 0).any()):
        right = _shift_rows(right, whole, padding_mode)
        for key in right_keys:
            extras[key] = _shift_rows(extras[key], whole, "zeros")
    return sample._replace(right=right, extras=extras)


class RandomScale(StereoAugmentationBase):
    """Random rescaling by $2^{U(s_0, s_1)}$ with an independent stretch per axis (RAFT-Stereo).

    Per call: $s = 2^{U(s_0, s_1)}$; with probability ``stretch_p`` each axis is further
    multiplied by its own $2^{U(-m, m)}$ (``m = max_stretch``); each factor is then raised to
    at least ``max(min_size[0] / H, min_size[1] / W)`` (RAFT-Stereo: the crop size plus 8 px dense,
    plus 1 px sparse) so that a later crop fits. The output size is ``round(H f_y), round(W f_x)``
    and the factor applied is the ratio of sizes (see the module's ``Convention``).

    A batch has one image size, so **one draw is shared by the whole batch** (gate included);
    ``same_on_batch`` is always true here. When the gate (``p``) skips the rescaling, images smaller
    than ``min_size`` are still enlarged to it (RAFT-Stereo would leave them too small for the crop).

    Args:
        scale_range: range of the log2 scale (the paper and RAFT-Stereo: ``(-0.2, 0.4)``).
        max_stretch: largest log2 stretch per axis (RAFT-Stereo dense: 0.2; ``0`` for none).
        stretch_p: probability of stretching (RAFT-Stereo dense: 0.8).
        min_size: smallest output ``(height, width)`` the factors are clipped to; ``None`` for no clip.
        sparse: the ground truth is sparse (scatter it, never interpolate).
        p: probability of rescaling at all (RAFT-Stereo: 1.0 dense, 0.8 sparse).

    Raises:
        ValueError: for an empty range or a negative stretch.

    Shape:
        - Input: images $(B, C, H, W)$ or $(C, H, W)$.
        - Output: $(B, C, H', W')$.

    Examples:
        >>> aug = RandomScale(scale_range=(1.0, 1.0), max_stretch=0.0)
        >>> s = StereoSample.create(torch.rand(3, 8, 10), torch.rand(3, 8, 10), torch.full((1, 8, 10), 3.0))
        >>> out = aug(s)
        >>> out.left.shape, out.disparity.max().item()
        (torch.Size([3, 16, 20]), 6.0)
    """

    def __init__(
        self,
        scale_range: Sequence[float] = (-0.2, 0.4),
        max_stretch: float = 0.2,
        stretch_p: float = 0.8,
        min_size: Sequence[int] | None = None,
        sparse: bool = False,
        p: float = 1.0,
    ) -> None:
        super().__init__(p=p, same_on_batch=True)
        lo, hi = (float(v) for v in scale_range)
        if lo > hi:
            raise ValueError(
                f"RandomScale: expected scale_range (low, high) with low <= high, got {tuple(scale_range)}"
            )
        if max_stretch < 0:
            raise ValueError(f"RandomScale: expected max_stretch >= 0, got {max_stretch}")
        if not 0.0 <= stretch_p <= 1.0:
            raise ValueError(f"RandomScale: expected stretch_p in [0, 1], got {stretch_p}")
        self.scale_range = (lo, hi)
        self.max_stretch = float(max_stretch)
        self.stretch_p = float(stretch_p)
        self.min_size = None if min_size is None else (int(min_size[0]), int(min_size[1]))
        self.sparse = bool(sparse)

    def extra_repr(self) -> str:
        """Show the configuration."""
        return (
            f"scale_range={self.scale_range}, max_stretch={self.max_stretch}, stretch_p={self.stretch_p}, "
            f"min_size={self.min_size}, sparse={self.sparse}, p={self.p}"
        )

    def sample_parameters(
        self, n: int, height: int, width: int, generator: torch.Generator | None
    ) -> dict[str, Tensor]:
        """Draw ``scale`` ``(n, 2)`` as ``(f_y, f_x)`` and the output ``size`` ``(n, 2)``."""
        base = 2.0 ** uniform(n, *self.scale_range, generator).double()
        stretch = torch.rand(n, generator=generator) < self.stretch_p
        sy = 2.0 ** uniform(n, -self.max_stretch, self.max_stretch, generator).double()
        sx = 2.0 ** uniform(n, -self.max_stretch, self.max_stretch, generator).double()
        fy = base * torch.where(stretch, sy, torch.ones_like(sy))
        fx = base * torch.where(stretch, sx, torch.ones_like(sx))
        if self.min_size is not None:
            low = max(self.min_size[0] / height, self.min_size[1] / width)
            fy, fx = fy.clamp_min(low), fx.clamp_min(low)
        size = torch.stack([torch.round(height * fy), torch.round(width * fx)], -1).long()
        return {"scale": torch.stack([fy, fx], -1), "size": size}

    def forward_parameters(
        self, batch_shape: tuple[int, ...] | torch.Size, generator: torch.Generator | None = None
    ) -> dict[str, Tensor]:
        """Draw one parameter set and repeat it over the batch (see the class docstring)."""
        params = super().forward_parameters(batch_shape, generator)
        h, w = int(batch_shape[-2]), int(batch_shape[-1])
        low = 1.0 if self.min_size is None else max(1.0, self.min_size[0] / h, self.min_size[1] / w)
        keep = torch.tensor([round(h * low), round(w * low)]).expand_as(params["size"])
        params["size"] = torch.where(params["batch_prob"][:, None], params["size"], keep)
        params["scale"] = torch.where(
            params["batch_prob"][:, None], params["scale"], torch.full_like(params["scale"], low)
        )
        return params

    def apply_transform(self, sample: StereoSample, params: dict[str, Tensor]) -> StereoSample:
        """Resize the batch to ``params["size"]`` (one size per batch)."""
        size = params["size"]
        if bool((size != size[:1]).any()):
            raise ValueError(f"RandomScale: a batch has one image size, but params['size'] differs: {size.tolist()}")
        if bool((size <= 0).any()):
            raise ValueError(f"RandomScale: expected a positive output size, got {size[0].tolist()}")
        return resize_stereo(sample, (int(size[0, 0]), int(size[0, 1])), sparse=self.sparse)


class RandomCrop(StereoAugmentationBase):
    """Random integer crop to a fixed size, with RAFT-Stereo's margins and y-jitter.

    The first row is drawn uniformly from ``[-top, H - h + bottom]`` and the first column from
    ``[-left, W - w + right]`` (``margins = (top, bottom, left, right)``, inclusive), then clipped
    into the image: a margin makes crops at that border more likely (RAFT-Stereo's sparse
    augmentor uses ``(0, 20, 50, 50)``). With ``y_jitter = j > 0`` the first row is kept in
    ``[j, H - h - j]`` and the right view is cropped ``U{-j, ..., j}`` rows away, a vertical
    misalignment of the right image cut from real pixels (RAFT-Stereo's ``yjitter``, ``j = 2``);
    the left ground truth is unchanged. The crop is exact (see `crop_stereo`).

    Args:
        size: crop ``(height, width)`` (the paper: ``(320, 736)``).
        margins: ``(top, bottom, left, right)`` extra offset range in pixels before clipping.
        y_jitter: largest vertical offset of the right view's crop, in pixels.
        same_on_batch: one crop window for the whole batch.

    Raises:
        ValueError: for a non-positive size, negative margins or jitter, or (when called) an image
            smaller than the crop plus ``2 * y_jitter`` rows.

    Shape:
        - Input: images $(B, C, H, W)$ or $(C, H, W)$.
        - Output: $(B, C, h, w)$.

    Examples:
        >>> aug = RandomCrop((4, 6), y_jitter=1)
        >>> s = StereoSample.create(torch.rand(3, 10, 12), torch.rand(3, 10, 12), torch.ones(1, 10, 12))
        >>> aug(s, generator=torch.Generator().manual_seed(0)).left.shape
        torch.Size([3, 4, 6])
    """

    def __init__(
        self,
        size: Sequence[int],
        margins: Sequence[int] = (0, 0, 0, 0),
        y_jitter: int = 0,
        same_on_batch: bool = False,
    ) -> None:
        super().__init__(p=1.0, same_on_batch=same_on_batch)
        self.size = (int(size[0]), int(size[1]))
        if min(self.size) <= 0:
            raise ValueError(f"RandomCrop: expected a positive size (height, width), got {tuple(size)}")
        if len(margins) != 4 or min(int(m) for m in margins) < 0:
            raise ValueError(f"RandomCrop: expected margins (top, bottom, left, right) >= 0, got {tuple(margins)}")
        if int(y_jitter) < 0:
            raise ValueError(f"RandomCrop: expected y_jitter >= 0, got {y_jitter}")
        self.margins = tuple(int(m) for m in margins)
        self.y_jitter = int(y_jitter)

    def extra_repr(self) -> str:
        """Show the configuration."""
        return f"size={self.size}, margins={self.margins}, y_jitter={self.y_jitter}, same_on_batch={self.same_on_batch}"

    def _check_fits(self, height: int, width: int) -> None:
        j = self.y_jitter
        if height < self.size[0] + 2 * j or width < self.size[1]:
            extra = f" plus 2 * y_jitter = {2 * j} rows" if j else ""
            raise ValueError(
                f"RandomCrop: the {height}x{width} images are smaller than the {self.size[0]}x{self.size[1]} "
                f"crop{extra}; scale them up first (e.g. RandomScale(min_size=...))"
            )

    def sample_parameters(
        self, n: int, height: int, width: int, generator: torch.Generator | None
    ) -> dict[str, Tensor]:
        """Draw ``top``, ``left`` and ``right_top`` ``(n,)``."""
        self._check_fits(height, width)
        ch, cw = self.size
        t, bm, lm, rm = self.margins
        j = self.y_jitter
        top = randint(n, -t, height - ch + bm + 1, generator).clamp(j, height - ch - j)
        left = randint(n, -lm, width - cw + rm + 1, generator).clamp(0, width - cw)
        right_top = top + randint(n, -j, j + 1, generator)
        return {"top": top, "left": left, "right_top": right_top}

    def apply_transform(self, sample: StereoSample, params: dict[str, Tensor]) -> StereoSample:
        """Crop every key at the drawn offsets."""
        self._check_fits(*sample.left.shape[-2:])
        return crop_stereo(sample, params["top"], params["left"], self.size, right_top=params["right_top"])


class RandomHorizontalFlip(StereoAugmentationBase):
    """Mirror horizontally **and swap the views** with probability ``p`` (see `hflip_stereo`).

    Needs ``extras["disparity_right"]``; without it every call fails, whatever the draw, with an
    error naming the missing key. Every sample of the output, flipped or not, carries
    ``extras["valid_right"]`` and ``extras["nonocc_right"]`` (added when absent, see `hflip_stereo`),
    so that the keys do not depend on the draw and a second flip restores the sample exactly.

    Args:
        p: probability of flipping a sample (RAFT-Stereo's ``do_flip="h"``: 0.5).
        same_on_batch: one draw for the whole batch.

    Examples:
        >>> d = torch.ones(1, 2, 4)
        >>> s = StereoSample.create(torch.rand(3, 2, 4), torch.rand(3, 2, 4), d, extras={"disparity_right": d})
        >>> out = RandomHorizontalFlip(p=1.0)(s)
        >>> bool((out.left == s.right.flip(-1)).all())
        True
    """

    def __init__(self, p: float = 0.5, same_on_batch: bool = False) -> None:
        super().__init__(p=p, same_on_batch=same_on_batch)

    def apply_transform(self, sample: StereoSample, params: dict[str, Tensor]) -> StereoSample:
        """Flip and swap the samples the gate selects; every sample gains ``valid_right`` and ``nonocc_right``."""
        _flip_pairs(sample)  # the checks first, whatever the draw
        full = _with_right_view_masks(sample)
        return select_samples(params["batch_prob"], hflip_stereo(full), full)


class RandomVerticalFlip(StereoAugmentationBase):
    """Mirror both views and every map vertically with probability ``p`` (see `vflip_stereo`).

    Args:
        p: probability of flipping a sample (RAFT-Stereo's ``do_flip="v"``: 0.1).
        same_on_batch: one draw for the whole batch.

    Examples:
        >>> s = StereoSample.create(torch.rand(3, 2, 4), torch.rand(3, 2, 4))
        >>> bool((RandomVerticalFlip(p=1.0)(s).left == s.left.flip(-2)).all())
        True
    """

    def __init__(self, p: float = 0.5, same_on_batch: bool = False) -> None:
        super().__init__(p=p, same_on_batch=same_on_batch)

    def apply_transform(self, sample: StereoSample, params: dict[str, Tensor]) -> StereoSample:
        """Flip the samples the gate selects."""
        return select_samples(params["batch_prob"], vflip_stereo(sample), sample)


class RandomRightPerturbation(StereoAugmentationBase):
    """Perturb the right image only, to simulate imperfect rectification (see `perturb_right`).

    Per sample: a vertical shift from ``U(-max_shift, max_shift)`` (or, with ``integer_shift``,
    from ``{-m, ..., m}``, ``m = floor(max_shift)``: RAFT-Stereo's y-jitter is ±2 px), a rotation
    from ``U(-max_angle, max_angle)`` degrees and a scale from ``U(1 - max_scale, 1 + max_scale)``
    about the image centre. The disparity stays the ground truth of the unperturbed left view.

    Args:
        max_shift: largest vertical shift in pixels.
        integer_shift: draw whole-pixel shifts (then exact when there is no rotation or scale).
        max_angle: largest rotation in degrees (torchvision's stereo reference: 0.1).
        max_scale: largest relative scale change.
        padding_mode: how the right image is filled where it has no data (``"border"``, ``"zeros"``, ``"reflection"``).
        p: probability of perturbing a sample.
        same_on_batch: one draw for the whole batch.

    Raises:
        ValueError: for negative magnitudes, ``max_scale >= 1`` or an unknown ``padding_mode``.

    Examples:
        >>> aug = RandomRightPerturbation(max_shift=2.0, integer_shift=True, max_angle=0.0, p=1.0)
        >>> s = StereoSample.create(torch.rand(3, 8, 8), torch.rand(3, 8, 8), torch.ones(1, 8, 8))
        >>> out = aug(s, generator=torch.Generator().manual_seed(3))
        >>> bool((out.left == s.left).all()), bool((out.disparity == s.disparity).all())
        (True, True)
    """

    def __init__(
        self,
        max_shift: float = 2.0,
        integer_shift: bool = False,
        max_angle: float = 0.1,
        max_scale: float = 0.0,
        padding_mode: str = "border",
        p: float = 0.5,
        same_on_batch: bool = False,
    ) -> None:
        super().__init__(p=p, same_on_batch=same_on_batch)
        if max_shift < 0 or max_angle < 0 or not 0 <= max_scale < 1:
            raise ValueError(
                "RandomRightPerturbation: expected max_shift >= 0, max_angle >= 0 and 0 <= max_scale < 1, "
                f"got {max_shift}, {max_angle}, {max_scale}"
            )
        if padding_mode not in ("border", "zeros", "reflection"):
            raise ValueError(
                f"RandomRightPerturbation: padding_mode must be 'border', 'zeros' or 'reflection', got {padding_mode!r}"
            )
        self.max_shift = float(max_shift)
        self.integer_shift = bool(integer_shift)
        self.max_angle = float(max_angle)
        self.max_scale = float(max_scale)
        self.padding_mode = padding_mode

    def extra_repr(self) -> str:
        """Show the magnitudes."""
        return (
            f"max_shift={self.max_shift}, integer_shift={self.integer_shift}, max_angle={self.max_angle}, "
            f"max_scale={self.max_scale}, padding_mode={self.padding_mode!r}, {super().extra_repr()}"
        )

    def sample_parameters(
        self, n: int, height: int, width: int, generator: torch.Generator | None
    ) -> dict[str, Tensor]:
        """Draw ``shift``, ``angle`` and ``scale`` ``(n,)``."""
        if self.integer_shift:
            m = int(self.max_shift)
            shift = randint(n, -m, m + 1, generator).to(torch.float32)
        else:
            shift = uniform(n, -self.max_shift, self.max_shift, generator)
        angle = uniform(n, -self.max_angle, self.max_angle, generator)
        scale = uniform(n, 1.0 - self.max_scale, 1.0 + self.max_scale, generator)
        return {"shift": shift, "angle": angle, "scale": scale}

    def apply_transform(self, sample: StereoSample, params: dict[str, Tensor]) -> StereoSample:
        """Perturb the right view of the samples the gate selects."""
        gate = params["batch_prob"]
        shift = torch.where(gate, params["shift"], torch.zeros_like(params["shift"]))
        angle = torch.where(gate, params["angle"], torch.zeros_like(params["angle"]))
        scale = torch.where(gate, params["scale"], torch.ones_like(params["scale"]))
        return perturb_right(sample, shift, angle, scale, padding_mode=self.padding_mode)
