"""Shared machinery of the dataset classes: split names, layout errors and docstrings, sample assembly."""

from __future__ import annotations

import os
import textwrap
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from data_loaders.formats import PathLike, read_image, read_middlebury_calib, read_occlusion_mask, read_pfm
from kstereo.types import StereoSample

__all__ = ["LAYOUT_MARKER", "META_KEYS", "OPTIONAL_DATA", "Frame", "StereoDataset", "Transform"]

#: The ``meta`` keys of every sample of every loader (same keys, so that datasets collate together):
#: ``dataset`` (str), ``scene`` (str, unique within the dataset), ``ndisp`` (int, 0 = unknown),
#: ``split`` (str, the canonical split name).
META_KEYS: tuple[str, ...] = ("dataset", "scene", "ndisp", "split")

Transform = Callable[[StereoSample], StereoSample]

#: What an optional file of a dataset feeds, the keys of `StereoDataset.unavailable`:
#: ``nonocc`` (occlusion masks: ``mask0nocc.png``, KITTI ``disp_noc*``), ``obj_map`` (KITTI 2015's
#: foreground masks), ``ndisp`` (``calib.txt``) and ``disparity_right`` (right-view ground truth).
OPTIONAL_DATA: tuple[str, ...] = ("nonocc", "obj_map", "ndisp", "disparity_right")

_SPLIT_ALIASES = {"training": "train", "testing": "test"}

#: A docstring line holding only this text is replaced by the class's `StereoDataset.LAYOUT` tree.
LAYOUT_MARKER = "{LAYOUT}"


def _render_layout(doc: str, layout: str) -> str:
    """``doc`` with each `LAYOUT_MARKER` line replaced by the ``layout`` tree, at that line's indentation."""
    tree = textwrap.dedent(layout).strip("\n").splitlines()
    lines: list[str] = []
    for line in doc.splitlines():
        if line.strip() == LAYOUT_MARKER:
            indent = line[: len(line) - len(line.lstrip())]
            lines.extend(indent + row if row else row for row in tree)
        else:
            lines.append(line)
    return "\n".join(lines) + ("\n" if doc.endswith("\n") else "")


@dataclass(frozen=True)
class Frame:
    """The files of one frame of a file-based dataset; ``None`` where it has none (or the dataset uses none).

    Attributes:
        scene: the frame's ``meta["scene"]``.
        left: the left image.
        right: the right image.
        disparity: the left ground truth.
        nonocc_mask: an occlusion mask (``mask0nocc.png``: 255 non-occluded), read as ``nonocc``.
        disparity_right: the right-view ground truth.
        calib: the Middlebury-format ``calib.txt`` that gives ``meta["ndisp"]``.
    """

    scene: str
    left: Path
    right: Path
    disparity: Path | None = None
    nonocc_mask: Path | None = None
    disparity_right: Path | None = None
    calib: Path | None = None


class StereoDataset(Dataset[StereoSample]):
    """Base class of the file-based datasets: a list of frames, each loaded as a `StereoSample`.

    Subclasses fill ``self.frames`` in ``__init__`` (checking that every file exists) and implement
    ``_load(frame)``, which may read a `Frame`'s files with ``_finish``. ``LAYOUT`` holds the directory
    tree quoted by the errors; a line ``{LAYOUT}`` in a subclass's docstring is replaced by that tree
    when the class is created, so that the tree is written once.

    Only the images and the left ground truth are required. A file that feeds something else (an
    occlusion mask, KITTI's ``obj_map``, ``calib.txt``, the right-view ground truth; see
    `OPTIONAL_DATA`) may be missing: the dataset then warns once (a ``UserWarning`` naming
    how many frames lack it and the first path), loads none of that kind for any frame, so that
    every sample has the same fields, and records why in `unavailable`. Evaluation protocols
    read it to drop the regions or filters that need the data.

    Examples:
        >>> from data_loaders import Kitti2015Dataset
        >>> issubclass(Kitti2015Dataset, StereoDataset)
        True
        >>> try:
        ...     Kitti2015Dataset("no/such/folder")
        ... except FileNotFoundError as err:
        ...     print(str(err).splitlines()[0])
        Kitti2015Dataset: the dataset root no/such/folder does not exist or is not a folder; expected the layout
    """

    #: Directory tree of the dataset, quoted in the errors.
    LAYOUT: str = ""
    #: Value of ``meta["dataset"]``.
    NAME: str = ""
    #: Whether the ground truth is dense: rendered, known at every pixel but the non-finite ones, so
    #: that resampling may interpolate it (Scene Flow, the synthetic scenes). ``False`` for measured
    #: ground truth with holes (LiDAR, laser scans, structured light: KITTI, ETH3D, Middlebury), which
    #: augmentation must scatter, never interpolate. ``False`` is the default: right for either kind.
    dense_ground_truth: bool = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__doc__ is not None and LAYOUT_MARKER in cls.__doc__:
            cls.__doc__ = _render_layout(cls.__doc__, cls.LAYOUT)

    def __init__(self, root: PathLike, split: str, splits: Sequence[str], transform: Transform | None) -> None:
        self.root = Path(os.fspath(root))
        self.split = self._canonical_split(split, splits)
        self.transform = transform
        self.frames: list[Any] = []
        #: ``{kind: reason}`` for the optional data (`OPTIONAL_DATA`) that this dataset does not provide.
        self.unavailable: dict[str, str] = {}
        if not self.root.is_dir():
            raise self.layout_error(f"the dataset root {self.root} does not exist or is not a folder")

    @classmethod
    def _canonical_split(cls, split: str, splits: Sequence[str]) -> str:
        canonical = _SPLIT_ALIASES.get(split, split)
        if canonical not in splits:
            raise ValueError(f"{cls.__name__}: unknown split {split!r}; expected one of {', '.join(map(repr, splits))}")
        return canonical

    @classmethod
    def layout_error(cls, what: str) -> FileNotFoundError:
        """A FileNotFoundError saying what is missing and quoting the expected layout."""
        layout = textwrap.indent(textwrap.dedent(cls.LAYOUT).strip("\n"), "    ")
        return FileNotFoundError(f"{cls.__name__}: {what}; expected the layout\n{layout}")

    def require(self, *paths: Path) -> None:
        """Raise a layout error for the first of ``paths`` that is not a file."""
        for p in paths:
            if not p.is_file():
                raise self.layout_error(f"missing file {p}")

    def require_dir(self, path: Path) -> Path:
        """Return ``path`` if it is a folder, else raise a layout error naming it."""
        if not path.is_dir():
            raise self.layout_error(f"missing folder {path}")
        return path

    def missing_optional(self, kind: str, paths: Sequence[Path | None], consequence: str) -> bool:
        """Whether any of ``paths`` (one optional file per frame; ``None`` = not expected) is missing.

        If some are, warn once, naming how many frames lack it and the first missing path, and record
        the reason under ``self.unavailable[kind]``; the caller then loads that kind for no frame.

        Args:
            kind: one of `OPTIONAL_DATA`.
            paths: the optional file of each frame.
            consequence: what the dataset does without it, for the message.
        """
        if kind not in OPTIONAL_DATA:
            raise ValueError(f"unknown optional data {kind!r}; expected one of {', '.join(OPTIONAL_DATA)}")
        expected = [p for p in paths if p is not None]
        missing = [p for p in expected if not p.is_file()]
        if not missing:
            return False
        reason = f"{missing[0].name} missing for {len(missing)} of {len(expected)} frames (first: {missing[0]})"
        self.unavailable[kind] = reason
        warnings.warn(f"{type(self).__name__}: {reason}; {consequence}", UserWarning, stacklevel=3)
        return True

    def select_scenes(self, names: Sequence[str], scenes: Sequence[str] | None) -> list[str]:
        """``names`` restricted to ``scenes`` (kept in the order of ``names``), or all of them for ``None``.

        Raises:
            ValueError: if ``scenes`` names a scene that is not among ``names`` (the message lists them),
                or selects none.
        """
        if scenes is None:
            return list(names)
        if isinstance(scenes, str):
            scenes = [scenes]
        unknown = [s for s in scenes if s not in names]
        if unknown:
            raise ValueError(
                f"{type(self).__name__}: unknown scene(s) {', '.join(map(repr, unknown))} in {self.root} "
                f"(split {self.split!r}); available: {', '.join(names)}"
            )
        wanted = set(scenes)
        selected = [n for n in names if n in wanted]
        if not selected:
            raise ValueError(f"{type(self).__name__}: the scene list selects no scene")
        return selected

    def no_frames(self, where: Path, pattern: str) -> FileNotFoundError:
        """The error for a folder without any frame."""
        return self.layout_error(f"no frames matching {pattern!r} in {where}")

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> StereoSample:
        if not -len(self.frames) <= index < len(self.frames):
            raise IndexError(f"{type(self).__name__}: index {index} out of range for {len(self.frames)} frames")
        sample = self._load(self.frames[index])
        return self.transform(sample) if self.transform is not None else sample

    def _load(self, frame: Any) -> StereoSample:
        raise NotImplementedError

    def meta(self, scene: str, ndisp: int = 0) -> dict[str, Any]:
        """The sample meta with the keys of `META_KEYS`."""
        return {"dataset": self.NAME, "scene": scene, "ndisp": int(ndisp), "split": self.split}

    def _finish(
        self,
        frame: Frame,
        disparity: np.ndarray | None = None,
        *,
        valid: np.ndarray | None = None,
        nonocc: np.ndarray | None = None,
        disparity_right: np.ndarray | None = None,
        extras: dict[str, torch.Tensor] | None = None,
    ) -> StereoSample:
        """The sample of ``frame``: reads its images, ``calib.txt`` and occlusion mask, and assembles the rest.

        Args:
            frame: the frame's files.
            disparity: ``(H, W)`` left ground truth read from ``frame.disparity``; ``None``: none (a test
                frame: ``valid`` all false).
            valid: the pixels with ground truth; ``None``: the finite ones.
            nonocc: the non-occluded pixels, for a frame without ``nonocc_mask``; ``None``: all.
            disparity_right: ``(H, W)`` right-view ground truth read from ``frame.disparity_right``, of either
                sign: its absolute value, 0 where non-finite, goes to ``extras["disparity_right"]`` and its
                finite pixels to ``extras["valid_right"]``.
            extras: further extras.

        Raises:
            ValueError: if the mask or the right-view ground truth differs in size from the disparity (naming
                both files), or anything from the images (see `make_sample`).
        """
        left, right = read_image(frame.left), read_image(frame.right)
        meta = self.meta(frame.scene, 0 if frame.calib is None else read_middlebury_calib(frame.calib).ndisp)
        if disparity is None:
            return make_sample(left, right, meta, extras=extras, source=frame.left)
        source = frame.disparity if frame.disparity is not None else frame.left
        if frame.nonocc_mask is not None:
            nonocc, _ = read_occlusion_mask(frame.nonocc_mask)
            check_same_size((source, disparity), (frame.nonocc_mask, nonocc))
        if disparity_right is not None:
            check_same_size((source, disparity), (frame.disparity_right or source, disparity_right))
            finite = np.isfinite(disparity_right)
            extras = {
                **(extras or {}),
                "disparity_right": as_map(np.where(finite, np.abs(disparity_right), 0).astype(np.float32)),
                "valid_right": as_map(finite),
            }
        return make_sample(left, right, meta, disparity, valid, nonocc, extras=extras, source=source)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, frames={len(self.frames)})"


class EmbeddedPairDataset(Dataset[StereoSample]):
    """A one-sample dataset of a real pair embedded in the package; a subclass says how to load it (`_load`).

    Args:
        transform: optional callable applied to the sample.
    """

    #: structured-light ground truth with unknown pixels (see `StereoDataset.dense_ground_truth`).
    dense_ground_truth: bool = False

    def __init__(self, transform: Transform | None = None) -> None:
        self.transform = transform

    def __len__(self) -> int:
        return 1

    def _load(self) -> StereoSample:
        raise NotImplementedError

    def __getitem__(self, index: int) -> StereoSample:
        if index not in (0, -1):
            raise IndexError(f"{type(self).__name__}: index {index} out of range for 1 sample")
        sample = self._load()
        return self.transform(sample) if self.transform is not None else sample


def as_map(array: np.ndarray) -> torch.Tensor:
    """An (H, W) array as a (1, H, W) tensor (float32 for floats, bool for masks)."""
    t = torch.from_numpy(np.ascontiguousarray(array))
    if t.is_floating_point():
        t = t.to(torch.float32)
    return t.unsqueeze(0)


def read_pfm_disparity(path: Path) -> np.ndarray:
    """A one-channel (``Pf``) PFM disparity map, ``(H, W)``; a colour (``PF``) file is an error naming it."""
    disp = read_pfm(path)
    if disp.ndim != 2:
        raise ValueError(f"{path}: expected a one-channel (Pf) disparity, got shape {disp.shape}")
    return disp


def check_same_size(*items: tuple[Path, np.ndarray]) -> None:
    """Raise a ValueError naming both files when arrays read from them differ in (H, W)."""
    (first_path, first), *rest = items
    for path, arr in rest:
        if arr.shape[:2] != first.shape[:2]:
            raise ValueError(f"{path} has size {arr.shape[:2]}, but {first_path} has size {first.shape[:2]}")


def make_sample(
    left: torch.Tensor,
    right: torch.Tensor,
    meta: dict[str, Any],
    disparity: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    nonocc: np.ndarray | None = None,
    extras: dict[str, torch.Tensor] | None = None,
    source: Path | None = None,
) -> StereoSample:
    """Assemble a sample from loaded arrays, checking that the sizes agree (naming ``source``).

    A missing ``valid`` is the finite pixels of ``disparity``, a missing ``nonocc`` all true, a missing
    ``disparity`` zeros with ``valid`` all false (as [`StereoSample.create`][kstereo.types.StereoSample.create]).
    """
    size = tuple(left.shape[-2:])
    where = f" ({source})" if source is not None else ""
    if tuple(right.shape[-2:]) != size:
        raise ValueError(f"left and right images differ in size: {size} and {tuple(right.shape[-2:])}{where}")
    for name, arr in (("disparity", disparity), ("valid", valid), ("nonocc", nonocc)):
        if arr is not None and tuple(arr.shape) != size:
            raise ValueError(f"{name} of size {tuple(arr.shape)} does not match the images' {size}{where}")
    for name, t in (extras or {}).items():
        if tuple(t.shape[-2:]) != size:
            raise ValueError(f"{name} of size {tuple(t.shape[-2:])} does not match the images' {size}{where}")
    return StereoSample.create(
        left,
        right,
        None if disparity is None else as_map(disparity),
        valid=None if valid is None else as_map(valid),
        nonocc=None if nonocc is None else as_map(nonocc),
        meta=meta,
        extras=extras,
    )
