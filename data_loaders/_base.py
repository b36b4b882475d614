"""Shared machinery of the dataset classes: split names, layout errors, sample assembly."""

from __future__ import annotations

import os
import textwrap
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from data_loaders.formats import PathLike
from kstereo.types import StereoSample

__all__ = ["META_KEYS", "OPTIONAL_DATA", "StereoDataset", "Transform"]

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


class StereoDataset(Dataset[StereoSample]):
    """Base class of the file-based datasets: a list of frames, each loaded as a `StereoSample`.

    Subclasses fill ``self.frames`` in ``__init__`` (checking that every file exists) and implement
    ``_load(frame)``. ``LAYOUT`` holds the directory tree quoted by the errors.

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

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, frames={len(self.frames)})"


def as_map(array: np.ndarray) -> torch.Tensor:
    """An (H, W) array as a (1, H, W) tensor (float32 for floats, bool for masks)."""
    t = torch.from_numpy(np.ascontiguousarray(array))
    if t.is_floating_point():
        t = t.to(torch.float32)
    return t.unsqueeze(0)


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
    """Assemble a sample from loaded arrays, checking that the sizes agree (naming ``source``)."""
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
