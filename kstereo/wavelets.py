"""Orthonormal 2-D Haar wavelet transform, its exact inverse and the multi-level pyramid.

Wavelet-RAFT splits the left image into a low-frequency part and three high-frequency sub-bands per
level (the paper's section "Frequency Decomposition"). This module is that decomposition: one
level (`haar_dwt2d`, `haar_idwt2d`) and the pyramid that applies it repeatedly to the low band
(`dwt_pyramid`, `idwt_pyramid`), with the modules `HaarDWT2d`, `HaarIDWT2d`,
`DWTPyramid` and `IDWTPyramid`.

Convention:
    For every 2x2 block ``a = x[2i, 2j]``, ``b = x[2i, 2j+1]``, ``c = x[2i+1, 2j]``, ``d = x[2i+1, 2j+1]``:

    - ``LL = (a + b + c + d) / 2`` (PyWavelets ``cA``),
    - ``LH = (a + b - c - d) / 2`` (PyWavelets ``cH``, horizontal edges: a vertical difference),
    - ``HL = (a - b + c - d) / 2`` (PyWavelets ``cV``, vertical edges: a horizontal difference),
    - ``HH = (a - b - c + d) / 2`` (PyWavelets ``cD``, diagonal).

    The transform is orthonormal (factor ``1/2`` per level, energy preserved) and agrees with
    ``pywt.dwt2(x, "haar")``. The block ``[[1, 2], [3, 4]]`` gives ``LL, LH, HL, HH = 5, -2, -1, 0``.

    **Odd sizes.** An odd height (width) is made even by repeating the last row (column) once
    ("replicate" padding, `pad` ``mode="replicate"``). For the two-tap Haar
    filter this equals PyWavelets' mode ``"symmetric"`` (and ``"periodization"``), so the result agrees
    with ``pywt.dwt2(x, "haar", mode="symmetric")`` at every size. A level maps ``(H, W)`` to
    ``(ceil(H / 2), ceil(W / 2))``; `haar_idwt2d` takes the original ``size=(H, W)`` and crops
    the padded row/column away, so that ``haar_idwt2d(*haar_dwt2d(x), size=x.shape[-2:]) == x`` up to
    float rounding at every size. The pyramid recovers every intermediate size from the band shapes
    and needs only the input size.

    **Pyramid order.** `dwt_pyramid` returns the high bands **fine to coarse**:
    ``[(LH_1, HL_1, HH_1), ..., (LH_n, HL_n, HH_n)]`` with level ``i`` at ``1 / 2**i`` of the input
    (``LL^0 = x``, ``LL^i, (LH_i, HL_i, HH_i) = DWT(LL^{i-1})``). PyWavelets' ``wavedec2`` lists them
    coarse to fine: ``wavedec2(x)[1:] == reversed(dwt_pyramid(x)[1])``.

Speed:
    Without autograd (the usual case: the input image does not require grad) a level runs as two
    passes over contiguous memory: first the column pairs of the whole tensor,
    ``s = (a + b) / 2`` / ``d = (a - b) / 2``, as one GEMM with ``[[1, 1], [1, -1]] / 2`` on the CPU
    (float32/float64 at the default matmul precision; two element-wise passes elsewhere); then the
    row pairs of ``s`` and ``d`` together, written straight into one ``(4, B, C, H/2, W/2)`` buffer
    whose slices are the four bands (each band is contiguous). When an input requires grad, or under
    `compile`, the same arithmetic runs as plain differentiable tensor operations; compiled
    (``torch.compile(dwt_pyramid)``), inductor fuses them into one pass per level, the fastest route
    on the CPU (about 1 ms for 1x3x540x960 on two cores, against about 2 ms eager).

    **Memory format.** The fast path keeps the input's layout, as PyTorch's element-wise operations
    do: a ``channels_last`` input (what `IterativeStereoModel` hands to the encoders) is read where
    it lies, without a copy, and its four bands come back ``channels_last``, so that the encoders fed
    with them run in the layout the model chose. Its column pairs lie ``C`` elements apart there, which
    one GEMM cannot read, so the first pass is an element-wise ``a + b`` / ``a - b`` followed by a
    halving in place (scaling by 2 commutes with rounding, barring underflow): the bands are bit for
    bit those of the contiguous path's GEMM (float32/float64 on the CPU), and within one rounding of
    its element-wise fallback elsewhere. Other non-contiguous inputs (e.g. a strided crop) are made
    contiguous first; odd sizes cost one padded copy of that level's input (which keeps the layout).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from kstereo.checks import check_bchw_float
from kstereo.fast_paths import in_place_allowed

__all__ = [
    "DWTPyramid",
    "HaarDWT2d",
    "HaarIDWT2d",
    "HighBands",
    "IDWTPyramid",
    "dwt_pyramid",
    "haar_dwt2d",
    "haar_idwt2d",
    "idwt_pyramid",
]

#: The three high-frequency sub-bands of one level, in the order ``(LH, HL, HH)``.
HighBands = tuple[Tensor, Tensor, Tensor]


# ---------------------------------------------------------------------------------------------------
# input checks (public entry points only)


def _check_input(x: object, name: str) -> Tensor:
    x = check_bchw_float(x, name)
    if x.shape[-2] == 0 or x.shape[-1] == 0:
        raise ValueError(f"{name}: expected a non-empty spatial size, got shape {tuple(x.shape)}")
    return x


def _check_bands(ll: object, highs: object, name: str) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    ll = _check_input(ll, f"{name}: ll")
    if not isinstance(highs, (tuple, list)) or len(highs) != 3:
        got = f"{type(highs).__name__} of length {len(highs)}" if isinstance(highs, (tuple, list)) else type(highs)
        raise ValueError(f"{name}: expected the high bands as a tuple (LH, HL, HH) of 3 tensors, got {got}")
    bands = []
    for band_name, band in zip(("LH", "HL", "HH"), highs, strict=True):
        band = _check_input(band, f"{name}: {band_name}")
        if band.shape != ll.shape:
            raise ValueError(
                f"{name}: expected {band_name} of the same shape as LL {tuple(ll.shape)}, got {tuple(band.shape)}"
            )
        if band.dtype != ll.dtype or band.device != ll.device:
            raise TypeError(
                f"{name}: expected {band_name} with LL's dtype and device ({ll.dtype}, {ll.device}), "
                f"got ({band.dtype}, {band.device})"
            )
        bands.append(band)
    return ll, bands[0], bands[1], bands[2]


def _check_size(size: object, h: int, w: int, name: str) -> tuple[int, int]:
    if size is None:
        return 2 * h, 2 * w
    if not isinstance(size, (tuple, list, torch.Size)) or len(size) != 2:
        raise TypeError(f"{name}: expected size as a pair (H, W) of ints, got {size!r}")
    H, W = int(size[0]), int(size[1])
    if h != (H + 1) // 2 or w != (W + 1) // 2:
        raise ValueError(
            f"{name}: size {(H, W)} does not match bands of spatial size {(h, w)}; "
            f"expected H in {{{2 * h - 1}, {2 * h}}} and W in {{{2 * w - 1}, {2 * w}}}"
        )
    return H, W


def _check_levels(levels: object, name: str) -> int:
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 0:
        raise ValueError(f"{name}: expected levels as an int >= 0, got {levels!r}")
    return levels


# ---------------------------------------------------------------------------------------------------
# kernels (no checks)


def _use_fast_path(*tensors: Tensor) -> bool:
    # The fast path writes into preallocated buffers (``out=``), which autograd and the compiler's
    # graph capture do not follow; both get the equivalent differentiable formulation instead.
    return in_place_allowed(*tensors)


_HALF_BUTTERFLY: dict[tuple[torch.dtype, torch.device], Tensor] = {}


def _exact_fp32_cpu_matmul() -> bool:
    # float32 CPU GEMMs are exact IEEE unless reduced precision (TF32/bf16) was allowed, through the
    # new per-backend setting (first explicit value of mkldnn.matmul, mkldnn, global) or the legacy one.
    mkldnn = torch.backends.mkldnn
    for holder, attr in ((getattr(mkldnn, "matmul", None), "fp32_precision"), (mkldnn, "fp32_precision")):
        value = getattr(holder, attr, None)  # None on older torch without the per-backend API
        if value not in (None, "none"):
            return bool(value == "ieee")
    value = getattr(torch.backends, "fp32_precision", None)
    if value not in (None, "none"):
        return bool(value == "ieee")
    try:
        return torch.get_float32_matmul_precision() == "highest"
    except RuntimeError:  # settings mixed between the two APIs: do not guess
        return False


def _gemm_butterfly(t: Tensor) -> Tensor | None:
    # ``[[1, 1], [1, -1]] / 2`` as a GEMM operand where a GEMM is exact and fast: on the CPU in
    # float64, or float32 at IEEE matmul precision (the products by 1/2 are exact, so every output is
    # the correctly rounded (a +- b) / 2). Elsewhere None: use element-wise passes.
    if t.device.type != "cpu" or t.dtype not in (torch.float32, torch.float64):
        return None
    if t.dtype == torch.float32 and not _exact_fp32_cpu_matmul():
        return None
    key = (t.dtype, t.device)
    m = _HALF_BUTTERFLY.get(key)
    if m is None:
        m = _HALF_BUTTERFLY[key] = torch.tensor([[0.5, 0.5], [0.5, -0.5]], dtype=t.dtype)
    return m


def _butterfly_split(pairs: Tensor, out: Tensor) -> None:
    """``out[0] = (p[:, 0] + p[:, 1]) / 2``, ``out[1] = (p[:, 0] - p[:, 1]) / 2``; pairs ``(N, 2)``, out ``(2, N)``.

    One GEMM (reads the input once, writes both halves) where `_gemm_butterfly` allows it,
    else two element-wise passes. ``out`` must be contiguous.
    """
    m = _gemm_butterfly(pairs)
    if m is not None:
        torch.mm(m, pairs.t(), out=out)
        return
    first, second = pairs[:, 0], pairs[:, 1]
    torch.lerp(first, second, 0.5, out=out[0])
    torch.sub(first, out[0], out=out[1])


def _butterfly_merge(halves: Tensor, out: Tensor) -> None:
    """``out[:, 0] = (h[0] + h[1]) / 2``, ``out[:, 1] = (h[0] - h[1]) / 2``; halves ``(2, N)``, out ``(N, 2)``."""
    m = _gemm_butterfly(halves)
    if m is not None:
        torch.mm(halves.t(), m, out=out)
        return
    first, second = halves[0], halves[1]
    torch.lerp(first, second, 0.5, out=out[:, 0])
    torch.sub(first, out[:, 0], out=out[:, 1])


def _pad_even(x: Tensor) -> Tensor:
    H, W = x.shape[-2:]
    if H % 2 or W % 2:
        x = F.pad(x, (0, W % 2, 0, H % 2), mode="replicate")
    return x


def _is_channels_last(x: Tensor) -> bool:
    # channels_last memory that is not also the plain layout (one channel, or 1x1 images, are both)
    return x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()


def _dwt_channels_last(x: Tensor) -> tuple[Tensor, HighBands]:
    """The fast path on ``channels_last`` memory, ``(B, H, W, C)`` underneath: no copy in, bands out in that layout.

    The column pairs are ``C`` elements apart, so pass 1 is element-wise: ``a + b`` and ``a - b``
    (one rounding each: exactly twice the correctly rounded ``(a +- b) / 2`` of the GEMM), halved in
    place; pass 2 takes the row pairs as the contiguous path does.
    """
    B, C, H, W = x.shape
    h, w = H // 2, W // 2
    cols = x.permute(0, 2, 3, 1).view(B, H, w, 2, C)  # a view: channels_last is (B, H, W, C) in memory
    first, second = cols[:, :, :, 0], cols[:, :, :, 1]
    sd = x.new_empty((2, B, H, w, C))  # sd[0] = s, sd[1] = d, in (B, H, w, C) memory
    torch.add(first, second, out=sd[0])
    torch.sub(first, second, out=sd[1])
    sd.mul_(0.5)
    out = x.new_empty((4, B, h, w, C))
    pairs = out.view(2, 2, B, h, w, C)  # pairs[i, j] is band 2 * i + j of (LL, LH, HL, HH)
    rows = sd.view(2, B, h, 2, w, C)
    top, bottom = rows[:, :, :, 0], rows[:, :, :, 1]
    torch.add(top, bottom, out=pairs[:, 0])
    torch.sub(top, bottom, out=pairs[:, 1])
    bands = out.permute(0, 1, 4, 2, 3)  # (4, B, C, h, w), each band channels_last
    return bands[0], (bands[1], bands[2], bands[3])


def _dwt(x: Tensor) -> tuple[Tensor, HighBands]:
    x = _pad_even(x)
    B, C, H, W = x.shape
    h, w = H // 2, W // 2
    if _use_fast_path(x):
        if _is_channels_last(x):
            return _dwt_channels_last(x)
        x = x.contiguous()
        # Pass 1, column pairs over the whole tensor at once: s = (a + b) / 2 on even rows and
        # (c + d) / 2 on odd rows, d = (a - b) / 2 and (c - d) / 2; sd[0] = s, sd[1] = d.
        sd = x.new_empty((2, B, C, H, w))
        _butterfly_split(x.view(-1, 2), sd.view(2, -1))
        # Pass 2, row pairs of s and d at once: [LL, HL] = top + bottom, [LH, HH] = top - bottom,
        # written into one buffer whose four slices are the bands.
        out = x.new_empty((4, B, C, h, w))
        pairs = out.view(2, 2, B, C, h, w)  # pairs[i, j] is band 2 * i + j of (LL, LH, HL, HH)
        rows = sd.view(2, B, C, h, 2, w)
        top, bottom = rows[:, :, :, :, 0], rows[:, :, :, :, 1]
        torch.add(top, bottom, out=pairs[:, 0])
        torch.sub(top, bottom, out=pairs[:, 1])
        return out[0], (out[1], out[2], out[3])
    v = x.reshape(B, C, H, w, 2)
    s = ((v[..., 0] + v[..., 1]) * 0.5).view(B, C, h, 2, w)
    d = ((v[..., 0] - v[..., 1]) * 0.5).view(B, C, h, 2, w)
    s_top, s_bottom, d_top, d_bottom = s[:, :, :, 0], s[:, :, :, 1], d[:, :, :, 0], d[:, :, :, 1]
    return s_top + s_bottom, (s_top - s_bottom, d_top + d_bottom, d_top - d_bottom)


def _idwt(ll: Tensor, lh: Tensor, hl: Tensor, hh: Tensor, size: tuple[int, int]) -> Tensor:
    B, C, h, w = ll.shape
    H, W = size
    if _use_fast_path(ll, lh, hl, hh):
        # Pass 1, rows: s = a + b (LL + LH on even rows, LL - LH on odd rows) and d = a - b
        # (HL + HH on even rows, HL - HH on odd rows); sd[0] = s, sd[1] = d, rows interleaved.
        sd = ll.new_empty((2, B, C, h, 2, w))
        torch.add(ll, lh, out=sd[0, :, :, :, 0])
        torch.sub(ll, lh, out=sd[0, :, :, :, 1])
        torch.add(hl, hh, out=sd[1, :, :, :, 0])
        torch.sub(hl, hh, out=sd[1, :, :, :, 1])
        # Pass 2, columns: a = (s + d) / 2 and b = (s - d) / 2, interleaved into the output.
        y = ll.new_empty((B, C, 2 * h, 2 * w))
        _butterfly_merge(sd.view(2, -1), y.view(-1, 2))
    else:
        s = torch.stack((ll + lh, ll - lh), dim=3).reshape(B, C, 2 * h, w)
        d = torch.stack((hl + hh, hl - hh), dim=3).reshape(B, C, 2 * h, w)
        y = torch.stack(((s + d) * 0.5, (s - d) * 0.5), dim=-1).reshape(B, C, 2 * h, 2 * w)
    if (2 * h, 2 * w) != (H, W):
        y = y[..., :H, :W]
    return y


def _pyramid(x: Tensor, levels: int) -> tuple[Tensor, list[HighBands]]:
    highs: list[HighBands] = []
    for _ in range(levels):
        x, bands = _dwt(x)
        highs.append(bands)
    return x, highs


def _ipyramid(ll: Tensor, highs: Sequence[Sequence[Tensor]], size: tuple[int, int]) -> Tensor:
    for k in range(len(highs) - 1, -1, -1):
        lh, hl, hh = highs[k]
        target = (size[0], size[1]) if k == 0 else (highs[k - 1][0].shape[-2], highs[k - 1][0].shape[-1])
        ll = _idwt(ll, lh, hl, hh, target)
    return ll


# ---------------------------------------------------------------------------------------------------
# public functions


def haar_dwt2d(x: Tensor) -> tuple[Tensor, HighBands]:
    r"""One level of the orthonormal 2-D Haar transform.

    With ``a, b, c, d`` the top-left, top-right, bottom-left and bottom-right pixels of each 2x2 block:

    $$
    LL = \tfrac{a+b+c+d}{2},\quad LH = \tfrac{a+b-c-d}{2},\quad HL = \tfrac{a-b+c-d}{2},\quad
    HH = \tfrac{a-b-c+d}{2}.
    $$

    Odd heights/widths are padded by repeating the last row/column (PyWavelets mode ``"symmetric"``).

    Args:
        x: input of any batch and channel count, floating point.

    Returns:
        ``(LL, (LH, HL, HH))``, each ``(B, C, ceil(H / 2), ceil(W / 2))``. The four bands of the fast
        (no-grad) path are views into one buffer; each is contiguous (``channels_last`` for a
        ``channels_last`` input).

    Raises:
        TypeError: if ``x`` is not a floating-point tensor.
        ValueError: if ``x`` is not ``(B, C, H, W)`` or is spatially empty.

    Shape:
        - Input: $(B, C, H, W)$
        - Output: four tensors $(B, C, \lceil H/2 \rceil, \lceil W/2 \rceil)$

    Examples:
        >>> x = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])
        >>> ll, (lh, hl, hh) = haar_dwt2d(x)
        >>> ll.item(), lh.item(), hl.item(), hh.item()
        (5.0, -2.0, -1.0, 0.0)
        >>> haar_dwt2d(torch.rand(2, 3, 5, 8))[0].shape
        torch.Size([2, 3, 3, 4])
    """
    return _dwt(_check_input(x, "haar_dwt2d"))


def haar_idwt2d(ll: Tensor, highs: Sequence[Tensor], size: Sequence[int] | None = None) -> Tensor:
    r"""Inverse of `haar_dwt2d`.

    $$
    a = \tfrac{LL+LH+HL+HH}{2},\quad b = \tfrac{LL+LH-HL-HH}{2},\quad c = \tfrac{LL-LH+HL-HH}{2},\quad
    d = \tfrac{LL-LH-HL+HH}{2}.
    $$

    Args:
        ll: low band.
        highs: ``(LH, HL, HH)``, each of ``ll``'s shape, dtype and device.
        size: the spatial size ``(H, W)`` of the signal that was transformed; an odd ``H`` / ``W`` drops
            the last row / column that the forward transform padded. ``None`` means ``(2h, 2w)``.

    Returns:
        The reconstructed signal.

    Raises:
        TypeError: for non-tensors, non-float tensors or mixed dtypes/devices, or a malformed ``size``.
        ValueError: for wrong ranks, bands of different shapes, a wrong number of bands, or a ``size``
            that the bands cannot come from.

    Shape:
        - Input: four tensors $(B, C, h, w)$
        - Output: $(B, C, H, W)$ with $H \in \{2h - 1, 2h\}$, $W \in \{2w - 1, 2w\}$

    Examples:
        >>> x = torch.rand(1, 3, 7, 10, dtype=torch.float64)
        >>> ll, highs = haar_dwt2d(x)
        >>> torch.allclose(haar_idwt2d(ll, highs, size=x.shape[-2:]), x)
        True
    """
    ll, lh, hl, hh = _check_bands(ll, highs, "haar_idwt2d")
    target = _check_size(size, ll.shape[-2], ll.shape[-1], "haar_idwt2d")
    return _idwt(ll, lh, hl, hh, target)


def dwt_pyramid(x: Tensor, levels: int = 3) -> tuple[Tensor, list[HighBands]]:
    r"""Multi-level Haar decomposition: the DWT applied ``levels`` times to the low band.

    ``LL^0 = x`` and ``LL^i, (LH_i, HL_i, HH_i) = DWT(LL^{i-1})`` for ``i = 1..levels``.

    Args:
        x: input of any batch and channel count, floating point.
        levels: number of levels, ``>= 0`` (``0`` returns ``(x, [])``).

    Returns:
        ``(LL_n, [(LH_1, HL_1, HH_1), ..., (LH_n, HL_n, HH_n)])``: the coarsest low band and the high
        bands ordered **fine to coarse** (PyWavelets' ``wavedec2`` is coarse to fine). Level ``i`` has
        spatial size ``ceil(H / 2**i) x ceil(W / 2**i)`` (applied one halving at a time).

    Raises:
        TypeError: if ``x`` is not a floating-point tensor.
        ValueError: if ``x`` is not ``(B, C, H, W)`` or ``levels`` is not an int ``>= 0``.

    Shape:
        - Input: $(B, C, H, W)$
        - Output: $(B, C, H_n, W_n)$ and per level three $(B, C, H_i, W_i)$

    Examples:
        >>> ll, highs = dwt_pyramid(torch.rand(1, 3, 64, 96), levels=3)
        >>> ll.shape, [h[0].shape[-2:] for h in highs]
        (torch.Size([1, 3, 8, 12]), [torch.Size([32, 48]), torch.Size([16, 24]), torch.Size([8, 12])])
    """
    x = _check_input(x, "dwt_pyramid")
    return _pyramid(x, _check_levels(levels, "dwt_pyramid"))


def idwt_pyramid(ll: Tensor, highs: Sequence[Sequence[Tensor]], size: Sequence[int] | None = None) -> Tensor:
    r"""Inverse of `dwt_pyramid`.

    The intermediate sizes follow from the band shapes (level ``i - 1`` has the spatial size of level
    ``i - 1``'s bands); only the finest size is needed, as ``size``.

    Args:
        ll: coarsest low band ``LL_n``.
        highs: high bands fine to coarse, as returned by `dwt_pyramid`; may be empty.
        size: spatial size ``(H, W)`` of the original input; ``None`` means twice the finest bands.

    Returns:
        The reconstructed input.

    Raises:
        TypeError: for non-tensors, non-float tensors or mixed dtypes/devices.
        ValueError: for bands whose shapes do not form a pyramid (each level must halve the previous
            one, rounding up), or a ``size`` that does not fit the finest level.

    Shape:
        - Input: $(B, C, H_n, W_n)$ and per level three $(B, C, H_i, W_i)$
        - Output: $(B, C, H, W)$

    Examples:
        >>> x = torch.rand(2, 3, 45, 61, dtype=torch.float64)
        >>> ll, highs = dwt_pyramid(x, levels=3)
        >>> torch.allclose(idwt_pyramid(ll, highs, size=x.shape[-2:]), x)
        True
    """
    ll = _check_input(ll, "idwt_pyramid: ll")
    if not isinstance(highs, (tuple, list)):
        raise TypeError(f"idwt_pyramid: expected highs as a list of (LH, HL, HH) tuples, got {type(highs).__name__}")
    if len(highs) == 0:
        if size is not None and tuple(int(s) for s in size) != tuple(ll.shape[-2:]):
            raise ValueError(f"idwt_pyramid: with no levels, size must equal ll's size {tuple(ll.shape[-2:])}")
        return ll
    checked: list[HighBands] = []
    for k, bands in enumerate(highs):
        where = f"idwt_pyramid: level {k + 1}"
        if not isinstance(bands, (tuple, list)) or len(bands) != 3:
            _check_bands(ll, bands, where)  # raises the "expected 3 bands" error
        _, lh, hl, hh = _check_bands(_check_input(bands[0], f"{where}: LH"), bands, where)
        if lh.dtype != ll.dtype or lh.device != ll.device:
            raise TypeError(
                f"{where}: expected bands with ll's dtype and device ({ll.dtype}, {ll.device}), "
                f"got ({lh.dtype}, {lh.device})"
            )
        checked.append((lh, hl, hh))
    for k in range(len(checked) - 1):
        fine, coarse = checked[k][0], checked[k + 1][0]
        if fine.shape[:2] != coarse.shape[:2]:
            raise ValueError(
                f"idwt_pyramid: levels {k + 1} and {k + 2} differ in batch/channels: "
                f"{tuple(fine.shape)} and {tuple(coarse.shape)}"
            )
        _check_size(fine.shape[-2:], coarse.shape[-2], coarse.shape[-1], f"idwt_pyramid: levels {k + 1} -> {k + 2}")
    if checked[-1][0].shape != ll.shape:
        raise ValueError(
            f"idwt_pyramid: expected ll of the coarsest bands' shape {tuple(checked[-1][0].shape)}, "
            f"got {tuple(ll.shape)}"
        )
    target = _check_size(size, checked[0][0].shape[-2], checked[0][0].shape[-1], "idwt_pyramid")
    return _ipyramid(ll, checked, target)


# ---------------------------------------------------------------------------------------------------
# modules


class HaarDWT2d(nn.Module):
    r"""Module form of `haar_dwt2d` (no parameters, no buffers).

    Shape:
        - Input: $(B, C, H, W)$
        - Output: ``(LL, (LH, HL, HH))``, each $(B, C, \lceil H/2 \rceil, \lceil W/2 \rceil)$

    Examples:
        >>> ll, (lh, hl, hh) = HaarDWT2d()(torch.rand(1, 3, 8, 8))
        >>> ll.shape
        torch.Size([1, 3, 4, 4])
    """

    def forward(self, x: Tensor) -> tuple[Tensor, HighBands]:
        """Decompose ``x`` into ``(LL, (LH, HL, HH))``."""
        return haar_dwt2d(x)


class HaarIDWT2d(nn.Module):
    r"""Module form of `haar_idwt2d` (no parameters, no buffers).

    Shape:
        - Input: four tensors $(B, C, h, w)$
        - Output: $(B, C, H, W)$, ``size`` or $(2h, 2w)$

    Examples:
        >>> x = torch.rand(1, 3, 9, 8)
        >>> ll, highs = HaarDWT2d()(x)
        >>> HaarIDWT2d()(ll, highs, size=(9, 8)).shape
        torch.Size([1, 3, 9, 8])
    """

    def forward(self, ll: Tensor, highs: Sequence[Tensor], size: Sequence[int] | None = None) -> Tensor:
        """Reconstruct the signal of spatial ``size`` from its bands."""
        return haar_idwt2d(ll, highs, size)


class DWTPyramid(nn.Module):
    r"""Module form of `dwt_pyramid`.

    Args:
        levels: number of DWT levels, ``>= 0``; the paper uses 3.

    Raises:
        ValueError: if ``levels`` is not an int ``>= 0``.

    Shape:
        - Input: $(B, C, H, W)$
        - Output: ``(LL_n, [(LH_1, HL_1, HH_1), ..., (LH_n, HL_n, HH_n)])``, fine to coarse

    Examples:
        >>> ll, highs = DWTPyramid(levels=3)(torch.rand(1, 3, 32, 32))
        >>> ll.shape, len(highs)
        (torch.Size([1, 3, 4, 4]), 3)
    """

    def __init__(self, levels: int = 3) -> None:
        super().__init__()
        self.levels = _check_levels(levels, "DWTPyramid")

    def forward(self, x: Tensor) -> tuple[Tensor, list[HighBands]]:
        """Decompose ``x`` into ``levels`` levels."""
        return dwt_pyramid(x, self.levels)

    def extra_repr(self) -> str:
        """Show the number of levels."""
        return f"levels={self.levels}"


class IDWTPyramid(nn.Module):
    r"""Module form of `idwt_pyramid` (no parameters, no buffers).

    Shape:
        - Input: $(B, C, H_n, W_n)$ and the high bands fine to coarse
        - Output: $(B, C, H, W)$

    Examples:
        >>> x = torch.rand(1, 3, 33, 40)
        >>> ll, highs = DWTPyramid(3)(x)
        >>> IDWTPyramid()(ll, highs, size=(33, 40)).shape
        torch.Size([1, 3, 33, 40])
    """

    def forward(self, ll: Tensor, highs: Sequence[Sequence[Tensor]], size: Sequence[int] | None = None) -> Tensor:
        """Reconstruct the input of spatial ``size`` from its pyramid."""
        return idwt_pyramid(ll, highs, size)
