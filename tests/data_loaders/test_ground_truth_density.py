"""Every dataset says whether its ground truth is dense (``dense_ground_truth``), and the data agree."""

from __future__ import annotations

import pytest

from data_loaders import (
    FAKE_LAYOUT_KINDS,
    AloeDataset,
    ETH3DDataset,
    Kitti2012Dataset,
    Kitti2015Dataset,
    MiddEval3Dataset,
    Middlebury2014Dataset,
    MotorcycleDataset,
    SceneFlowDataset,
    StereoDataset,
    SyntheticStereoDataset,
    get_dataset,
    list_datasets,
)

DENSE = {SceneFlowDataset: True, SyntheticStereoDataset: True}
SPARSE = {
    Kitti2012Dataset: False,
    Kitti2015Dataset: False,
    ETH3DDataset: False,
    MiddEval3Dataset: False,
    Middlebury2014Dataset: False,
    MotorcycleDataset: False,
    AloeDataset: False,
}


def test_base_class_default_is_sparse() -> None:
    # The sparse augmentation never interpolates the ground truth, so it is right for either kind.
    assert StereoDataset.dense_ground_truth is False


@pytest.mark.parametrize(("cls", "dense"), [*DENSE.items(), *SPARSE.items()], ids=lambda v: getattr(v, "__name__", v))
def test_dataset_classes_state_their_density(cls: type, dense: bool) -> None:
    assert cls.dense_ground_truth is dense
    owner = next(base for base in cls.__mro__ if "dense_ground_truth" in vars(base))
    assert owner is not StereoDataset  # stated by the dataset (or its family), not inherited from the default


def _open(name: str, fake_layout):
    if name in ("motorcycle", "aloe"):
        return get_dataset(name)
    if name == "synthetic":
        return get_dataset(name, num_samples=1, height=24, width=40, max_disparity=6)
    if name == "pairs":  # unlabeled pairs: the im0/im1 files of a Middlebury layout, no ground truth
        return get_dataset(name, fake_layout("middlebury_H", num_frames=1).root)
    kind = "sceneflow" if name in ("things", "monkaa", "driving") else name
    kind = "middlebury_H" if name == "middlebury" else kind
    assert kind in FAKE_LAYOUT_KINDS
    split = "trainingH" if name == "middlebury" else "train"
    return get_dataset(name, fake_layout(kind, num_frames=1).root, split=split)


@pytest.mark.parametrize("name", list_datasets())
def test_every_registered_dataset_has_the_attribute_and_its_data_agree(name: str, fake_layout) -> None:
    ds = _open(name, fake_layout)
    assert isinstance(ds.dense_ground_truth, bool)
    assert ds.dense_ground_truth is (type(ds) in DENSE)
    valid = ds[0].valid
    # Dense ground truth is known at every pixel of these samples; the sparse kinds have holes.
    assert bool(valid.all()) is ds.dense_ground_truth, float(valid.float().mean())
