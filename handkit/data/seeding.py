"""Augmentation randomness that follows the run's seed.

albumentations keeps its own random state (``A.Compose(seed=None)`` seeds itself from the OS), and a
``numpy.random.default_rng()`` without a seed does too, so ``seed_everything`` alone does not make two
runs draw the same augmentations. :class:`AugmentRNG` reseeds both once per process from the seed
PyTorch gives that process: ``torch.initial_seed()`` in the main process (the run's ``seed``) and the
DataLoader worker's seed in a worker (the base seed drawn from the main process's torch RNG plus the
worker id, so it is reproducible and differs between workers and epochs). Under DDP every rank is
seeded alike, so the global rank is added: each rank draws its own augmentations (rank 0, and a
single process, keep the seed as it is).
"""

from __future__ import annotations

import os

import albumentations as A
import numpy as np
import torch
from lightning.pytorch.utilities.rank_zero import rank_zero_only


def process_seed() -> int:
    """The seed of this process's augmentation stream: the DataLoader worker's seed inside a worker,
    ``torch.initial_seed()`` in the main process, plus a large odd multiple of the global rank
    (Lightning's ``rank_zero_only.rank``, 0 outside DDP); reduced to 32 bits."""
    info = torch.utils.data.get_worker_info()
    seed = int(info.seed if info is not None else torch.initial_seed())
    return (seed + RANK_STRIDE * int(getattr(rank_zero_only, "rank", 0) or 0)) % 2**32


#: seed offset between DDP ranks (an odd number far from the small worker offsets)
RANK_STRIDE = 1_000_003


class AugmentRNG:
    """A numpy Generator plus albumentations pipelines, reseeded from :func:`process_seed` the first
    time :meth:`generator` is called in each process (a forked worker inherits the parent's state and
    reseeds because its pid differs)."""

    def __init__(self, *pipelines: A.Compose | None):
        self.pipelines = [p for p in pipelines if p is not None]
        self._seeded_for: tuple[int, int] | None = None
        self._generator = np.random.default_rng(0)

    def generator(self) -> np.random.Generator:
        key = (os.getpid(), process_seed())
        if key != self._seeded_for:
            self._seeded_for = key
            self._generator = np.random.default_rng(key[1])
            for pipeline in self.pipelines:
                pipeline.set_random_seed(key[1])
        return self._generator
