"""Readers and writers for the file formats of the stereo datasets.

Every reader names the file in its error; a file that exists but is not in the expected format
raises [`FormatError`][data_loaders.formats.FormatError] (a ``ValueError``), a missing one ``FileNotFoundError``.
Writers are atomic: they write a temporary file in the destination folder and move it into place
with `os.replace`, so that a failed write never leaves a half-written file behind.

Convention:
    - **PFM** (``PF`` colour, ``Pf`` grayscale): an ASCII header ``type``, ``width height``,
      ``scale``, then raw float32 samples, rows stored **bottom to top**. A negative scale means
      little-endian samples, a positive one big-endian. The header's tokens may be separated by any
      whitespace, lines starting with ``#`` after the type are comments, and the scale's line may
      end in ``\\r\\n`` or trailing blanks (files written on Windows): the samples start after that
      line end. As in the official Middlebury and Scene Flow readers the magnitude of the scale is
      not applied to the values. [`read_pfm`][data_loaders.formats.read_pfm] returns rows top to bottom. Middlebury and
      ETH3D store unknown disparities as ``+inf``.
    - **KITTI disparity PNG**: 16-bit grayscale, ``disparity = value / 256``, ``value == 0`` means
      invalid. Writing rounds ``d * 256`` to the nearest integer; a valid disparity that would round
      to 0 is stored as 1 (``1/256`` px), as the KITTI devkit does, so that it stays valid.
    - **Middlebury / ETH3D ``calib.txt``**: ``key=value`` lines, camera matrices written
      ``[f 0 cx; 0 f cy; 0 0 1]``.
    - **Occlusion masks** (``mask0nocc.png``): 8-bit, ``255`` non-occluded, ``128`` occluded,
      ``0`` unknown (no ground truth).
    - **Images** are read with Pillow as float32 ``(3, H, W)`` tensors in ``[0, 1]``; grayscale
      files (ETH3D) are repeated to three channels, 16-bit grayscale files are divided by 65535.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any, Union

import numpy as np
import numpy.typing as npt
import torch
from PIL import Image
from torch import Tensor

from kstereo.io import atomic_write

__all__ = [
    "FormatError",
    "MiddleburyCalib",
    "PathLike",
    "read_image",
    "read_kitti_disparity",
    "read_kitti_obj_map",
    "read_middlebury_calib",
    "read_occlusion_mask",
    "read_pfm",
    "write_image",
    "write_kitti_disparity",
    "write_kitti_obj_map",
    "write_middlebury_calib",
    "write_occlusion_mask",
    "write_pfm",
]

#: A file-system path as the readers and writers accept it.
PathLike = Union[str, "os.PathLike[str]"]

#: Largest image (in pixels) the readers accept; bigger headers are treated as corrupted.
_MAX_PIXELS = 1 << 27
#: Largest finite disparity a KITTI PNG can hold: 65535 / 256.
KITTI_MAX_DISPARITY = 65535 / 256

_PIL_ERRORS = (OSError, SyntaxError, ValueError, EOFError, struct.error, zlib.error, MemoryError, IndexError)


class FormatError(ValueError):
    """A file exists but does not hold what its format requires; the message names the file.

    Examples:
        >>> import tempfile
        >>> path = tempfile.mkdtemp() + "/bad.pfm"
        >>> _ = open(path, "wb").write(b"P6 garbage")
        >>> try:
        ...     read_pfm(path)
        ... except FormatError as err:
        ...     print(isinstance(err, ValueError), "not a PFM file" in str(err))
        True True
    """


# --------------------------------------------------------------------------------------------- helpers


def _require_file(path: PathLike) -> Path:
    p = Path(path)
    if not p.is_file():
        what = "is a directory, not a file" if p.is_dir() else "no such file"
        raise FileNotFoundError(f"{p}: {what}")
    return p


def _atomic_write(path: PathLike, write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write`` on a temporary file beside ``path``, then move it onto ``path`` (`atomic_write`)."""

    def fill(tmp: str) -> None:
        with open(tmp, "wb") as f:
            write(f)

    atomic_write(path, fill)


def _load_pil(path: PathLike) -> Image.Image:
    """Open and fully decode an image, turning every decoder failure into a FormatError."""
    p = _require_file(path)
    try:
        with Image.open(p) as img:
            if img.width * img.height > _MAX_PIXELS or img.width <= 0 or img.height <= 0:
                raise FormatError(f"{p}: implausible image size {img.width}x{img.height} (corrupted header?)")
            img.load()
            return img
    except FormatError:
        raise
    except Image.DecompressionBombError as err:
        raise FormatError(f"{p}: not a readable image ({err})") from err
    except _PIL_ERRORS as err:
        raise FormatError(f"{p}: not a readable image ({type(err).__name__}: {err})") from err


def _save_pil(path: PathLike, img: Image.Image) -> None:
    _atomic_write(path, lambda f: img.save(f, format="PNG"))


def _as_2d(name: str, array: Any) -> np.ndarray:
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) array, got shape {a.shape}")
    return a


# --------------------------------------------------------------------------------------------- PFM

_WHITESPACE = b" \t\r\n\v\f"
#: The header is looked for in the first bytes of the file only (a corrupted file must not be scanned whole).
_PFM_HEADER_LIMIT = 4096


def _pfm_header(p: Path, data: bytes) -> tuple[list[bytes], int]:
    """The four header tokens (type, width, height, scale) and the position just after the scale token.

    Tokens are separated by any whitespace; after the type token, lines starting with ``#`` are
    comments (as ETH3D's reader allows).
    """
    limit = min(len(data), _PFM_HEADER_LIMIT)
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < limit and data[pos] in _WHITESPACE:
            pos += 1
        if tokens and pos < limit and data[pos] == ord("#"):
            newline = data.find(b"\n", pos, limit)
            if newline < 0:
                break
            pos = newline + 1
            continue
        start = pos
        while pos < limit and data[pos] not in _WHITESPACE:
            pos += 1
        if pos == start or pos >= limit:  # no token, or one not followed by the whitespace that ends it
            break
        tokens.append(data[start:pos])
        if tokens[0] not in (b"PF", b"Pf"):
            break
    if len(tokens) < 4 or tokens[0] not in (b"PF", b"Pf"):
        raise FormatError(
            f"{p}: not a PFM file: expected a header 'PF' or 'Pf', 'width height', 'scale' on separate lines, "
            f"file starts with {data[:16]!r}"
        )
    return tokens, pos


def _pfm_data_offset(data: bytes, pos: int, needed: int) -> int:
    """Where the samples start: after the scale token's line end.

    The scale is followed by one whitespace character, normally ``\\n``; a line end written
    ``\\r\\n`` or with trailing blanks is consumed whole, as line-based readers do (a file written
    on Windows). When both readings are possible, the one that leaves exactly the bytes the header
    asks for wins.
    """
    single = pos + 1
    end = pos
    while end < len(data) and data[end] in b" \t\r":
        end += 1
    line = end + 1 if end < len(data) and data[end] == ord("\n") else None
    if line is not None and len(data) - line == needed:
        return line
    if len(data) - single == needed:
        return single
    return line if line is not None else single


def _read_pfm_with_scale(path: PathLike) -> tuple[npt.NDArray[np.float32], float]:
    p = _require_file(path)
    data = p.read_bytes()
    (kind, w_s, h_s, s_s), pos = _pfm_header(p, data)
    if not (w_s.isdigit() and h_s.isdigit()):
        raise FormatError(f"{p}: PFM width and height must be positive integers, got {w_s!r} and {h_s!r}")
    width, height = int(w_s), int(h_s)
    try:
        scale = float(s_s.decode("ascii"))
    except (UnicodeDecodeError, ValueError) as err:
        raise FormatError(f"{p}: PFM scale must be a number, got {s_s!r}") from err
    channels = 3 if kind == b"PF" else 1
    if width <= 0 or height <= 0 or width * height > _MAX_PIXELS:
        raise FormatError(f"{p}: implausible PFM size {width}x{height}")
    if scale == 0 or not math.isfinite(scale):
        raise FormatError(
            f"{p}: PFM scale must be a finite non-zero number (its sign gives the byte order), got {scale}"
        )
    needed = width * height * channels * 4
    offset = _pfm_data_offset(data, pos, needed)
    payload = data[offset : offset + needed]
    if len(payload) < needed:
        raise FormatError(
            f"{p}: truncated PFM: a {width}x{height}x{channels} float32 image needs {needed} bytes of data, "
            f"the file has {len(payload)}"
        )
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    arr = np.frombuffer(payload, dtype=dtype).reshape(height, width, channels)[::-1]
    out = np.ascontiguousarray(arr, dtype=np.float32)
    return (out[..., 0] if channels == 1 else out), scale


def read_pfm(path: PathLike) -> npt.NDArray[np.float32]:
    """Read a PFM file (either byte order) with rows top to bottom.

    Args:
        path: the ``.pfm`` file.

    Returns:
        float32 array, ``(H, W)`` for ``Pf`` files and ``(H, W, 3)`` for ``PF`` files, in native
        byte order. Values are returned as stored (``inf`` included); the scale's magnitude is ignored.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: if the header is malformed or the data is shorter than the header says.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/d.pfm"
        >>> write_pfm(path, np.array([[1.0, 2.0], [3.0, np.inf]]))
        >>> read_pfm(path)
        array([[ 1.,  2.],
               [ 3., inf]], dtype=float32)
    """
    return _read_pfm_with_scale(path)[0]


def write_pfm(path: PathLike, array: Any, scale: float = 1.0, little_endian: bool = True) -> None:
    """Write a float32 PFM file atomically (rows stored bottom to top, as the format requires).

    Args:
        path: destination; its folder must exist.
        array: ``(H, W)`` (written as ``Pf``), ``(H, W, 1)`` or ``(H, W, 3)`` (``PF``) numbers.
        scale: positive magnitude written in the header (readers ignore it; 1 is the norm).
        little_endian: byte order of the samples; the header's scale is negative for little-endian.

    Raises:
        ValueError: for another shape, a non-numeric array or a non-positive scale.
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/x.pfm"
        >>> write_pfm(path, np.zeros((2, 3)), little_endian=False)
        >>> open(path, "rb").read(11)
        b'Pf\\n3 2\\n1\\n\\x00\\x00'
    """
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)) or a.size == 0:
        raise ValueError(f"write_pfm({path}): expected a non-empty (H, W) or (H, W, 3) array, got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
        raise ValueError(f"write_pfm({path}): expected a numeric array, got dtype {a.dtype}")
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"write_pfm({path}): expected a positive finite scale, got {scale}")
    kind = "PF" if a.ndim == 3 else "Pf"
    height, width = a.shape[:2]
    signed = -scale if little_endian else scale
    header = f"{kind}\n{width} {height}\n{signed:.6g}\n".encode("ascii")
    body = np.ascontiguousarray(a[::-1], dtype="<f4" if little_endian else ">f4").tobytes()

    def write(f: IO[bytes]) -> None:
        f.write(header)
        f.write(body)

    _atomic_write(path, write)


# --------------------------------------------------------------------------------------------- KITTI


def read_kitti_disparity(path: PathLike) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Read a KITTI 16-bit disparity PNG.

    Args:
        path: a ``disp_occ*/``, ``disp_noc*/`` PNG (or any PNG in that format).

    Returns:
        ``(disparity, valid)``: float32 ``(H, W)`` disparity in pixels (``value / 256``, 0 where
        invalid) and the bool ``(H, W)`` mask of pixels with ``value > 0``.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: if it is not a readable single-channel 16-bit PNG.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/000000_10.png"
        >>> write_kitti_disparity(path, np.array([[1.5, 0.0], [255.0, 10.25]]))
        >>> read_kitti_disparity(path)
        (array([[  1.5 ,   0.  ],
               [255.  ,  10.25]], dtype=float32), array([[ True, False],
               [ True,  True]]))
    """
    img = _load_pil(path)
    if img.mode not in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
        raise FormatError(
            f"{Path(path)}: expected a 16-bit grayscale PNG (KITTI disparity), got Pillow mode {img.mode!r}"
        )
    raw = np.asarray(img).astype(np.int64)
    if raw.ndim != 2 or raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
        raise FormatError(f"{Path(path)}: expected 16-bit values in [0, 65535] (KITTI disparity)")
    valid = raw > 0
    return (raw.astype(np.float32) / 256.0), valid


def write_kitti_disparity(path: PathLike, disp: Any, valid: Any = None) -> None:
    """Write a disparity map as a KITTI 16-bit PNG, atomically.

    Args:
        path: destination ``.png``; its folder must exist.
        disp: ``(H, W)`` (or ``(1, H, W)``) disparity in pixels.
        valid: bool mask of the pixels to store; by default the finite non-zero ones. Invalid
            pixels are written as 0.

    Raises:
        ValueError: if a valid disparity is negative, non-finite or larger than 65535/256
            (about 255.996), or the mask does not match.
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/d.png"
        >>> write_kitti_disparity(path, np.array([[-1.0]]))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: write_kitti_disparity(...d.png): disparities must be >= 0 where valid, got -1.0 ...
    """
    where = f"write_kitti_disparity({path})"
    d = _as_2d(f"{where}: disp", disp).astype(np.float64)
    if valid is None:
        mask = np.isfinite(d) & (d != 0)
    else:
        mask = _as_2d(f"{where}: valid", valid).astype(bool)
        if mask.shape != d.shape:
            raise ValueError(f"{where}: valid has shape {mask.shape}, disparity {d.shape}")
    vals = d[mask]
    if vals.size:
        if not np.isfinite(vals).all():
            raise ValueError(f"{where}: non-finite disparities where valid; mark them invalid")
        if vals.min() < 0:
            raise ValueError(
                f"{where}: disparities must be >= 0 where valid, got {vals.min()} (KITTI stores d * 256 as uint16)"
            )
        if np.rint(vals.max() * 256) > 65535:
            raise ValueError(
                f"{where}: disparities must be <= {KITTI_MAX_DISPARITY:.4f} where valid, got {vals.max()} "
                "(KITTI stores d * 256 as uint16)"
            )
    raw = np.zeros(d.shape, dtype=np.uint16)
    raw[mask] = np.maximum(np.rint(vals * 256), 1).astype(np.uint16)
    _save_pil(path, Image.fromarray(raw))


def read_kitti_obj_map(path: PathLike) -> npt.NDArray[np.bool_]:
    """Read a KITTI 2015 ``obj_map`` PNG as a foreground mask.

    Args:
        path: an ``obj_map/*.png`` file (object index per pixel, 0 = background).

    Returns:
        bool ``(H, W)`` array, true on foreground (moving-object) pixels.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: if it is not a readable single-channel PNG.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/obj.png"
        >>> write_kitti_obj_map(path, np.array([[0, 2], [1, 0]]))
        >>> read_kitti_obj_map(path)
        array([[False,  True],
               [ True, False]])
    """
    img = _load_pil(path)
    if img.mode not in ("L", "P", "I;16", "I;16B", "I;16L", "I;16N", "I", "1"):
        raise FormatError(f"{Path(path)}: expected a single-channel PNG (KITTI obj_map), got Pillow mode {img.mode!r}")
    return np.asarray(img).astype(np.int64) > 0


def write_kitti_obj_map(path: PathLike, ids: Any) -> None:
    """Write a KITTI 2015 ``obj_map`` (8-bit object indices, 0 = background), atomically.

    Args:
        path: destination ``.png``; its folder must exist.
        ids: ``(H, W)`` integer object indices in ``[0, 255]`` (a bool mask is written as 0/1).

    Raises:
        ValueError: for indices outside ``[0, 255]``.
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile, numpy as np
        >>> write_kitti_obj_map(tempfile.mkdtemp() + "/obj.png", np.ones((2, 2), dtype=bool))
    """
    a = _as_2d("write_kitti_obj_map: ids", ids).astype(np.int64)
    if a.size and (a.min() < 0 or a.max() > 255):
        raise ValueError(f"write_kitti_obj_map: expected indices in [0, 255], got [{a.min()}, {a.max()}]")
    _save_pil(path, Image.fromarray(a.astype(np.uint8), mode="L"))


# --------------------------------------------------------------------------------------------- calib.txt

_Matrix = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
_CALIB_ORDER = ("cam0", "cam1", "doffs", "baseline", "width", "height", "ndisp", "isint", "vmin", "vmax", "dyavg")
_CALIB_REQUIRED = ("cam0", "cam1", "doffs", "baseline", "width", "height", "ndisp")
_CALIB_INT = ("width", "height", "ndisp", "isint")
_CALIB_FLOAT = ("doffs", "baseline", "vmin", "vmax", "dyavg", "dymax")


@dataclass(frozen=True)
class MiddleburyCalib:
    """The contents of a Middlebury (2014, MiddEval3) or ETH3D two-view ``calib.txt``.

    Attributes:
        cam0: left camera matrix ``((f, 0, cx0), (0, f, cy), (0, 0, 1))``.
        cam1: right camera matrix.
        doffs: x-difference of the principal points, ``cx1 - cx0`` (pixels).
        baseline: camera baseline, in the unit the dataset uses (mm for Middlebury).
        width: image width in pixels.
        height: image height in pixels.
        ndisp: a conservative bound on the number of disparity levels (0 if unknown).
        isint: whether the ground truth is integer valued (``None`` if absent).
        vmin: tight lower bound on the valid disparities (``None`` if absent).
        vmax: tight upper bound on the valid disparities (``None`` if absent).
        dyavg: average absolute y-disparity (imperfect rectification; ``None`` if absent).
        dymax: maximum absolute y-disparity (``None`` if absent).
        extra: any other ``key=value`` lines, kept as strings.

    Examples:
        >>> calib = MiddleburyCalib(((994.978, 0, 311.193), (0, 994.978, 254.877), (0, 0, 1)),
        ...                         ((994.978, 0, 342.279), (0, 994.978, 254.877), (0, 0, 1)),
        ...                         31.086, 193.001, 741, 500, 68)
        >>> calib.focal_length
        994.978
        >>> round(float(calib.depth_from_disparity(np.array(50.0))), 1)  # mm
        2368.2
    """

    cam0: _Matrix
    cam1: _Matrix
    doffs: float
    baseline: float
    width: int
    height: int
    ndisp: int
    isint: int | None = None
    vmin: float | None = None
    vmax: float | None = None
    dyavg: float | None = None
    dymax: float | None = None
    extra: Mapping[str, str] = field(default_factory=dict)

    @property
    def focal_length(self) -> float:
        """Focal length of the left camera in pixels, ``cam0[0][0]``."""
        return float(self.cam0[0][0])

    def depth_from_disparity(self, disparity: npt.ArrayLike) -> np.ndarray:
        """Depth ``Z = baseline * f / (d + doffs)`` in the unit of ``baseline``."""
        return self.baseline * self.focal_length / (np.asarray(disparity, dtype=np.float64) + self.doffs)

    def scaled(self, factor: float) -> MiddleburyCalib:
        """The calibration of the images resized by ``factor`` (e.g. 0.5 for MiddEval3 H from F).

        Pixel quantities (focal lengths, principal points, ``doffs``, disparity bounds) scale by
        ``factor``; ``width``/``height`` are rounded, ``ndisp`` rounded up.
        """

        def mat(m: _Matrix) -> _Matrix:
            (f, s, cx), (z, fy, cy), last = m
            return ((f * factor, s, cx * factor), (z, fy * factor, cy * factor), last)

        def opt(v: float | None) -> float | None:
            return None if v is None else v * factor

        return replace(
            self,
            cam0=mat(self.cam0),
            cam1=mat(self.cam1),
            doffs=self.doffs * factor,
            width=round(self.width * factor),
            height=round(self.height * factor),
            ndisp=math.ceil(self.ndisp * factor - 1e-9),
            vmin=opt(self.vmin),
            vmax=opt(self.vmax),
            dyavg=opt(self.dyavg),
            dymax=opt(self.dymax),
        )


def _parse_matrix(p: Path, key: str, text: str) -> _Matrix:
    t = text.strip()
    if not (t.startswith("[") and t.endswith("]")):
        raise FormatError(f"{p}: {key} must be a matrix '[f 0 cx; 0 f cy; 0 0 1]', got {text!r}")
    rows = [r.split() for r in t[1:-1].split(";")]
    try:
        values = tuple(tuple(float(v) for v in r) for r in rows)
    except ValueError as err:
        raise FormatError(f"{p}: {key} must hold numbers, got {text!r}") from err
    if len(values) != 3 or any(len(r) != 3 for r in values) or not all(math.isfinite(v) for r in values for v in r):
        raise FormatError(f"{p}: {key} must be a finite 3x3 matrix '[f 0 cx; 0 f cy; 0 0 1]', got {text!r}")
    return values  # type: ignore[return-value]


def read_middlebury_calib(path: PathLike) -> MiddleburyCalib:
    """Read a Middlebury / ETH3D ``calib.txt``, keeping every field.

    Args:
        path: the ``calib.txt`` file.

    Returns:
        A [`MiddleburyCalib`][data_loaders.formats.MiddleburyCalib]. ``cam0``, ``cam1``, ``doffs``, ``baseline``,
        ``width``, ``height`` and ``ndisp`` are required; the other known fields are ``None`` when absent and
        unknown keys go to ``extra``.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: for undecodable text, a line that is not ``key=value``, a repeated key, a
            malformed value or a missing required field.

    Examples:
        >>> import tempfile
        >>> path = tempfile.mkdtemp() + "/calib.txt"
        >>> _ = open(path, "w").write("cam0=[10 0 5; 0 10 4; 0 0 1]\\ncam1=[10 0 6; 0 10 4; 0 0 1]\\n"
        ...                           "doffs=1\\nbaseline=100\\nwidth=12\\nheight=8\\nndisp=16\\nvmin=2\\n")
        >>> calib = read_middlebury_calib(path)
        >>> calib.ndisp, calib.width, calib.vmin, calib.vmax
        (16, 12, 2.0, None)
    """
    p = _require_file(path)
    try:
        text = p.read_bytes().decode("utf-8-sig")  # a byte-order mark (Windows editors) is not part of a key
    except UnicodeDecodeError as err:
        raise FormatError(f"{p}: not a text calib.txt file ({err})") from err
    raw: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        key = key.strip()
        if not sep or not key:
            raise FormatError(f"{p}: line {number}: expected 'key=value', got {line!r}")
        if key in raw:
            raise FormatError(f"{p}: line {number}: the key {key!r} appears twice")
        raw[key] = value.strip()
    missing = [k for k in _CALIB_REQUIRED if k not in raw]
    if missing:
        raise FormatError(f"{p}: missing calib.txt field(s) {', '.join(missing)}; found {', '.join(raw) or 'none'}")
    values: dict[str, Any] = {}
    for key in ("cam0", "cam1"):
        values[key] = _parse_matrix(p, key, raw.pop(key))
    for key in _CALIB_INT + _CALIB_FLOAT:
        if key not in raw:
            continue
        text_value = raw.pop(key)
        try:
            num = float(text_value)
        except ValueError as err:
            raise FormatError(f"{p}: {key} must be a number, got {text_value!r}") from err
        if not math.isfinite(num):
            raise FormatError(f"{p}: {key} must be finite, got {text_value!r}")
        if key in _CALIB_INT:
            if not num.is_integer():
                raise FormatError(f"{p}: {key} must be an integer, got {text_value!r}")
            values[key] = int(num)
        else:
            values[key] = num
    if values["width"] <= 0 or values["height"] <= 0 or values["ndisp"] < 0:
        raise FormatError(
            f"{p}: expected width, height > 0 and ndisp >= 0, got width={values['width']}, "
            f"height={values['height']}, ndisp={values['ndisp']}"
        )
    return MiddleburyCalib(**values, extra=dict(raw))


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.10g}"


def write_middlebury_calib(path: PathLike, calib: MiddleburyCalib) -> None:
    """Write a ``calib.txt`` in the Middlebury / ETH3D format, atomically.

    Fields that are ``None`` are left out; ``extra`` entries are written last.

    Args:
        path: destination; its folder must exist.
        calib: the calibration.

    Raises:
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile
        >>> cam0, cam1 = ((10, 0, 5), (0, 10, 4), (0, 0, 1)), ((10, 0, 6), (0, 10, 4), (0, 0, 1))
        >>> c = MiddleburyCalib(cam0, cam1, doffs=1, baseline=100, width=12, height=8, ndisp=16)
        >>> path = tempfile.mkdtemp() + "/calib.txt"
        >>> write_middlebury_calib(path, c)
        >>> print(open(path).read().splitlines()[0])
        cam0=[10 0 5; 0 10 4; 0 0 1]
        >>> read_middlebury_calib(path) == c
        True
    """
    lines = []
    for key in (*_CALIB_ORDER, "dymax"):
        value = getattr(calib, key)
        if value is None:
            continue
        if key in ("cam0", "cam1"):
            value = "[" + "; ".join(" ".join(_fmt(v) for v in row) for row in value) + "]"
        else:
            value = _fmt(value)
        lines.append(f"{key}={value}")
    lines += [f"{k}={v}" for k, v in calib.extra.items()]
    body = ("\n".join(lines) + "\n").encode("utf-8")

    def write(f: IO[bytes]) -> None:
        f.write(body)

    _atomic_write(path, write)


# --------------------------------------------------------------------------------------------- masks


_MODES_16 = ("I;16", "I;16B", "I;16L", "I;16N", "I")


def _gray8(p: Path, img: Image.Image) -> np.ndarray:
    """The 8-bit gray values of a mask image (see `read_occlusion_mask`)."""
    if img.mode == "L":
        return np.asarray(img)
    if img.mode == "1":
        return np.asarray(img.convert("L"))
    if img.mode in _MODES_16:
        raw = np.asarray(img).astype(np.int64)
        if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
            raise FormatError(f"{p}: expected 16-bit values in [0, 65535], got a 32-bit integer image")
        return ((raw * 255 + 32767) // 65535).astype(np.uint8)
    if img.mode in ("P", "PA", "LA", "La", "RGB", "RGBA", "RGBa", "RGBX"):
        rgb = np.asarray(img.convert("RGB"))
        if not ((rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 1] == rgb[..., 2]).all()):
            raise FormatError(f"{p}: expected a grayscale occlusion mask, got colours (Pillow mode {img.mode!r})")
        return np.ascontiguousarray(rgb[..., 0])
    raise FormatError(f"{p}: expected a grayscale occlusion mask, got Pillow mode {img.mode!r}")


def read_occlusion_mask(path: PathLike) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Read a Middlebury / ETH3D occlusion mask (``mask0nocc.png``).

    The file is read as the official (libpng-based) ETH3D and Middlebury tools read it: a palette
    image through its colours, an alpha channel dropped, a 16-bit image scaled to 8 bits
    (``round(v * 255 / 65535)``), a 1-bit image as 0/255; an RGB image must be gray (equal channels).

    Args:
        path: a PNG holding only the gray values 255 (non-occluded), 128 (occluded) and 0 (unknown).

    Returns:
        ``(nonocc, known)``: bool ``(H, W)`` arrays, ``value == 255`` and ``value != 0``.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: if it is not a readable image, is not gray, or holds other values.

    Examples:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/mask0nocc.png"
        >>> write_occlusion_mask(path, np.array([[True, False, False]]), known=np.array([[True, True, False]]))
        >>> read_occlusion_mask(path)
        (array([[ True, False, False]]), array([[ True,  True, False]]))
    """
    img = _load_pil(path)
    raw = _gray8(Path(path), img)
    found = np.unique(raw)
    bad = sorted(set(found.tolist()) - {0, 128, 255})
    if bad:
        raise FormatError(
            f"{Path(path)}: an occlusion mask holds only 0 (unknown), 128 (occluded) and 255 (non-occluded), "
            f"found also {bad[:5]}"
        )
    return raw == 255, raw != 0


def write_occlusion_mask(path: PathLike, nonocc: Any, known: Any = None) -> None:
    """Write an occlusion mask (255 non-occluded, 128 occluded, 0 unknown), atomically.

    Args:
        path: destination ``.png``; its folder must exist.
        nonocc: bool ``(H, W)`` mask of the non-occluded pixels.
        known: bool ``(H, W)`` mask of the pixels with ground truth (all by default); a pixel that
            is not known is written 0 whatever ``nonocc`` says.

    Raises:
        ValueError: if the masks differ in shape.
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile, numpy as np
        >>> write_occlusion_mask(tempfile.mkdtemp() + "/m.png", np.ones((2, 2), dtype=bool))
    """
    n = _as_2d("write_occlusion_mask: nonocc", nonocc).astype(bool)
    k = np.ones_like(n) if known is None else _as_2d("write_occlusion_mask: known", known).astype(bool)
    if k.shape != n.shape:
        raise ValueError(f"write_occlusion_mask: known has shape {k.shape}, nonocc {n.shape}")
    raw = np.where(k, np.where(n, 255, 128), 0).astype(np.uint8)
    _save_pil(path, Image.fromarray(raw, mode="L"))


# --------------------------------------------------------------------------------------------- images


def _png_is_16bit_colour(path: PathLike) -> bool:
    # IHDR: 8-byte signature, chunk length and type, width, height, then bit depth and colour type.
    with open(path, "rb") as f:
        head = f.read(26)
    return len(head) == 26 and head[12:16] == b"IHDR" and head[24] == 16 and head[25] in (2, 4, 6)


def _read_png16_colour(path: PathLike) -> Tensor:
    import cv2

    raw = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 3 or raw.shape[2] not in (2, 3, 4):
        got = "nothing" if raw is None else f"{raw.dtype} array of shape {raw.shape}"
        raise FormatError(f"{Path(path)}: not a readable 16-bit colour PNG (OpenCV decoded {got})")
    # gray + alpha: gray repeated; BGR(A): reversed to RGB, alpha dropped
    rgb = np.repeat(raw[:, :, :1], 3, axis=2) if raw.shape[2] == 2 else raw[:, :, 2::-1]
    arr = rgb.astype(np.float32) / 65535.0
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


def read_image(path: PathLike) -> Tensor:
    """Read an image file as a float32 RGB tensor in ``[0, 1]``.

    8-bit files are divided by 255, 16-bit grayscale files by 65535; grayscale (ETH3D) is repeated
    to three channels; palette, alpha and other modes are converted to RGB by Pillow (the alpha
    channel is dropped). 16-bit-per-channel colour PNGs (which Pillow would cut to their high bytes)
    are decoded with OpenCV and divided by 65535, so no bit is lost.

    Args:
        path: an image file Pillow can read (PNG, JPEG, PPM, WebP, ...).

    Returns:
        float32 tensor of shape ``(3, H, W)``.

    Raises:
        FileNotFoundError: if the file does not exist.
        FormatError: if it is not a readable image or holds floating-point samples.

    Examples:
        >>> import tempfile, torch
        >>> path = tempfile.mkdtemp() + "/im0.png"
        >>> write_image(path, torch.tensor([[[0.0, 1.0]]]))  # (1, H, W): written as grayscale
        >>> read_image(path)
        tensor([[[0., 1.]],
        <BLANKLINE>
                [[0., 1.]],
        <BLANKLINE>
                [[0., 1.]]])
    """
    img = _load_pil(path)
    if img.format == "PNG" and _png_is_16bit_colour(path):
        return _read_png16_colour(path)
    if img.mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
        raw = np.asarray(img).astype(np.int64)
        if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
            raise FormatError(f"{Path(path)}: 32-bit integer image with values outside [0, 65535]")
        gray = raw.astype(np.float32) / 65535.0
        arr = np.repeat(gray[:, :, None], 3, axis=2)
    elif img.mode == "F":
        raise FormatError(f"{Path(path)}: floating-point image files are not supported; expected 8- or 16-bit")
    elif img.mode in ("L", "1", "LA", "La"):
        gray = np.asarray(img.convert("L")).astype(np.float32) / 255.0
        arr = np.repeat(gray[:, :, None], 3, axis=2)
    else:
        arr = np.asarray(img.convert("RGB")).astype(np.float32) / 255.0
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


def write_image(path: PathLike, image: Any) -> None:
    """Write a float image in ``[0, 1]`` as an 8-bit PNG, atomically (values are rounded and clipped).

    Args:
        path: destination ``.png``; its folder must exist.
        image: tensor or array ``(3, H, W)`` (RGB) or ``(1, H, W)`` / ``(H, W)`` (grayscale).

    Raises:
        ValueError: for another shape.
        FileNotFoundError: if the destination folder does not exist.

    Examples:
        >>> import tempfile, torch
        >>> write_image(tempfile.mkdtemp() + "/im.png", torch.rand(3, 4, 5))
    """
    a = image.detach().cpu().numpy() if isinstance(image, Tensor) else np.asarray(image)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[0] not in (1, 3):
        raise ValueError(f"write_image({path}): expected (3, H, W), (1, H, W) or (H, W), got shape {a.shape}")
    u8 = np.clip(np.rint(a.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    img = Image.fromarray(u8[0], mode="L") if u8.shape[0] == 1 else Image.fromarray(u8.transpose(1, 2, 0), mode="RGB")
    _save_pil(path, img)
