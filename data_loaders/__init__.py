"""Dataset loaders, file formats and synthetic stereo scenes for kstereo.

Every loader returns [`kstereo.types.StereoSample`][kstereo.types.StereoSample] objects with the same conventions
(images float32 ``(3, H, W)`` in ``[0, 1]``, positive left disparity ``(1, H, W)`` that is 0 where
invalid, bool ``valid`` / ``nonocc``) and the same ``meta`` keys (`META_KEYS`). Every dataset
class says whether its ground truth is dense (``dense_ground_truth``: Scene Flow and the synthetic
scenes) or sparse (KITTI, ETH3D, Middlebury), which picks the training augmentation.

- [`data_loaders.formats`][data_loaders.formats]: PFM, KITTI PNG, ``calib.txt``, occlusion masks, images.
- [`data_loaders.synthetic`][data_loaders.synthetic]: procedural scenes with exact ground truth.
- One module per dataset: [`sceneflow`][data_loaders.sceneflow], [`kitti`][data_loaders.kitti],
  [`eth3d`][data_loaders.eth3d], [`middlebury`][data_loaders.middlebury], [`motorcycle`][data_loaders.motorcycle]
  (the embedded evaluation pair), [`aloe`][data_loaders.aloe] (the embedded validation pair).
- [`data_loaders.fake_layouts`][data_loaders.fake_layouts]: small fake datasets in the official layouts.
- [`data_loaders.registry`][data_loaders.registry]: [`get_dataset`][data_loaders.registry.get_dataset] /
    [`list_datasets`][data_loaders.registry.list_datasets].
- [`data_loaders.batching`][data_loaders.batching]: [`make_dataloader`][data_loaders.batching.make_dataloader],
    [`seed_worker`][data_loaders.batching.seed_worker].

Examples:
    >>> import data_loaders
    >>> ds = data_loaders.get_dataset("synthetic", num_samples=2, height=16, width=32, max_disparity=6)
    >>> batch = next(iter(data_loaders.make_dataloader(ds, batch_size=2)))
    >>> batch.left.shape, batch.meta["dataset"]
    (torch.Size([2, 3, 16, 32]), ['synthetic', 'synthetic'])
"""

from __future__ import annotations

from data_loaders._base import META_KEYS, StereoDataset
from data_loaders.aloe import AloeDataset, load_aloe
from data_loaders.batching import make_dataloader, seed_worker
from data_loaders.eth3d import ETH3DDataset
from data_loaders.fake_layouts import FAKE_LAYOUT_KINDS, FakeLayout, write_fake_layout
from data_loaders.formats import (
    FormatError,
    MiddleburyCalib,
    read_image,
    read_kitti_disparity,
    read_kitti_obj_map,
    read_middlebury_calib,
    read_occlusion_mask,
    read_pfm,
    write_image,
    write_kitti_disparity,
    write_kitti_obj_map,
    write_middlebury_calib,
    write_occlusion_mask,
    write_pfm,
)
from data_loaders.kitti import Kitti2012Dataset, Kitti2015Dataset
from data_loaders.middlebury import MiddEval3Dataset, Middlebury2014Dataset
from data_loaders.motorcycle import MOTORCYCLE_CALIB, MotorcycleDataset, load_motorcycle
from data_loaders.registry import get_dataset, list_datasets
from data_loaders.sceneflow import SceneFlowDataset
from data_loaders.synthetic import SyntheticScene, SyntheticStereoDataset, make_scene, render_scene

__all__ = [
    "FAKE_LAYOUT_KINDS",
    "META_KEYS",
    "MOTORCYCLE_CALIB",
    "AloeDataset",
    "ETH3DDataset",
    "FakeLayout",
    "FormatError",
    "Kitti2012Dataset",
    "Kitti2015Dataset",
    "MiddEval3Dataset",
    "Middlebury2014Dataset",
    "MiddleburyCalib",
    "MotorcycleDataset",
    "SceneFlowDataset",
    "StereoDataset",
    "SyntheticScene",
    "SyntheticStereoDataset",
    "get_dataset",
    "list_datasets",
    "load_aloe",
    "load_motorcycle",
    "make_dataloader",
    "make_scene",
    "read_image",
    "read_kitti_disparity",
    "read_kitti_obj_map",
    "read_middlebury_calib",
    "read_occlusion_mask",
    "read_pfm",
    "render_scene",
    "seed_worker",
    "write_fake_layout",
    "write_image",
    "write_kitti_disparity",
    "write_kitti_obj_map",
    "write_middlebury_calib",
    "write_occlusion_mask",
    "write_pfm",
]
