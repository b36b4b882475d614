"""Training data: weighted mixing of datasets, a deterministic sharded sample stream, seeded samples.

The training stream is a pure function of the seed and the position in the stream, so that a
resumed run sees exactly the samples an uninterrupted one would, and so that ``N`` processes of a
distributed run together see the same global batches as one process:

- [`MixedSampler`][kstereo.training.data.MixedSampler] yields ``(dataset, index, sample_seed)`` keys. Epoch ``e`` of the
  stream (``epoch_size`` positions) holds ``round(epoch_size * w_i / sum(w))`` samples of dataset ``i``,
  drawn without replacement (cycling through the dataset when it is smaller), and is shuffled with a
  generator seeded by ``(seed, e)``. Process ``r`` of ``W`` takes positions ``r, r + W, r + 2W, ...``
  like `DistributedSampler`, so the union of the processes' step-``s`` batches
  is positions ``s B .. (s + 1) B - 1`` of the stream, ``B`` the global batch size.
- [`MixedDataset`][kstereo.training.data.MixedDataset] loads a key's sample and applies its dataset's transform with
  every random generator (torch, numpy, python) seeded by the key's ``sample_seed`` and restored afterwards, so the
  augmentation of a sample does not depend on the process, the worker or what ran before.
- [`training_transform`][kstereo.training.data.training_transform] is RAFT-Stereo's augmentation for a dataset's kind of
  ground truth, told by its ``dense_ground_truth`` attribute (the ``data_loaders`` datasets have it).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from kstereo.types import StereoSample, collate_samples

__all__ = [
    "MixedDataset",
    "MixedSampler",
    "SampleKey",
    "collate_training_batch",
    "seeded_rngs",
    "training_transform",
]

#: ``(dataset index, sample index, sample seed)``.
SampleKey = tuple[int, int, int]
Transform = Callable[[StereoSample], StereoSample]


def _largest_remainder(total: int, weights: Sequence[float]) -> list[int]:
    quotas = [total * w / sum(weights) for w in weights]
    counts = [int(q) for q in quotas]
    by_remainder = sorted(range(len(weights)), key=lambda i: (counts[i] - quotas[i], i))
    for i in by_remainder[: total - sum(counts)]:
        counts[i] += 1
    return counts


class MixedSampler(Sampler[SampleKey]):
    """An endless, deterministic, weighted and sharded stream of sample keys.

    Args:
        lengths: the length of every dataset.
        weights: relative share of every dataset in the stream (default: proportional to its length,
            which is plain concatenation).
        seed: seeds the order and the per-sample seeds.
        rank: this process's rank.
        world_size: number of processes.
        start: global stream position to start from (``step * global_batch_size`` when resuming).
        epoch_size: positions per epoch (default: the sum of the lengths).

    Raises:
        ValueError: for empty datasets, weights that are not positive or do not match the datasets,
            or a rank outside ``[0, world_size)``.

    Examples:
        >>> s = MixedSampler([3, 100], weights=[1, 1], epoch_size=10, seed=0)
        >>> keys = [k for k, _ in zip(s, range(10))]
        >>> sorted(d for d, _, _ in keys)  # half of every epoch from each dataset
        [0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
        >>> sorted(set(i for d, i, _ in keys if d == 0))  # the small one is cycled through
        [0, 1, 2]
    """

    def __init__(
        self,
        lengths: Sequence[int],
        weights: Sequence[float] | None = None,
        *,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        start: int = 0,
        epoch_size: int | None = None,
    ) -> None:
        if len(lengths) == 0 or any(int(n) < 1 for n in lengths):
            raise ValueError(f"MixedSampler: expected one or more non-empty datasets, got lengths {list(lengths)}")
        if weights is None:
            weights = [float(n) for n in lengths]
        if len(weights) != len(lengths) or any(not (w > 0) for w in weights):
            raise ValueError(
                f"MixedSampler: expected one positive weight per dataset ({len(lengths)}), got {list(weights)}"
            )
        if not 0 <= rank < world_size:
            raise ValueError(f"MixedSampler: expected 0 <= rank < world_size, got rank={rank}, world_size={world_size}")
        self.lengths = [int(n) for n in lengths]
        self.weights = [float(w) for w in weights]
        self.seed = int(seed)
        self.rank = rank
        self.world_size = world_size
        self.start = int(start)
        self.epoch_size = int(epoch_size) if epoch_size is not None else sum(self.lengths)
        if self.epoch_size < 1:
            raise ValueError(f"MixedSampler: expected epoch_size >= 1, got {epoch_size}")
        self.counts = _largest_remainder(self.epoch_size, self.weights)
        self._cached: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None

    def epoch_plan(self, epoch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dataset indices, sample indices and sample seeds of the ``epoch_size`` positions of ``epoch``."""
        if self._cached is not None and self._cached[0] == epoch:
            return self._cached[1:]
        rng = np.random.default_rng([self.seed, epoch])
        dataset_ids, indices = [], []
        for d, (count, length) in enumerate(zip(self.counts, self.lengths, strict=True)):
            reps = -(-count // length)
            perms = [rng.permutation(length) for _ in range(reps)]
            dataset_ids.append(np.full(count, d, dtype=np.int64))
            indices.append(np.concatenate(perms)[:count].astype(np.int64) if perms else np.zeros(0, np.int64))
        order = rng.permutation(self.epoch_size)
        ds = np.concatenate(dataset_ids)[order]
        ix = np.concatenate(indices)[order]
        seeds = rng.integers(0, 2**63 - 1, size=self.epoch_size, dtype=np.int64)
        self._cached = (epoch, ds, ix, seeds)
        return ds, ix, seeds

    def key(self, position: int) -> SampleKey:
        """The sample key at a global stream position."""
        epoch, offset = divmod(position, self.epoch_size)
        ds, ix, seeds = self.epoch_plan(epoch)
        return int(ds[offset]), int(ix[offset]), int(seeds[offset])

    def __iter__(self) -> Iterator[SampleKey]:
        position = self.start + self.rank
        while True:
            yield self.key(position)
            position += self.world_size


@contextmanager
def seeded_rngs(seed: int) -> Iterator[None]:
    """Seed torch's CPU generator, numpy's global generator and ``random`` with ``seed``; restore them after.

    Examples:
        >>> with seeded_rngs(3):
        ...     a = torch.rand(1)
        >>> with seeded_rngs(3):
        ...     b = torch.rand(1)
        >>> bool(a == b)
        True
    """
    np_state = np.random.get_state()
    py_state = random.getstate()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        random.seed(seed)
        try:
            yield
        finally:
            np.random.set_state(np_state)
            random.setstate(py_state)


class MixedDataset(Dataset[StereoSample]):
    """Several stereo datasets behind `MixedSampler` keys, each with its own transform.

    Grayscale samples (ETH3D) are repeated to 3 channels so that they batch with colour ones.

    Args:
        datasets: map-style datasets returning [`StereoSample`][kstereo.types.StereoSample].
        transforms: one transform (or ``None``) per dataset, or one for all; a transform maps a
            sample to a sample (e.g. the augmentation presets, cropping to the training size).

    Raises:
        ValueError: if the number of transforms does not match the datasets.

    Examples:
        >>> s = StereoSample.create(torch.rand(1, 4, 6), torch.rand(1, 4, 6), torch.ones(1, 4, 6))
        >>> MixedDataset([[s]])[(0, 0, 123)].left.shape
        torch.Size([3, 4, 6])
    """

    def __init__(
        self, datasets: Sequence[Any], transforms: Transform | Sequence[Transform | None] | None = None
    ) -> None:
        self.datasets = list(datasets)
        if transforms is None or callable(transforms):
            self.transforms: list[Transform | None] = [transforms] * len(self.datasets)
        else:
            self.transforms = list(transforms)
        if len(self.transforms) != len(self.datasets):
            raise ValueError(
                f"MixedDataset: expected one transform per dataset ({len(self.datasets)}), got {len(self.transforms)}"
            )

    def __len__(self) -> int:
        return sum(len(d) for d in self.datasets)

    def __getitem__(self, key: SampleKey) -> StereoSample:
        d, i, seed = key
        with seeded_rngs(seed):
            sample = self.datasets[d][i]
            if not isinstance(sample, StereoSample):
                raise TypeError(
                    f"dataset {d} ({type(self.datasets[d]).__name__}) returned a {type(sample).__name__}; "
                    "expected a kstereo.types.StereoSample"
                )
            transform = self.transforms[d]
            if transform is not None:
                sample = transform(sample)
        if sample.left.shape[-3] == 1:
            sample = sample._replace(left=sample.left.expand(3, -1, -1), right=sample.right.expand(3, -1, -1))
        return sample


def collate_training_batch(samples: Sequence[StereoSample]) -> StereoSample:
    """Batch training samples, with a clear error when their sizes differ.

    Raises:
        ValueError: if the samples' image shapes differ (the datasets need a transform that crops
            them to one training size).

    Examples:
        >>> s = StereoSample.create(torch.rand(3, 4, 6), torch.rand(3, 4, 6))
        >>> collate_training_batch([s, s]).left.shape
        torch.Size([2, 3, 4, 6])
    """
    shapes = sorted({tuple(s.left.shape) for s in samples})
    if len(shapes) > 1:
        raise ValueError(
            f"a training batch mixes image shapes {', '.join(map(str, shapes))}; give every dataset a transform "
            "that crops to one size (TrainConfig.crop_size)"
        )
    return collate_samples(samples)


def training_transform(ground_truth: Any, crop_size: Sequence[int]) -> Transform:
    """RAFT-Stereo's training augmentation for a kind of ground truth, cropping to ``crop_size``.

    Dense ground truth gets [`kstereo.augmentation.presets.sceneflow`][kstereo.augmentation.presets.sceneflow], sparse
    ground truth [`kstereo.augmentation.presets.kitti`][kstereo.augmentation.presets.kitti] (which scatters the
    disparities, never interpolates them).

    Args:
        ground_truth: a dataset with a bool ``dense_ground_truth`` attribute (every ``data_loaders``
            dataset has one: ``True`` for Scene Flow and the synthetic scenes, ``False`` for KITTI,
            ETH3D and Middlebury), or that bool itself.
        crop_size: the training crop ``(H, W)``.

    Raises:
        TypeError: for anything else, e.g. a dataset name (the density is the dataset's to say).

    Examples:
        >>> from kstereo.types import StereoSample
        >>> aug = training_transform(False, (32, 48))  # sparse: presets.kitti
        >>> s = StereoSample.create(torch.rand(3, 40, 64), torch.rand(3, 40, 64), torch.full((1, 40, 64), 4.0))
        >>> aug(s).left.shape
        torch.Size([3, 32, 48])
    """
    dense = ground_truth if isinstance(ground_truth, bool) else getattr(ground_truth, "dense_ground_truth", None)
    if not isinstance(dense, bool):
        raise TypeError(
            "training_transform: expected a dataset with a bool dense_ground_truth attribute, or True/False "
            f"(dense/sparse ground truth), got {type(ground_truth).__name__} {ground_truth!r:.60}"
        )
    from kstereo.augmentation import presets

    return presets.sceneflow(crop_size) if dense else presets.kitti(crop_size)
