"""Disjoint seed ranges for training, validation and test maps (docs/environment.md, "Evaluation protocol")."""

from __future__ import annotations

import numpy as np

TRAIN_START = 0
VALIDATION_START = 2**40
TEST_START = 2**41
RANGE_SIZE = 2**40
DATASET_STRIDE = 2**24
"""Map seeds of a training dataset with seed S start at S * DATASET_STRIDE, so datasets never overlap."""
MAX_DATASET_SEED = RANGE_SIZE // DATASET_STRIDE - 1


def _range(start: int, n: int, offset: int) -> np.ndarray:
    if n < 0 or offset < 0 or offset + n > RANGE_SIZE:
        raise ValueError(f"seed range request n={n}, offset={offset} is outside the {RANGE_SIZE} seeds of a range")
    return np.arange(start + offset, start + offset + n, dtype=np.uint64)


def train_seeds(n: int, dataset_seed: int = 0) -> np.ndarray:
    """The first n training map seeds of dataset `dataset_seed` (0 .. MAX_DATASET_SEED)."""
    if not 0 <= dataset_seed <= MAX_DATASET_SEED:
        raise ValueError(f"seed={dataset_seed} is out of range: allowed 0..{MAX_DATASET_SEED}")
    if n > DATASET_STRIDE:
        raise ValueError(f"{n} maps is more than one dataset's {DATASET_STRIDE} training seeds")
    return _range(TRAIN_START, n, dataset_seed * DATASET_STRIDE)


def validation_seeds(n: int, offset: int = 0) -> np.ndarray:
    """n validation map seeds."""
    return _range(VALIDATION_START, n, offset)


def test_seeds(n: int = 500, offset: int = 0) -> np.ndarray:
    """The fixed test maps: n seeds shared by every algorithm (default 500)."""
    return _range(TEST_START, n, offset)
