"""Classical baselines: OpenCV's semi-global block matching (StereoSGBM), and rules that fill invalid pixels.

The default `SGBMParams` are those of OpenCV's ``stereo_match`` sample with a 5x5 block and
64 disparities on colour input (``P1 = 8 * 3 * 5**2``, ``P2 = 32 * 3 * 5**2``, ``preFilterCap 63``,
``uniquenessRatio 10``, ``speckleWindowSize 100``, ``speckleRange 32``, ``disp12MaxDiff 1``,
``MODE_SGBM_3WAY``). On the embedded Motorcycle pair (500x741), RGB input, invalid pixels filled
with the ``"left"`` rule, they give EPE 1.5545 px, bad-1 12.02 %, bad-2 9.85 %, bad-3 8.94 %, with
12.63 % of the ground-truth pixels (13.28 % of all pixels) left invalid by OpenCV: the reference
figures of the project's performance notes (EPE 1.56, 12.0 %, 9.85 %, 8.94 %, 12.6 %). Grayscale
input instead gives EPE 1.89 px and bad-2 10.7 %; filling the invalid pixels with 0 instead of a
neighbour gives EPE 3.4 px (the leftmost ``numDisparities`` columns have no match at all).

Convention:
    - Images are float ``(B, 3, H, W)`` in ``[0, 1]``; they are converted to 8 bits as
      ``round(255 * clip(x, 0, 1))`` in RGB order (OpenCV sums its matching cost over the channels, so
      the channel order does not change the result). ``grayscale=True`` converts with
      ``COLOR_RGB2GRAY`` first.
    - OpenCV returns fixed-point disparities (``16 * d``) and marks unmatched pixels with
      ``16 * (minDisparity - 1)``; a pixel is *invalid* when its value is below ``16 * minDisparity``.
    - Fill rules, per image row: ``"left"``: an invalid pixel takes the nearest valid value to its
      left, and pixels with none (the left border) the nearest valid value to their right;
      ``"background"``: the KITTI devkit's ``interpolateBackground`` (a hole between two valid
      pixels takes the smaller of the two, border holes the nearest valid value, then columns are
      extended up and down); ``"none"``: invalid pixels stay 0. Pixels of an image row without a
      single valid pixel (and not reached by the column pass) become 0.
    - Search range: 64 disparities is OpenCV's sample, not a fair range for Middlebury (``ndisp`` up
      to 800 at full size) or KITTI. The benchmark's SGBM (`benchmark.methods.DataRangeSGBMMethod`,
      what ``make_method("sgbm", protocol=...)`` builds) takes it from the data instead: the frame's
      ``calib.txt`` ``ndisp`` (`frame_ndisp`) for Middlebury and ETH3D, the protocol's maximum (192)
      for KITTI and Scene Flow, rounded up to a multiple of 16 (`round_up_disparities`) and capped at
      what the image width allows (`fit_num_disparities`).
    - Overrides: `parse_sgbm_overrides` reads ``key=value`` words (``kstereo bench --sgbm
      num_disparities=256 block_size=7``); names are `SGBMParams` fields (OpenCV's camelCase names are
      accepted too). A new ``block_size`` or ``grayscale`` without explicit ``p1``/``p2`` recomputes
      them as OpenCV's sample does, ``P1 = 8 * cn * block_size**2``, ``P2 = 32 * cn * block_size**2``
      (``cn`` 3 for RGB, 1 for gray).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from kstereo.checks import check_stereo_pair

__all__ = [
    "DEFAULT_TTA_STEPS",
    "FILL_RULES",
    "SGBM_PARAMETERS",
    "SGBMParams",
    "create_sgbm",
    "fill_invalid",
    "fit_num_disparities",
    "frame_ndisp",
    "parse_sgbm_overrides",
    "round_up_disparities",
    "sgbm_confidence",
    "sgbm_disparity",
    "sgbm_params",
    "sgbm_proxy",
]

#: The default steps of test-time adaptation (``kstereo bench --adapt``, ``kstereo predict --adapt``,
#: ``python -m benchmark.reproduction measure --adapt``): about 5 minutes on Motorcycle (quarter size,
#: 500x741) on a 2-core CPU (2.4 s a step at 224x448 crops and 8 iterations, plus the SGBM proxy and the
#: prediction).
DEFAULT_TTA_STEPS = 100

#: Names of the rules of `fill_invalid`.
FILL_RULES: tuple[str, ...] = ("left", "background", "none")

_MODES = {"sgbm": "STEREO_SGBM_MODE_SGBM", "hh": "STEREO_SGBM_MODE_HH", "sgbm_3way": "STEREO_SGBM_MODE_SGBM_3WAY"}
_MODES["hh4"] = "STEREO_SGBM_MODE_HH4"


@dataclass(frozen=True)
class SGBMParams:
    """Parameters of ``cv2.StereoSGBM`` plus the input conversion and the fill rule.

    Attributes:
        min_disparity: smallest disparity searched.
        num_disparities: size of the search range (a multiple of 16).
        block_size: matched block size (odd).
        p1: penalty for a disparity change of 1 between neighbours.
        p2: penalty for larger changes.
        disp12_max_diff: left-right consistency tolerance (px; negative disables it).
        pre_filter_cap: clip of the prefiltered image.
        uniqueness_ratio: margin (percent) by which the best cost must win.
        speckle_window_size: largest speckle region removed (0 disables the filter).
        speckle_range: largest disparity variation within a connected region (px).
        mode: ``"sgbm"``, ``"hh"``, ``"sgbm_3way"`` or ``"hh4"``.
        grayscale: convert the images to gray before matching.
        fill: how invalid pixels are filled, one of `FILL_RULES`.

    Examples:
        >>> SGBMParams().num_disparities, SGBMParams(fill="none").fill
        (64, 'none')
    """

    min_disparity: int = 0
    num_disparities: int = 64
    block_size: int = 5
    p1: int = 600
    p2: int = 2400
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 32
    mode: str = "sgbm_3way"
    grayscale: bool = False
    fill: str = "left"

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(
                f"SGBMParams: num_disparities must be a positive multiple of 16, got {self.num_disparities}"
            )
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"SGBMParams: block_size must be a positive odd number, got {self.block_size}")
        if self.mode not in _MODES:
            raise ValueError(f"SGBMParams: mode must be one of {', '.join(map(repr, _MODES))}, got {self.mode!r}")
        if self.fill not in FILL_RULES:
            raise ValueError(f"SGBMParams: fill must be one of {', '.join(map(repr, FILL_RULES))}, got {self.fill!r}")

    def to_dict(self) -> dict[str, Any]:
        """The parameters as plain values (for reports)."""
        return asdict(self)


#: The names `parse_sgbm_overrides` accepts: the fields of `SGBMParams`.
SGBM_PARAMETERS: tuple[str, ...] = tuple(f.name for f in fields(SGBMParams))
_TYPES: dict[str, type] = {"mode": str, "fill": str, "grayscale": bool}
_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def _key(name: str) -> str:
    return name.replace("_", "").replace("-", "").lower()


def parse_sgbm_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Parse ``key=value`` words into `SGBMParams` overrides.

    Names are `SGBMParams` fields, compared without case, ``_`` and ``-`` (so OpenCV's
    ``numDisparities``, ``blockSize``, ``P1`` work too). Values are integers, ``true``/``false`` for
    ``grayscale``, words for ``mode`` and ``fill``. ``num_disparities=auto`` keeps the range from the
    data (no override).

    Args:
        items: the words, e.g. ``["num_disparities=128", "block_size=7"]``.

    Returns:
        ``{field: value}`` (validated by building `SGBMParams` from them).

    Raises:
        ValueError: for a word without ``=``, an unknown name (the message lists the parameters), a
            value of the wrong type, or parameters OpenCV would refuse.

    Examples:
        >>> parse_sgbm_overrides(["numDisparities=128", "block_size=7", "grayscale=true"])
        {'num_disparities': 128, 'block_size': 7, 'grayscale': True}
        >>> parse_sgbm_overrides(["blocksize=4"])
        Traceback (most recent call last):
        ...
        ValueError: --sgbm block_size=4: SGBMParams: block_size must be a positive odd number, got 4
    """
    by_key = {_key(n): n for n in SGBM_PARAMETERS}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--sgbm {item!r}: expected key=value, e.g. num_disparities=128")
        name = by_key.get(_key(key.strip()))
        if name is None:
            raise ValueError(
                f"--sgbm {item!r}: unknown SGBM parameter {key.strip()!r}; parameters: {', '.join(SGBM_PARAMETERS)}"
            )
        value = raw.strip()
        if name == "num_disparities" and value.lower() in ("auto", "data"):
            out.pop(name, None)
            continue
        kind = _TYPES.get(name, int)
        if kind is bool:
            if value.lower() not in _TRUE + _FALSE:
                raise ValueError(f"--sgbm {name}={value}: expected true or false")
            out[name] = value.lower() in _TRUE
        elif kind is int:
            try:
                out[name] = int(value)
            except ValueError:
                raise ValueError(f"--sgbm {name}={value}: expected an integer") from None
        else:
            out[name] = value
        try:
            SGBMParams(**out)
        except ValueError as err:
            raise ValueError(f"--sgbm {name}={value}: {err}") from None
    return out


def sgbm_params(overrides: Mapping[str, Any] | None = None, base: SGBMParams | None = None) -> SGBMParams:
    """`SGBMParams` with ``overrides``; a new block size or colour mode rescales unset ``p1``/``p2``.

    As OpenCV's ``stereo_match`` sample: ``P1 = 8 * cn * block_size**2`` and
    ``P2 = 32 * cn * block_size**2``, with ``cn`` 3 (RGB) or 1 (``grayscale``), whenever
    ``block_size`` or ``grayscale`` is overridden and ``p1``/``p2`` are not.

    Examples:
        >>> p = sgbm_params({"block_size": 3})
        >>> p.block_size, p.p1, p.p2
        (3, 216, 864)
        >>> sgbm_params({"block_size": 3, "p1": 100}).p1, sgbm_params().p1
        (100, 600)
    """
    base = base or SGBMParams()
    changes = dict(overrides or {})
    if ({"block_size", "grayscale"} & set(changes)) and not ({"p1", "p2"} & set(changes)):
        block = changes.get("block_size", base.block_size)
        channels = 1 if changes.get("grayscale", base.grayscale) else 3
        changes.update(p1=8 * channels * block**2, p2=32 * channels * block**2)
    return replace(base, **changes)


def round_up_disparities(max_disparity: float, multiple: int = 16) -> int:
    """The smallest multiple of ``multiple`` (OpenCV's requirement: 16) covering ``max_disparity`` pixels.

    Examples:
        >>> round_up_disparities(100), round_up_disparities(192), round_up_disparities(1)
        (112, 192, 16)
    """
    return max(multiple, math.ceil(max_disparity / multiple) * multiple)


def frame_ndisp(meta: Mapping[str, Any]) -> int | None:
    """A frame's ``calib.txt`` ``ndisp`` from its ``meta`` (the largest of a batch), ``None`` where unknown.

    ``meta["ndisp"]`` may be a number, a list or tuple of numbers, or a tensor (a batch's meta); a
    missing key, an empty batch or a value of 0 or less (no ``calib.txt``) is unknown.

    Examples:
        >>> frame_ndisp({"ndisp": 140}), frame_ndisp({"ndisp": [68, 140]}), frame_ndisp({"ndisp": torch.tensor([90])})
        (140, 140, 90)
        >>> frame_ndisp({"ndisp": 0}), frame_ndisp({})
        (None, None)
    """
    ndisp = meta.get("ndisp", 0)
    values = ndisp.tolist() if isinstance(ndisp, Tensor) else ndisp
    largest = max(values, default=0) if isinstance(values, list | tuple) else values
    return int(largest) if largest and int(largest) > 0 else None


def fit_num_disparities(num_disparities: int, width: int, params: SGBMParams) -> int:
    """``num_disparities`` capped at the largest multiple of 16 that an image ``width`` px wide allows.

    OpenCV needs ``width >= min_disparity + num_disparities + block_size``.

    Raises:
        ValueError: if not even 16 disparities fit.

    Examples:
        >>> fit_num_disparities(192, 96, SGBMParams()), fit_num_disparities(64, 1242, SGBMParams())
        (80, 64)
    """
    room = (width - params.min_disparity - params.block_size) // 16 * 16
    if room < 16:
        raise ValueError(
            f"SGBM: an image {width} px wide leaves no room for 16 disparities "
            f"(minDisparity {params.min_disparity}, blockSize {params.block_size})"
        )
    return min(num_disparities, room)


def create_sgbm(params: SGBMParams) -> Any:
    """Build the ``cv2.StereoSGBM`` matcher for ``params``.

    Args:
        params: the parameters.

    Returns:
        A ``cv2.StereoSGBM`` instance.

    Examples:
        >>> create_sgbm(SGBMParams()).getNumDisparities()
        64
    """
    import cv2

    return cv2.StereoSGBM_create(  # type: ignore[attr-defined]
        minDisparity=params.min_disparity,
        numDisparities=params.num_disparities,
        blockSize=params.block_size,
        P1=params.p1,
        P2=params.p2,
        disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap,
        uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window_size,
        speckleRange=params.speckle_range,
        mode=getattr(cv2, _MODES[params.mode]),
    )


def _to_uint8(x: Tensor, grayscale: bool) -> list[np.ndarray]:
    import cv2

    u8 = (x.detach().clamp(0, 1) * 255).round().to("cpu", torch.uint8).permute(0, 2, 3, 1).numpy()
    if grayscale:
        return [cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY) for im in u8]
    return [np.ascontiguousarray(im) for im in u8]


def _nearest_valid(disparity: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Per row, the nearest valid value at or left of each pixel, and whether one exists."""
    w = disparity.shape[-1]
    cols = torch.arange(w, device=disparity.device).expand_as(disparity)
    idx = torch.where(valid, cols, torch.full_like(cols, -1)).cummax(dim=-1).values
    has = idx >= 0
    return torch.gather(disparity, -1, idx.clamp(min=0)), has


def fill_invalid(disparity: Tensor, invalid: Tensor, rule: str = "left") -> Tensor:
    """Fill the invalid pixels of disparity maps, row by row (see the module's Convention).

    Args:
        disparity: disparity maps.
        invalid: bool mask of the pixels to fill.
        rule: ``"left"``, ``"background"`` (KITTI devkit) or ``"none"`` (set them to 0).

    Returns:
        The filled maps (valid pixels unchanged).

    Raises:
        ValueError: for an unknown rule or mismatched shapes.

    Shape:
        - disparity, invalid: $(*, H, W)$

    Examples:
        >>> d = torch.tensor([[0.0, 5.0, 0.0, 0.0, 3.0, 0.0]])
        >>> bad = d == 0
        >>> fill_invalid(d, bad, "left")
        tensor([[5., 5., 5., 5., 3., 3.]])
        >>> fill_invalid(d, bad, "background")
        tensor([[5., 5., 3., 3., 3., 3.]])
    """
    if rule not in FILL_RULES:
        raise ValueError(f"fill rule must be one of {', '.join(map(repr, FILL_RULES))}, got {rule!r}")
    if invalid.shape != disparity.shape or invalid.dtype != torch.bool:
        raise ValueError(
            f"fill_invalid: expected a bool mask of shape {tuple(disparity.shape)}, "
            f"got {invalid.dtype} {tuple(invalid.shape)}"
        )
    valid = ~invalid
    zero = torch.zeros_like(disparity)
    if rule == "none":
        return torch.where(valid, disparity, zero)
    left, has_left = _nearest_valid(disparity, valid)
    right, has_right = _nearest_valid(disparity.flip(-1), valid.flip(-1))
    right, has_right = right.flip(-1), has_right.flip(-1)
    if rule == "left":
        filled = torch.where(has_left, left, torch.where(has_right, right, zero))
        return torch.where(valid, disparity, filled)
    # KITTI devkit interpolateBackground: rows, then columns
    inner = torch.minimum(left, right)
    row = torch.where(has_left & has_right, inner, torch.where(has_left, left, torch.where(has_right, right, zero)))
    row = torch.where(valid, disparity, row)
    row_valid = valid | has_left | has_right
    up, has_up = _nearest_valid(row.transpose(-1, -2), row_valid.transpose(-1, -2))
    down, has_down = _nearest_valid(row.transpose(-1, -2).flip(-1), row_valid.transpose(-1, -2).flip(-1))
    up, has_up = up.transpose(-1, -2), has_up.transpose(-1, -2)
    down, has_down = down.flip(-1).transpose(-1, -2), has_down.flip(-1).transpose(-1, -2)
    # only the rows above the first / below the last valid row are extended (the devkit leaves inner rows)
    column = torch.where(~has_up & has_down, down, torch.where(has_up & ~has_down, up, zero))
    return torch.where(row_valid, row, column)


def sgbm_disparity(left: Tensor, right: Tensor, params: SGBMParams | None = None) -> tuple[Tensor, Tensor]:
    """Run OpenCV's StereoSGBM on a batch of pairs and fill its invalid pixels.

    Args:
        left: left images, float in ``[0, 1]``.
        right: right images.
        params: matcher parameters, conversion and fill rule (default `SGBMParams`).

    Returns:
        ``(disparity, invalid)``: the filled float32 disparity on the device of ``left``, and the
        bool mask of the pixels OpenCV left invalid (before filling).

    Raises:
        TypeError: for non-float images.
        ValueError: for mismatched or wrongly shaped images, or images narrower than
            ``min_disparity + num_disparities + block_size``.

    Shape:
        - left, right: $(B, 3, H, W)$ (or $(B, 1, H, W)$)
        - Output: two $(B, 1, H, W)$ tensors

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> right = torch.rand(1, 3, 32, 96, generator=g)
        >>> left = torch.roll(right, shifts=4, dims=-1)  # everything 4 px to the right: disparity 4
        >>> disp, invalid = sgbm_disparity(left, right)
        >>> round(disp[0, 0, 8:24, 70:90].median().item(), 2)
        4.0
    """
    import cv2  # noqa: F401  (fail early with the import error)

    params = params or SGBMParams()
    left, right = check_stereo_pair(left, right)
    need = params.min_disparity + params.num_disparities + params.block_size
    if left.shape[-1] < need:
        raise ValueError(
            f"sgbm_disparity: images {left.shape[-1]} px wide are too narrow for minDisparity + numDisparities + "
            f"blockSize = {need} px (OpenCV fails below that); lower num_disparities"
        )
    matcher = create_sgbm(params)
    lefts = _to_uint8(left, params.grayscale)
    rights = _to_uint8(right, params.grayscale)
    raw = np.stack([matcher.compute(a, b) for a, b in zip(lefts, rights, strict=True)])
    raw_t = torch.from_numpy(raw.astype(np.int32))[:, None]
    invalid = raw_t < 16 * params.min_disparity
    disparity = raw_t.to(torch.float32) / 16.0
    disparity = fill_invalid(disparity, invalid, params.fill)
    return disparity.to(left.device), invalid.to(left.device)


def sgbm_confidence(
    left: Tensor, right: Tensor, params: SGBMParams | None = None, scale: float = 1.0
) -> tuple[Tensor, Tensor, Tensor]:
    """SGBM's disparity with a confidence in ``[0, 1]`` (higher is more likely correct, `kstereo.confidence`).

    The confidence is 0 where SGBM itself gave no value (its uniqueness test, its own left-right check
    ``disp12MaxDiff`` and the speckle filter mark those pixels invalid), and elsewhere
    `kstereo.confidence.left_right_confidence` against the right-view disparity that SGBM finds on the
    flipped, swapped pair (`kstereo.confidence.right_disparity_from_flipped`; that pair is padded on the
    left by the search range, edge replication, so that SGBM's invalid band falls into the padding),
    whose invalid pixels fail the check. SGBM runs twice.

    Args:
        left: left images, float in ``[0, 1]``.
        right: right images.
        params: matcher parameters, conversion and fill rule (default `SGBMParams`).
        scale: the left-right disagreement, pixels, at which the confidence is ``exp(-1)``.

    Returns:
        ``(disparity, invalid, confidence)``: what `sgbm_disparity` returns, and the confidence.

    Shape:
        - left, right: $(B, 3, H, W)$ (or $(B, 1, H, W)$)
        - Output: three $(B, 1, H, W)$ tensors

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> right = torch.rand(1, 3, 32, 96, generator=g)
        >>> left = torch.roll(right, shifts=4, dims=-1)
        >>> disp, invalid, conf = sgbm_confidence(left, right)
        >>> bool((conf[invalid] == 0).all()), round(conf[0, 0, 8:24, 70:90].median().item(), 2)
        (True, 1.0)
    """
    import torch.nn.functional as F

    from kstereo.confidence import left_right_confidence, right_disparity_from_flipped

    params = params or SGBMParams()
    disparity, invalid = sgbm_disparity(left, right, params)

    def matcher(a: Tensor, b: Tensor) -> Tensor:
        # SGBM leaves its first minDisparity + numDisparities columns invalid: in the flipped pair they are
        # the right view's last columns, where the left view's pixels land; pad them out of the way
        pad = max(params.min_disparity, 0) + params.num_disparities
        a, b = (F.pad(x, (pad, 0, 0, 0), mode="replicate") for x in (a, b))
        d, bad = sgbm_disparity(a, b, params)
        d, bad = d[..., pad:], bad[..., pad:]
        return torch.where(bad, torch.full_like(d, math.nan), d)  # no value: the check fails there

    right_disparity = right_disparity_from_flipped(matcher, left, right)
    conf = left_right_confidence(disparity, right_disparity, scale)
    return disparity, invalid, torch.where(invalid, torch.zeros_like(conf), conf)


def sgbm_proxy(num_disparities: int | None = None) -> Any:
    """OpenCV's SGBM (the benchmark's parameters, invalid pixels left at 0) as a proxy matcher.

    The matcher of the proxy labels of self-supervised adaptation (`kstereo.training.adapt.UnlabeledPairs`:
    ``kstereo adapt``, ``--adapt`` of ``kstereo bench`` and ``kstereo predict``, and
    ``python -m benchmark.reproduction measure --adapt``).

    Args:
        num_disparities: the search range; ``None``: a quarter of the image width. Rounded up to a
            multiple of 16 and capped so that the image is wide enough for OpenCV.

    Returns:
        ``proxy_fn(left, right) -> (B, 1, H, W)`` disparity, 0 where SGBM found no match (its own
        uniqueness test, ``uniquenessRatio 10``, and left-right check, ``disp12MaxDiff 1``, included).
        ``proxy_fn`` raises ``ValueError`` for images too narrow for 16 disparities.

    Shape:
        - left, right: $(B, 3, H, W)$ (or $(B, 1, H, W)$)
        - Output: $(B, 1, H, W)$

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> right = torch.rand(1, 3, 32, 96, generator=g)
        >>> left = torch.roll(right, shifts=4, dims=-1)
        >>> d = sgbm_proxy()(left, right)
        >>> d.shape, round(d[0, 0, 8:24, 70:90].median().item(), 2), bool((d[..., :16] == 0).all())
        (torch.Size([1, 1, 32, 96]), 4.0, True)
    """
    base = SGBMParams(fill="none")

    def proxy_fn(left: Any, right: Any) -> Any:
        width = int(left.shape[-1])
        wanted = num_disparities if num_disparities else max(16, width // 4)
        limit = width - base.min_disparity - base.block_size
        num = min(16 * math.ceil(wanted / 16), 16 * (limit // 16))
        if num < 16:
            raise ValueError(f"the images are {width} px wide: too narrow for an SGBM proxy (need at least 32 px)")
        return sgbm_disparity(left, right, replace(base, num_disparities=num))[0]

    return proxy_fn
