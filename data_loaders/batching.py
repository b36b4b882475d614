"""Batching: default collation of samples and reproducibly seeded DataLoaders.

A list of [`StereoSample`][kstereo.types.StereoSample] collates with
`torch.utils.data.default_collate` into a batched sample (it is a ``NamedTuple``), as long
as the samples share their ``meta``/``extras`` keys (every loader of one dataset does; all loaders
use the same ``meta`` keys, `data_loaders.META_KEYS`). To mix datasets whose ``extras``
differ, collate with [`kstereo.types.collate_samples`][kstereo.types.collate_samples], the default of
[`make_dataloader`][data_loaders.batching.make_dataloader].

Reproducibility: with ``num_workers > 0`` PyTorch seeds worker ``i``'s torch generator with
``base_seed + i``, ``base_seed`` drawn from the loader's ``generator``;
[`make_dataloader`][data_loaders.batching.make_dataloader] seeds that generator with ``seed`` and uses
[`seed_worker`][data_loaders.batching.seed_worker] to seed NumPy's and Python's global generators from it too. The same
``seed``, dataset, batch size and worker count then give the same stream of batches (shuffling included). With
``num_workers=0`` samples are made in the calling process, whose global generators the caller seeds
(``torch.manual_seed``).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from kstereo.types import StereoSample, collate_samples

__all__ = ["make_dataloader", "seed_worker"]


def seed_worker(worker_id: int) -> None:
    """``worker_init_fn`` seeding NumPy's and Python's global generators from the worker's torch seed.

    Args:
        worker_id: the worker index (unused: PyTorch already made the torch seed worker specific).

    Examples:
        >>> seed_worker(0)  # in the main process it seeds from torch.initial_seed()
    """
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


def make_dataloader(
    dataset: Dataset[StereoSample],
    batch_size: int = 1,
    *,
    shuffle: bool = False,
    seed: int = 0,
    num_workers: int = 0,
    drop_last: bool = False,
    collate_fn: Callable[[Sequence[StereoSample]], Any] | None = None,
    **kwargs: Any,
) -> DataLoader[StereoSample]:
    """A DataLoader of batched samples whose stream is fixed by ``seed``.

    Args:
        dataset: a dataset of [`StereoSample`][kstereo.types.StereoSample].
        batch_size: samples per batch.
        shuffle: reshuffle at every epoch (the order is drawn from the seeded generator).
        seed: seed of the shuffling and of the workers' generators.
        num_workers: worker processes (0: load in the calling process).
        drop_last: drop the last incomplete batch.
        collate_fn: batching function; [`kstereo.types.collate_samples`][kstereo.types.collate_samples] by default.
        **kwargs: further `torch.utils.data.DataLoader` arguments (``pin_memory``, ...).

    Returns:
        The DataLoader; each batch is a batched ``StereoSample``.

    Raises:
        ValueError: for a batch size below 1 or a negative worker count.

    Examples:
        >>> from data_loaders.synthetic import SyntheticStereoDataset
        >>> loader = make_dataloader(SyntheticStereoDataset(4, 16, 24, max_disparity=4), batch_size=2, shuffle=True)
        >>> [b.left.shape for b in loader]
        [torch.Size([2, 3, 16, 24]), torch.Size([2, 3, 16, 24])]
    """
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"make_dataloader: expected batch_size >= 1, got {batch_size!r}")
    if not isinstance(num_workers, int) or num_workers < 0:
        raise ValueError(f"make_dataloader: expected num_workers >= 0, got {num_workers!r}")
    generator = torch.Generator()
    generator.manual_seed(int(seed))
    return DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=num_workers,
        drop_last=drop_last,
        collate_fn=collate_samples if collate_fn is None else collate_fn,
        worker_init_fn=seed_worker,
        generator=generator,
        **kwargs,
    )
