"""Datasets by name: ``get_dataset("kitti2015", root, split="train")`` and ``list_datasets()``.

The names are what the command line and the configs use (``--dataset kitti2015 --root PATH``).
Names are case-insensitive (``middlebury_h``, the benchmark protocol's spelling, is ``middlebury_H``).
Split names are canonical (``"train"``, ``"test"``, ...); ``"training"`` / ``"testing"`` are
accepted as aliases everywhere. ``motorcycle``, ``aloe`` and ``synthetic`` need no root.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from torch.utils.data import Dataset

from data_loaders.aloe import AloeDataset
from data_loaders.eth3d import ETH3DDataset
from data_loaders.formats import PathLike
from data_loaders.kitti import Kitti2012Dataset, Kitti2015Dataset
from data_loaders.middlebury import MiddEval3Dataset, Middlebury2014Dataset
from data_loaders.motorcycle import MotorcycleDataset
from data_loaders.pairs import UnlabeledPairsDataset
from data_loaders.sceneflow import SceneFlowDataset
from data_loaders.synthetic import SCENE_OPTIONS, SyntheticStereoDataset, parse_scene_options
from kstereo.types import StereoSample

__all__ = ["DatasetEntry", "canonical_name", "get_dataset", "list_datasets"]


@dataclass(frozen=True)
class DatasetEntry:
    """A registered dataset: how to build it, its splits and a one-line description.

    Examples:
        >>> from data_loaders.registry import _ENTRIES
        >>> _ENTRIES["kitti2015"].splits, _ENTRIES["motorcycle"].needs_root
        (('train', 'test'), False)
    """

    name: str
    build: Callable[..., Dataset[StereoSample]]
    cls: type
    splits: tuple[str, ...]
    needs_root: bool
    description: str
    fixed: tuple[str, ...] = ()


def _sceneflow(subsets: tuple[str, ...] | None) -> Callable[..., Dataset[StereoSample]]:
    def build(root: PathLike, split: str, **kw: Any) -> Dataset[StereoSample]:
        return SceneFlowDataset(root, split, subsets=subsets, **kw)

    return build


def _middeval3(resolution: str | None) -> Callable[..., Dataset[StereoSample]]:
    def build(root: PathLike, split: str, **kw: Any) -> Dataset[StereoSample]:
        res = resolution
        for prefix in ("training", "test"):
            # "trainingH" / "testQ": MiddEval3's own folder names carry the resolution.
            if resolution is None and split.startswith(prefix) and split[len(prefix) :] in ("F", "H", "Q"):
                res, split = split[len(prefix) :], prefix
        if res is None:
            res = kw.pop("resolution", "F")
        return MiddEval3Dataset(root, split, resolution=res, **kw)

    return build


def _motorcycle(root: PathLike | None, split: str, **kw: Any) -> Dataset[StereoSample]:
    return MotorcycleDataset(**kw)


def _aloe(root: PathLike | None, split: str, **kw: Any) -> Dataset[StereoSample]:
    return AloeDataset(**kw)


def _synthetic(
    root: PathLike | None,
    split: str,
    num_samples: int = 1000,
    height: int = 256,
    width: int = 512,
    seed: int = 0,
    **kw: Any,
) -> Dataset[StereoSample]:
    # The "root" of a synthetic spec holds its scene options: synthetic:world=v2,max_disparity=48.
    spec = parse_scene_options(os.fspath(root)) if root is not None and os.fspath(root) else {}
    twice = sorted(set(spec) & set(kw))
    if twice:
        raise ValueError(f"dataset 'synthetic': option(s) {', '.join(twice)} given both in the spec and as arguments")
    kw = {**spec, **kw}
    kw.setdefault("max_disparity", 64.0)
    return SyntheticStereoDataset(num_samples, height, width, seed=seed, split=split, **kw)


_ENTRIES: dict[str, DatasetEntry] = {}


def _register(entry: DatasetEntry) -> None:
    _ENTRIES[entry.name] = entry


_register(
    DatasetEntry(
        "sceneflow",
        _sceneflow(None),
        SceneFlowDataset,
        ("train", "test"),
        True,
        "Scene Flow: FlyingThings3D + Monkaa + Driving (test: FlyingThings3D TEST)",
    )
)
_register(
    DatasetEntry(
        "things", _sceneflow(("things",)), SceneFlowDataset, ("train", "test"), True, "FlyingThings3D", ("subsets",)
    )
)
_register(DatasetEntry("monkaa", _sceneflow(("monkaa",)), SceneFlowDataset, ("train",), True, "Monkaa", ("subsets",)))
_register(
    DatasetEntry("driving", _sceneflow(("driving",)), SceneFlowDataset, ("train",), True, "Driving", ("subsets",))
)
_register(DatasetEntry("kitti2012", Kitti2012Dataset, Kitti2012Dataset, ("train", "test"), True, "KITTI 2012 stereo"))
_register(DatasetEntry("kitti2015", Kitti2015Dataset, Kitti2015Dataset, ("train", "test"), True, "KITTI 2015 stereo"))
_register(DatasetEntry("eth3d", ETH3DDataset, ETH3DDataset, ("train", "test"), True, "ETH3D two-view (grayscale)"))
for _res, _words in (("F", "full"), ("H", "half"), ("Q", "quarter")):
    _register(
        DatasetEntry(
            f"middlebury_{_res}",
            _middeval3(_res),
            MiddEval3Dataset,
            ("train", "test"),
            True,
            f"Middlebury MiddEval3, {_words} resolution",
            ("resolution",),
        )
    )
_register(
    DatasetEntry(
        "middlebury",
        _middeval3(None),
        MiddEval3Dataset,
        ("train", "test", "trainingF", "trainingH", "trainingQ", "testF", "testH", "testQ"),
        True,
        "Middlebury MiddEval3; resolution from the split (trainingH, ...) or resolution= (default F)",
    )
)
_register(
    DatasetEntry(
        "middlebury2014",
        Middlebury2014Dataset,
        Middlebury2014Dataset,
        ("train", "additional", "all"),
        True,
        "Middlebury 2014 (perfect/imperfect, im1/im1E/im1L)",
    )
)
_register(
    DatasetEntry(
        "motorcycle",
        _motorcycle,
        MotorcycleDataset,
        ("train", "test"),
        False,
        "the Middlebury 2014 Motorcycle pair shipped with scikit-image (quarter size, no download)",
    )
)
_register(
    DatasetEntry(
        "aloe",
        _aloe,
        AloeDataset,
        ("train",),
        False,
        "the Middlebury 2006 Aloe pair embedded in data_loaders, the validation pair (scale 0.5 by default, 1.0, 1/3)",
    )
)
_register(
    DatasetEntry(
        "synthetic",
        _synthetic,
        SyntheticStereoDataset,
        ("train", "test"),
        False,
        "procedural scenes with exact ground truth (num_samples, height, width, seed, scene options)",
    )
)
_register(
    DatasetEntry(
        "pairs",
        UnlabeledPairsDataset,
        UnlabeledPairsDataset,
        ("train",),
        True,
        "a folder of rectified pairs without ground truth: left/ + right/, *_left/*_right or im0/im1",
    )
)


def list_datasets() -> list[str]:
    """The registered dataset names, sorted.

    Examples:
        >>> list_datasets()[:4]
        ['aloe', 'driving', 'eth3d', 'kitti2012']
    """
    return sorted(_ENTRIES)


def canonical_name(name: str) -> str:
    """The registered spelling of a dataset name; names are case-insensitive.

    ``middlebury_h`` (the benchmark protocol's spelling) and ``middlebury_H`` (the dataset's) are the same
    dataset, and so are ``KITTI2015`` and ``kitti2015``.

    Raises:
        ValueError: for an unknown name (the message lists the registered ones).

    Examples:
        >>> canonical_name("middlebury_h"), canonical_name("KITTI2015")
        ('middlebury_H', 'kitti2015')
    """
    if name in _ENTRIES:
        return name
    folded = {key.casefold(): key for key in _ENTRIES}
    if isinstance(name, str) and name.casefold() in folded:
        return folded[name.casefold()]
    raise ValueError(f"unknown dataset {name!r}; available datasets: {', '.join(list_datasets())} (in any case)")


def _options(entry: DatasetEntry) -> set[str]:
    names = set(inspect.signature(entry.cls).parameters) - {"self", "root", "split", *entry.fixed}
    if entry.name == "synthetic":
        names = (names - {"scene_kwargs"}) | set(SCENE_OPTIONS)
    return names


def get_dataset(name: str, root: PathLike | None = None, split: str = "train", **kwargs: Any) -> Dataset[StereoSample]:
    """Build a dataset by name.

    Args:
        name: one of [`list_datasets`][data_loaders.registry.list_datasets], in any case: ``sceneflow``, ``things``,
            ``monkaa``, ``driving``, ``kitti2012``, ``kitti2015``, ``eth3d``, ``middlebury_F``, ``middlebury_H``,
            ``middlebury_Q`` (also ``middlebury_f/h/q``), ``middlebury`` (MiddEval3, resolution from a
            split such as ``"trainingH"``), ``middlebury2014``, ``motorcycle``, ``aloe``, ``synthetic``.
        root: the dataset folder (not needed for ``motorcycle``, ``aloe`` and ``synthetic``; for ``synthetic`` it may
            hold scene options, ``"world=v2,max_disparity=48"``, parsed by
            [`parse_scene_options`][data_loaders.synthetic.parse_scene_options]).
        split: the split (``"train"``, ``"test"``, ...; see each dataset class).
        **kwargs: further arguments of the dataset class (``pass_name=``, ``transform=``, ...; for ``aloe``:
            ``scale`` (0.5, 1.0 or 1/3);
            for ``synthetic``: ``num_samples`` (1000), ``height`` (256), ``width`` (512), ``seed``
            and the [`make_scene`][data_loaders.synthetic.make_scene] options, ``max_disparity`` 64 by default).

    Returns:
        A map-style ``torch.utils.data.Dataset`` of [`StereoSample`][kstereo.types.StereoSample].

    Raises:
        ValueError: for an unknown name, split or option (the message lists the valid ones), or a
            missing ``root``.
        FileNotFoundError: if the root or a file of the layout is missing.

    Examples:
        >>> ds = get_dataset("synthetic", num_samples=3, height=32, width=48, max_disparity=8)
        >>> len(ds), ds[0].left.shape
        (3, torch.Size([3, 32, 48]))
        >>> get_dataset("motorcycle")[0].meta["scene"]
        'Motorcycle'
    """
    entry = _ENTRIES[canonical_name(name)]
    canonical = {"training": "train", "testing": "test"}.get(split, split)
    if canonical not in entry.splits:
        raise ValueError(f"dataset {name!r} has no split {split!r}; its splits: {', '.join(entry.splits)}")
    unknown = sorted(set(kwargs) - _options(entry))
    if unknown:
        raise ValueError(
            f"dataset {name!r}: unknown option(s) {', '.join(unknown)}; "
            f"valid options: {', '.join(sorted(_options(entry)))}"
        )
    if entry.needs_root and root is None:
        raise ValueError(f"dataset {name!r} needs root=<the dataset folder>")
    return entry.build(root, canonical, **kwargs)
