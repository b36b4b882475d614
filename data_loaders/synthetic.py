"""Procedural stereo scenes with exact disparity, validity and occlusion.

A scene is a stack of opaque, textured, planar layers seen by a rectified stereo pair: a slanted
background plane that covers the whole view, and ``num_shapes`` shapes (ellipses, rotated rectangles,
star-shaped polygons), each on its own slanted plane. Everything is defined on continuous
left-view coordinates, so that both views are rendered exactly instead of warped:

Convention:
    - Pixel centres sit at integer coordinates ``x = 0..W-1``, ``y = 0..H-1``.
    - Layer ``k`` has the affine disparity ``d_k(x, y) = a_k x + b_k y + c_k`` over left-view
      coordinates (a plane in 3-D maps to an affine disparity), with ``|a_k| < 1``. Its texture
      ``T_k(u, y)`` is defined for continuous ``u`` by linear interpolation of a texture image with
      one texel per pixel, and its support (the shape) is a region of the ``(u, y)`` plane.
    - **Left view**: pixel ``(x, y)`` shows, among the layers whose support contains ``(x, y)``,
      the one with the largest disparity (the nearest); its colour is ``T_k(x, y)`` and its
      disparity ``d_k(x, y)``.
    - **Right view**: layer ``k`` seen at right pixel ``(x_r, y)`` is its point
      ``u = (x_r + b_k y + c_k) / (1 - a_k)`` (the solution of ``u - d_k(u, y) = x_r``); the
      right pixel shows the nearest such layer whose support contains ``(u, y)``, with colour
      ``T_k(u, y)``. Its right-view disparity ``u - x_r`` is positive:
      ``right(y, x_r) == left(y, x_r + d_R)``. This is forward projection with a z-buffer,
      evaluated exactly per pixel.
    - **Occlusion**: a left pixel is non-occluded when its match ``x - d`` lies in ``[0, W - 1]``
      and no nearer layer covers the continuous right position ``(x - d, y)``.
    - Hence ``right(y, x - d(y, x)) == left(y, x)`` on every non-occluded pixel, up to the error
      of interpolating the right image between pixels (and exactly, when ``subpixel=False`` makes
      every layer fronto-parallel with an integer disparity).

Textures come from value noise summed over several scales and from the photographs bundled with
scikit-image (``skimage.data``: astronaut, brick, camera, chelsea, coffee, coins, grass, gravel,
moon, rocket; no download). Everything is drawn from one ``torch.Generator`` seeded with ``seed``:
the same arguments give the same scene on every run and platform-independent CPU arithmetic.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.utils.data import Dataset

from kstereo.types import StereoSample

__all__ = [
    "SCENE_OPTIONS",
    "SHAPE_KINDS",
    "SKIMAGE_TEXTURES",
    "SyntheticScene",
    "SyntheticStereoDataset",
    "make_scene",
    "render_scene",
    "scene_seed",
]

#: ``skimage.data`` images used as textures (all bundled with scikit-image).
SKIMAGE_TEXTURES: tuple[str, ...] = (
    "astronaut",
    "brick",
    "camera",
    "chelsea",
    "coffee",
    "coins",
    "grass",
    "gravel",
    "moon",
    "rocket",
)
#: Shape kinds of the foreground layers (the background, layer 0, covers everything).
SHAPE_KINDS: tuple[str, ...] = ("ellipse", "rectangle", "polygon")


@dataclass(frozen=True)
class SyntheticScene:
    """A rendered scene: the sample plus what it was made of.

    Attributes:
        sample: the [`StereoSample`][kstereo.types.StereoSample] (``extras``: ``disparity_right``,
            ``valid_right``).
        layers_left: int64 ``(1, H, W)``, index of the layer seen at each left pixel (0 = background).
        layers_right: int64 ``(1, H, W)``, the same for the right view.
        planes: float64 ``(L, 3)``, the ``(a, b, c)`` of ``d = a x + b y + c`` per layer.
        kinds: the kind of each layer (``"background"`` then `SHAPE_KINDS` entries).

    Examples:
        >>> scene = render_scene(16, 24, num_shapes=2, seed=0)
        >>> scene.kinds[0], scene.layers_left.dtype, tuple(scene.planes.shape)
        ('background', torch.int64, (3, 3))
    """

    sample: StereoSample
    layers_left: Tensor
    layers_right: Tensor
    planes: Tensor
    kinds: tuple[str, ...]


# --------------------------------------------------------------------------------------------- textures


@functools.cache
def _skimage_texture(name: str) -> Tensor:
    import skimage.data

    img = np.asarray(getattr(skimage.data, name)())
    if img.ndim == 2:
        img = img[:, :, None]
    return torch.from_numpy(np.ascontiguousarray(img[:, :, :3].transpose(2, 0, 1)))


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return lo + (hi - lo) * float(torch.rand((), generator=g, dtype=torch.float64))


def _randint(g: torch.Generator, n: int) -> int:
    return int(torch.randint(n, (), generator=g))


def _gaussian_blur(x: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of a (C, H, W) tensor with replicated borders (sums of shifted slices)."""
    if sigma <= 0:
        return x
    radius = max(1, math.ceil(3 * sigma))
    t = torch.arange(-radius, radius + 1, dtype=torch.float64)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    weights = (k / k.sum()).tolist()
    h, w = x.shape[-2:]
    y = F.pad(x[None], (radius, radius, 0, 0), mode="replicate")[0]
    rows = torch.zeros_like(x)
    for i, wt in enumerate(weights):
        rows += wt * y[:, :, i : i + w]
    y = F.pad(rows[None], (0, 0, radius, radius), mode="replicate")[0]
    out = torch.zeros_like(x)
    for i, wt in enumerate(weights):
        out += wt * y[:, i : i + h, :]
    return out


def _normalize(x: Tensor) -> Tensor:
    lo = x.amin(dim=(1, 2), keepdim=True)
    hi = x.amax(dim=(1, 2), keepdim=True)
    return (x - lo) / (hi - lo).clamp_min(1e-12)


def _noise_texture(g: torch.Generator, h: int, w: int) -> Tensor:
    """Value noise summed over octaves 2..64 px with a random spectral slope, random colours."""
    beta = _uniform(g, 0.0, 1.0)
    out = torch.zeros(3, h, w)
    scale = 2
    while scale <= 64 and (scale <= 2 * max(h, w) or scale == 2):
        gh, gw = h // scale + 4, w // scale + 4
        grid = torch.rand(1, 3, gh, gw, generator=g)
        up = F.interpolate(grid, scale_factor=scale, mode="bicubic", align_corners=False)[0]
        oy, ox = _randint(g, scale), _randint(g, scale)
        out += scale**beta * up[:, oy : oy + h, ox : ox + w]
        scale *= 2
    out = _normalize(out)
    # Random colour: mix the three noise channels, keep some of the first for contrast.
    mix = torch.rand(3, 3, generator=g) * 2 - 1
    mix[:, 0] += 1.5
    out = _normalize(torch.einsum("ij,jhw->ihw", mix, out))
    low, high = _uniform(g, 0.0, 0.3), _uniform(g, 0.7, 1.0)
    return low + (high - low) * out


def _image_texture(g: torch.Generator, h: int, w: int) -> Tensor:
    """A random crop of a scikit-image photograph, resized to (h, w) with random zoom and colours."""
    img = _skimage_texture(SKIMAGE_TEXTURES[_randint(g, len(SKIMAGE_TEXTURES))]).to(torch.float32) / 255.0
    ih, iw = img.shape[-2:]
    zoom = math.exp(_uniform(g, math.log(0.5), math.log(2.0)))  # texels per image pixel
    cw = min(float(iw), w / zoom)
    ch = cw * h / w
    if ch > ih:
        ch, cw = float(ih), ih * w / h
    cw_i, ch_i = max(2, round(cw)), max(2, round(ch))
    x0 = _randint(g, max(1, iw - cw_i + 1))
    y0 = _randint(g, max(1, ih - ch_i + 1))
    crop = img[:, y0 : y0 + ch_i, x0 : x0 + cw_i]
    if _uniform(g, 0, 1) < 0.5:
        crop = crop.flip(-1)
    tex = F.interpolate(crop[None], size=(h, w), mode="bilinear", align_corners=False, antialias=True)[0]
    if tex.shape[0] == 1:
        dark = torch.rand(3, 1, 1, generator=g) * 0.4
        bright = 0.6 + torch.rand(3, 1, 1, generator=g) * 0.4
        tex = dark + (bright - dark) * tex
    else:
        tex = tex[torch.randperm(3, generator=g)]
    return tex.clamp(0, 1)


# --------------------------------------------------------------------------------------------- shapes


@dataclass(frozen=True)
class _Shape:
    kind: str
    cx: float
    cy: float
    params: tuple[float, ...]

    def contains(self, u: Tensor, v: Tensor) -> Tensor:
        du, dv = u - self.cx, v - self.cy
        if self.kind == "background":
            return torch.ones_like(u, dtype=torch.bool)
        if self.kind == "ellipse":
            rx, ry, theta = self.params
            c, s = math.cos(theta), math.sin(theta)
            p, q = c * du + s * dv, -s * du + c * dv
            return (p / rx) ** 2 + (q / ry) ** 2 <= 1.0
        if self.kind == "rectangle":
            hx, hy, theta = self.params
            c, s = math.cos(theta), math.sin(theta)
            p, q = c * du + s * dv, -s * du + c * dv
            return (p.abs() <= hx) & (q.abs() <= hy)
        # Star-shaped polygon: the union of the triangles (centre, vertex k, vertex k+1).
        k = len(self.params) // 2
        angles, radii = self.params[:k], self.params[k:]
        vx = [r * math.cos(a) for a, r in zip(angles, radii, strict=True)]
        vy = [r * math.sin(a) for a, r in zip(angles, radii, strict=True)]
        inside = torch.zeros_like(u, dtype=torch.bool)
        for i in range(k):
            ax, ay, bx, by = vx[i], vy[i], vx[(i + 1) % k], vy[(i + 1) % k]
            # Inside the sector triangle: on the inner side of the three edges (counter-clockwise).
            e1 = ax * dv - ay * du >= 0
            e2 = (bx - ax) * (dv - ay) - (by - ay) * (du - ax) >= 0
            e3 = -(bx * dv - by * du) >= 0
            inside |= e1 & e2 & e3
        return inside

    def radius(self) -> float:
        if self.kind == "background":
            return math.inf
        if self.kind == "polygon":
            return max(self.params[len(self.params) // 2 :])
        return math.hypot(self.params[0], self.params[1])


def _random_shape(g: torch.Generator, h: int, w: int) -> _Shape:
    size = min(h, w)
    kind = SHAPE_KINDS[_randint(g, len(SHAPE_KINDS))]
    cx, cy = _uniform(g, -0.1 * w, 1.1 * w), _uniform(g, -0.1 * h, 1.1 * h)
    r = size * _uniform(g, 0.08, 0.35) + 0.5
    theta = _uniform(g, 0, math.pi)
    if kind in ("ellipse", "rectangle"):
        return _Shape(kind, cx, cy, (r, r * _uniform(g, 0.35, 1.0), theta))
    k = 3 + _randint(g, 6)
    cuts = sorted(_uniform(g, 0, 2 * math.pi) for _ in range(k))
    radii = [r * _uniform(g, 0.45, 1.0) for _ in range(k)]
    # Keep consecutive vertices less than pi apart so that every sector triangle is convex.
    gaps = [(cuts[(i + 1) % k] - cuts[i]) % (2 * math.pi) for i in range(k)]
    if max(gaps) >= math.pi * 0.95:
        cuts = [theta + 2 * math.pi * i / k + _uniform(g, -0.3, 0.3) * math.pi / k for i in range(k)]
    return _Shape("polygon", cx, cy, (*cuts, *radii))


def _random_plane(
    g: torch.Generator,
    lo: float,
    hi: float,
    xc: float,
    yc: float,
    extent: float,
    max_slope: float,
    integer_range: tuple[int, int] | None,
) -> tuple[float, float, float]:
    """A plane d = a x + b y + c whose values over a disc of radius ``extent`` around (xc, yc) stay in [lo, hi].

    With ``integer_range`` the plane is fronto-parallel at an integer disparity, taken in ``[lo, hi]``
    when that holds one and in ``integer_range`` otherwise.
    """
    if integer_range is not None:
        first, last = math.ceil(lo), math.floor(hi)
        if first > last:
            first, last = integer_range
        return 0.0, 0.0, float(first + _randint(g, last - first + 1))
    center = _uniform(g, lo, hi)
    budget = min(center - lo, hi - center)
    slope = min(max_slope, budget / max(extent, 1e-9))
    mag = slope * _uniform(g, 0, 1)
    phi = _uniform(g, 0, 2 * math.pi)
    a, b = mag * math.cos(phi), mag * math.sin(phi)
    return a, b, center - a * xc - b * yc


# --------------------------------------------------------------------------------------------- rendering


def _sample_rows(tex: Tensor, u: Tensor, u0: float) -> Tensor:
    """Linear interpolation of ``tex`` (C, H, Wt) along x at continuous ``u`` (H, W), rows unchanged."""
    wt = tex.shape[-1]
    pos = (u - u0).clamp(0, wt - 1)
    i0 = pos.floor().clamp(max=wt - 2).long()
    f = (pos - i0).to(tex.dtype)
    c = tex.shape[0]
    idx = i0.unsqueeze(0).expand(c, -1, -1)
    left = torch.gather(tex, 2, idx)
    right = torch.gather(tex, 2, idx + 1)
    return left + f.unsqueeze(0) * (right - left)


def _check_args(
    height: int, width: int, min_disparity: float, max_disparity: float, num_shapes: int, max_slope: float, prob: float
) -> None:
    if not (isinstance(height, int) and isinstance(width, int)) or height < 1 or width < 1:
        raise ValueError(f"make_scene: expected positive integer height and width, got {height!r} and {width!r}")
    if not (math.isfinite(min_disparity) and math.isfinite(max_disparity)) or not 0 <= min_disparity <= max_disparity:
        raise ValueError(
            f"make_scene: expected finite 0 <= min_disparity <= max_disparity, got {min_disparity} and {max_disparity}"
        )
    if not isinstance(num_shapes, int) or num_shapes < 0:
        raise ValueError(f"make_scene: expected num_shapes >= 0, got {num_shapes!r}")
    if not 0 <= max_slope < 0.5:
        raise ValueError(f"make_scene: expected 0 <= max_slope < 0.5 (disparity change per pixel), got {max_slope}")
    if not 0 <= prob <= 1:
        raise ValueError(f"make_scene: expected image_texture_prob in [0, 1], got {prob}")


def render_scene(
    height: int,
    width: int,
    *,
    max_disparity: float = 32.0,
    min_disparity: float = 1.0,
    seed: int = 0,
    num_shapes: int = 6,
    max_slope: float = 0.15,
    image_texture_prob: float = 0.5,
    subpixel: bool = True,
    texture_blur: float = 0.7,
) -> SyntheticScene:
    """Render a scene and return it with its layer maps; see `make_scene` for the arguments.

    Examples:
        >>> scene = render_scene(24, 32, max_disparity=8, num_shapes=3, seed=1)
        >>> scene.layers_left.shape, scene.planes.shape, scene.kinds[0]
        (torch.Size([1, 24, 32]), torch.Size([4, 3]), 'background')
    """
    _check_args(height, width, min_disparity, max_disparity, num_shapes, max_slope, image_texture_prob)
    if not subpixel and math.floor(max_disparity) < math.ceil(min_disparity):
        raise ValueError(
            f"make_scene: subpixel=False needs an integer in [min_disparity, max_disparity] = "
            f"[{min_disparity}, {max_disparity}], there is none"
        )
    g = torch.Generator().manual_seed(int(seed))
    h, w = height, width
    lo, hi = float(min_disparity), float(max_disparity)
    # Background in the farther part of the range, shapes in front of it (planes may still cross).
    split = lo + 0.35 * (hi - lo)
    ints = None if subpixel else (math.ceil(lo), math.floor(hi))
    # The background is seen at u in [0, W - 1 + max_disparity] (left view and right-view matches).
    bx, by = (w - 1 + hi) / 2, (h - 1) / 2
    shapes = [_Shape("background", bx, by, ())]
    planes = [_random_plane(g, lo, split, bx, by, math.hypot(bx, by), max_slope, ints)]
    for _ in range(num_shapes):
        s = _random_shape(g, h, w)
        shapes.append(s)
        planes.append(_random_plane(g, split, hi, s.cx, s.cy, s.radius(), max_slope, ints))

    # Texture domain: u in [0, W - 1 + max_disparity] covers the left view and every right-view match.
    # Each layer only needs the window of it that its shape can cover.
    u_max = w + math.ceil(hi) + 1
    windows: list[tuple[int, int, int, int] | None] = []
    textures: list[Tensor] = []
    for shape in shapes:
        use_image = _uniform(g, 0, 1) < image_texture_prob
        reach = min(shape.radius() + 2, 2.0 * (h + u_max))
        r0, r1 = max(0, math.floor(shape.cy - reach)), min(h - 1, math.ceil(shape.cy + reach))
        ua, ub = max(-1, math.floor(shape.cx - reach)), min(u_max, math.ceil(shape.cx + reach))
        if r0 > r1 or ua >= ub:
            windows.append(None)  # entirely outside both views
            textures.append(torch.zeros(3, 1, 2))
            continue
        th, tw = r1 - r0 + 1, ub - ua + 1
        tex = _image_texture(g, th, tw) if use_image else _noise_texture(g, th, tw)
        windows.append((r0, r1, ua, ub))
        textures.append(_gaussian_blur(tex, texture_blur))

    def columns(view: str, ua: int, ub: int) -> tuple[int, int]:
        # Left view: x = u. Right view: x_r = u - d with d in [lo, hi].
        first, last = (ua, ub) if view == "left" else (math.floor(ua - hi) - 1, ub)
        return max(0, first), min(w - 1, last)

    def render(view: str) -> tuple[Tensor, Tensor, Tensor]:
        best = torch.full((h, w), -math.inf, dtype=torch.float64)
        layer = torch.zeros((h, w), dtype=torch.long)
        color = torch.zeros((3, h, w))
        for k, (shape, (a, b, c), tex, win) in enumerate(zip(shapes, planes, textures, windows, strict=True)):
            if win is None:
                continue
            r0, r1, ua, ub = win
            x0, x1 = columns(view, ua, ub)
            if x0 > x1:
                continue
            ys = torch.arange(r0, r1 + 1, dtype=torch.float64).view(-1, 1)
            xs = torch.arange(x0, x1 + 1, dtype=torch.float64).view(1, -1)
            u = (xs + 0 * ys) if view == "left" else (xs + b * ys + c) / (1 - a)
            d = a * u + b * ys + c
            cur = best[r0 : r1 + 1, x0 : x1 + 1]
            wins = shape.contains(u, ys) & (d > cur)
            best[r0 : r1 + 1, x0 : x1 + 1] = torch.where(wins, d, cur)
            layer[r0 : r1 + 1, x0 : x1 + 1][wins] = k
            col = color[:, r0 : r1 + 1, x0 : x1 + 1]
            color[:, r0 : r1 + 1, x0 : x1 + 1] = torch.where(wins, _sample_rows(tex, u, float(ua)), col)
        return best, layer, color

    disp_l, layer_l, left = render("left")
    disp_r, layer_r, right = render("right")

    # Occlusion: is the left pixel's own layer the nearest one at its continuous right position?
    xr_all = torch.arange(w, dtype=torch.float64).view(1, w) - disp_l
    nonocc = (xr_all >= 0) & (xr_all <= w - 1)
    for k, (shape, (a, b, c), win) in enumerate(zip(shapes, planes, windows, strict=True)):
        if win is None:
            continue
        r0, r1, ua, ub = win
        # Left pixels x whose right match x - d (d in [lo, hi]) can fall in the layer's columns.
        x0, x1 = max(0, math.floor(ua - hi) - 1), min(w - 1, math.ceil(ub + hi) + 1)
        if x0 > x1:
            continue
        ys = torch.arange(r0, r1 + 1, dtype=torch.float64).view(-1, 1)
        xr = xr_all[r0 : r1 + 1, x0 : x1 + 1]
        d_own = disp_l[r0 : r1 + 1, x0 : x1 + 1]
        u = (xr + b * ys + c) / (1 - a)
        d = a * u + b * ys + c
        hides = (layer_l[r0 : r1 + 1, x0 : x1 + 1] != k) & shape.contains(u, ys) & (d > d_own + 1e-9)
        nonocc[r0 : r1 + 1, x0 : x1 + 1] &= ~hides

    size = (1, h, w)
    sample = StereoSample.create(
        left.clamp(0, 1),
        right.clamp(0, 1),
        disp_l.to(torch.float32).view(size),
        valid=torch.ones(size, dtype=torch.bool),
        nonocc=nonocc.view(size),
        meta={"dataset": "synthetic", "scene": f"seed{int(seed)}", "ndisp": math.ceil(hi), "split": "train"},
        extras={
            "disparity_right": disp_r.to(torch.float32).view(size),
            "valid_right": torch.ones(size, dtype=torch.bool),
        },
    )
    return SyntheticScene(
        sample=sample,
        layers_left=layer_l.view(size),
        layers_right=layer_r.view(size),
        planes=torch.tensor(planes, dtype=torch.float64),
        kinds=tuple(s.kind for s in shapes),
    )


def make_scene(
    height: int,
    width: int,
    *,
    max_disparity: float = 32.0,
    min_disparity: float = 1.0,
    seed: int = 0,
    num_shapes: int = 6,
    max_slope: float = 0.15,
    image_texture_prob: float = 0.5,
    subpixel: bool = True,
    texture_blur: float = 0.7,
) -> StereoSample:
    """Generate one synthetic stereo pair with exact ground truth.

    Args:
        height: image height in pixels (any positive size).
        width: image width in pixels.
        max_disparity: largest disparity of the scene (pixels).
        min_disparity: smallest disparity (pixels, >= 0). Every disparity, left and right, lies in
            ``[min_disparity, max_disparity]``.
        seed: seed of the scene; equal arguments give identical scenes.
        num_shapes: number of foreground shapes over the background.
        max_slope: largest disparity gradient ``|(a, b)|`` of a plane, in pixels per pixel (< 0.5).
        image_texture_prob: probability that a layer is textured with a scikit-image photograph
            rather than multi-scale noise.
        subpixel: if false, every layer is fronto-parallel with an integer disparity, so that the
            views match exactly (no interpolation) — useful for exact tests.
        texture_blur: standard deviation (texels) of a Gaussian applied to the textures; it keeps
            them smooth enough that interpolating the right view reproduces the left closely.

    Returns:
        A [`StereoSample`][kstereo.types.StereoSample]: ``left``/``right`` float32 ``(3, H, W)`` in
        ``[0, 1]``, ``disparity`` ``(1, H, W)`` (all valid), ``nonocc`` the pixels whose match is
        visible in the right view, meta ``dataset="synthetic"``, ``scene="seed<seed>"``,
        ``ndisp=ceil(max_disparity)``, ``split="train"``, and extras ``disparity_right`` (positive:
        ``right(y, x) == left(y, x + d_R)``) and ``valid_right`` (all true).

    Raises:
        ValueError: for a non-positive size, a disparity range that is not ``0 <= min <= max``,
            a negative ``num_shapes``, ``max_slope`` outside ``[0, 0.5)`` or a probability outside ``[0, 1]``.

    Examples:
        >>> s = make_scene(32, 48, max_disparity=10, seed=3)
        >>> s.left.shape, s.disparity.shape, s.nonocc.dtype
        (torch.Size([3, 32, 48]), torch.Size([1, 32, 48]), torch.bool)
        >>> bool(s.disparity.min() >= 1) and bool(s.disparity.max() <= 10)
        True
        >>> torch.equal(make_scene(32, 48, max_disparity=10, seed=3).left, s.left)
        True
    """
    return render_scene(
        height,
        width,
        max_disparity=max_disparity,
        min_disparity=min_disparity,
        seed=seed,
        num_shapes=num_shapes,
        max_slope=max_slope,
        image_texture_prob=image_texture_prob,
        subpixel=subpixel,
        texture_blur=texture_blur,
    ).sample


def scene_seed(seed: int, index: int) -> int:
    """The seed of sample ``index`` of a dataset seeded with ``seed`` (a hash, so streams do not overlap).

    Examples:
        >>> scene_seed(0, 1) == scene_seed(0, 1) != scene_seed(1, 0)
        True
    """
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, dtype=np.uint64)[0] >> 1)


class SyntheticStereoDataset(Dataset[StereoSample]):
    """A map-style dataset of synthetic scenes; training sample ``i`` is ``make_scene(seed=scene_seed(seed, i))``.

    Samples are rendered on access (nothing is stored), so the dataset is as deterministic as
    [`make_scene`][data_loaders.synthetic.make_scene] and costs no disk space.

    Args:
        num_samples: dataset length.
        height: image height.
        width: image width.
        seed: dataset seed.
        split: ``"train"`` or ``"test"``: the test split draws its scenes from a seed stream
            disjoint from the training one (and says so in ``meta["split"]``).
        transform: optional callable applied to each sample (e.g. an augmentation).
        **scene_kwargs: further [`make_scene`][data_loaders.synthetic.make_scene] arguments (``max_disparity``,
            ``num_shapes``, ...).

    Raises:
        ValueError: for a negative ``num_samples`` or invalid scene arguments.

    Examples:
        >>> ds = SyntheticStereoDataset(4, 16, 24, seed=0, max_disparity=6)
        >>> len(ds), ds[2].meta["scene"], ds[2].left.shape
        (4, 'synthetic-0-000002', torch.Size([3, 16, 24]))
    """

    #: Exact ground truth at every pixel (see `data_loaders.StereoDataset.dense_ground_truth`).
    dense_ground_truth: bool = True

    def __init__(
        self,
        num_samples: int,
        height: int,
        width: int,
        seed: int = 0,
        split: str = "train",
        transform: Callable[[StereoSample], StereoSample] | None = None,
        **scene_kwargs: Any,
    ) -> None:
        split = {"training": "train", "testing": "test"}.get(split, split)
        if split not in ("train", "test"):
            raise ValueError(f"SyntheticStereoDataset: unknown split {split!r}; expected 'train' or 'test'")
        if not isinstance(num_samples, int) or num_samples < 0:
            raise ValueError(f"SyntheticStereoDataset: expected num_samples >= 0, got {num_samples!r}")
        unknown = sorted(set(scene_kwargs) - SCENE_OPTIONS)
        if unknown:
            raise ValueError(
                f"SyntheticStereoDataset: unknown scene option(s) {', '.join(unknown)}; "
                f"valid: {', '.join(sorted(SCENE_OPTIONS))}"
            )
        _check_args(
            height,
            width,
            float(scene_kwargs.get("min_disparity", 1.0)),
            float(scene_kwargs.get("max_disparity", 32.0)),
            int(scene_kwargs.get("num_shapes", 6)),
            float(scene_kwargs.get("max_slope", 0.15)),
            float(scene_kwargs.get("image_texture_prob", 0.5)),
        )
        self.num_samples = num_samples
        self.height = height
        self.width = width
        self.seed = int(seed)
        self.split = split
        # The test split uses an unrelated seed stream (scene_seed of an index no training set reaches).
        self._stream = self.seed if split == "train" else scene_seed(self.seed, 1 << 62)
        self.transform = transform
        self.scene_kwargs = dict(scene_kwargs)

    def __len__(self) -> int:
        return self.num_samples

    def __getitem__(self, index: int) -> StereoSample:
        if not -self.num_samples <= index < self.num_samples:
            raise IndexError(f"SyntheticStereoDataset: index {index} out of range for {self.num_samples} samples")
        index %= self.num_samples
        sample = make_scene(self.height, self.width, seed=scene_seed(self._stream, index), **self.scene_kwargs)
        tag = "" if self.split == "train" else "test-"
        name = f"synthetic-{self.seed}-{tag}{index:06d}"
        sample = sample._replace(meta={**sample.meta, "scene": name, "split": self.split})
        return self.transform(sample) if self.transform is not None else sample


#: The keyword options of [`make_scene`][data_loaders.synthetic.make_scene] besides the size and the seed.
SCENE_OPTIONS = frozenset(
    {"max_disparity", "min_disparity", "num_shapes", "max_slope", "image_texture_prob", "subpixel", "texture_blur"}
)
