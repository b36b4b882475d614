from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from torch.utils.data import default_collate

from data_loaders import (
    META_KEYS,
    ETH3DDataset,
    Kitti2012Dataset,
    Kitti2015Dataset,
    MiddEval3Dataset,
    Middlebury2014Dataset,
    MotorcycleDataset,
    SceneFlowDataset,
    SyntheticStereoDataset,
    get_dataset,
    list_datasets,
)
from kstereo.types import collate_samples

NAMES = [
    "sceneflow",
    "things",
    "monkaa",
    "driving",
    "kitti2012",
    "kitti2015",
    "eth3d",
    "middlebury_F",
    "middlebury_H",
    "middlebury_Q",
    "middlebury2014",
    "motorcycle",
    "aloe",
    "synthetic",
]


def test_names() -> None:
    assert set(NAMES) <= set(list_datasets())
    assert list_datasets() == sorted(list_datasets())


@pytest.mark.parametrize(
    ("name", "kind", "cls", "length"),
    [
        ("sceneflow", "sceneflow", SceneFlowDataset, 10),
        ("things", "sceneflow", SceneFlowDataset, 6),
        ("monkaa", "sceneflow", SceneFlowDataset, 2),
        ("driving", "sceneflow", SceneFlowDataset, 2),
        ("kitti2012", "kitti2012", Kitti2012Dataset, 2),
        ("kitti2015", "kitti2015", Kitti2015Dataset, 2),
        ("eth3d", "eth3d", ETH3DDataset, 2),
        ("middlebury_F", "middlebury_F", MiddEval3Dataset, 2),
        ("middlebury_H", "middlebury_H", MiddEval3Dataset, 2),
        ("middlebury_Q", "middlebury_Q", MiddEval3Dataset, 2),
        ("middlebury2014", "middlebury2014", Middlebury2014Dataset, 2),
    ],
)
def test_get_dataset_on_fake_trees(fake_layout, name: str, kind: str, cls: type, length: int) -> None:
    layout = fake_layout(kind, num_frames=2)
    ds = get_dataset(name, layout.root, split="train")
    assert isinstance(ds, cls)
    assert len(ds) == length
    sample = ds[0]
    assert tuple(sample.meta) == META_KEYS
    assert sample.meta["split"] == "train"
    batch = default_collate([ds[0], ds[len(ds) - 1]])
    assert batch.left.shape[0] == 2
    assert batch.valid.dtype == torch.bool


def test_split_aliases_and_middlebury_alias(fake_layout) -> None:
    root = fake_layout("middlebury_H", num_frames=2).root
    a = get_dataset("middlebury", root, split="trainingH")
    b = get_dataset("middlebury_H", root, split="training")
    assert isinstance(a, MiddEval3Dataset)
    assert a.resolution == "H"
    assert len(a) == len(b) == 2
    assert get_dataset("middlebury", root, split="testH")[0].meta["split"] == "test"
    assert get_dataset("middlebury", root, resolution="H").resolution == "H"
    assert get_dataset("things", fake_layout("sceneflow", num_frames=2).root, split="test")[0].meta["split"] == "test"


def test_rootless_datasets() -> None:
    assert isinstance(get_dataset("motorcycle"), MotorcycleDataset)
    assert len(get_dataset("motorcycle", split="test")) == 1
    ds = get_dataset("synthetic", num_samples=3, height=16, width=24, seed=2, max_disparity=5)
    assert isinstance(ds, SyntheticStereoDataset)
    assert len(ds) == 3
    assert ds.height == 16
    test = get_dataset("synthetic", split="test", num_samples=3, height=16, width=24, seed=2, max_disparity=5)
    assert test[0].meta["split"] == "test"
    assert not torch.equal(test[0].left, ds[0].left)


def test_mixed_datasets_collate(fake_layout) -> None:
    kitti = get_dataset("kitti2015", fake_layout("kitti2015", num_frames=2).root)[0]
    synthetic = get_dataset("synthetic", num_samples=1, height=48, width=64, max_disparity=8)[0]
    eth = get_dataset("eth3d", fake_layout("eth3d", num_frames=2).root)[0]
    batch = collate_samples([kitti, synthetic, eth])
    assert batch.left.shape == (3, 3, 48, 64)
    assert batch.extras == {}
    assert batch.meta["dataset"] == ["kitti2015", "synthetic", "eth3d"]
    assert sorted(batch.meta) == sorted(META_KEYS)


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: get_dataset("kitti"), ValueError, "unknown dataset 'kitti'; available datasets: aloe, driving, eth3d"),
        (lambda: get_dataset("kitti2015"), ValueError, "dataset 'kitti2015' needs root="),
        (
            lambda: get_dataset("monkaa", "x", split="test"),
            ValueError,
            "dataset 'monkaa' has no split 'test'; its splits: train",
        ),
        (
            lambda: get_dataset("kitti2015", "x", pass_name="clean"),
            ValueError,
            "unknown option(s) pass_name; valid options: scenes, transform",
        ),
        (lambda: get_dataset("things", "x", subsets=("monkaa",)), ValueError, "unknown option(s) subsets"),
        (lambda: get_dataset("synthetic", max_disp=3), ValueError, "unknown option(s) max_disp"),
    ],
)
def test_errors(call, error: type, message: str) -> None:
    with pytest.raises(error, match=re.escape(message)):
        call()


def test_missing_root_names_path(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "KITTI"))):
        get_dataset("kitti2015", tmp_path / "KITTI")


def test_names_are_case_insensitive(fake_layout) -> None:
    # `kstereo bench --dataset middlebury_h` (the protocol's spelling) and `kstereo train --data middlebury_h:ROOT`
    # name the same dataset as get_dataset("middlebury_H")
    from data_loaders.registry import canonical_name

    root = fake_layout("middlebury_H", num_frames=2).root
    for name in ("middlebury_h", "middlebury_H", "MIDDLEBURY_H"):
        ds = get_dataset(name, root)
        assert isinstance(ds, MiddEval3Dataset)
        assert ds.resolution == "H"
        assert len(ds) == 2
        assert ds[0].meta["dataset"] == "middlebury_H"
    assert canonical_name("Kitti2015") == "kitti2015"
    assert canonical_name("middlebury") == "middlebury"
    assert canonical_name("Middlebury2014") == "middlebury2014"
    assert len({name.casefold() for name in list_datasets()}) == len(list_datasets())  # no two differ by case only
    with pytest.raises(
        ValueError, match=re.escape("unknown dataset 'middlebury_x'; available datasets: aloe, driving")
    ):
        get_dataset("middlebury_x", root)


def test_train_data_accepts_the_benchmark_spelling(fake_layout) -> None:
    from benchmark.training_data import build_training_data
    from kstereo.training import TrainConfig

    root = fake_layout("middlebury_H", num_frames=2).root
    datasets, _, _ = build_training_data(TrainConfig(data=(f"middlebury_h:{root}",), crop_size=(16, 32)))
    assert len(datasets) == 1
    assert isinstance(datasets[0], MiddEval3Dataset)
    assert datasets[0].resolution == "H"
