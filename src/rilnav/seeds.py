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


def as_seeds(seeds: np.ndarray | list[int]) -> np.ndarray:
    """Seeds as a (B,) uint64 array; each must be an integer in [0, 2**64)."""
    if isinstance(seeds, np.ndarray):
        if seeds.ndim != 1 or seeds.size == 0:
            raise ValueError(f"seeds must be a non-empty 1-D sequence of integers, got shape {seeds.shape}")
        if not np.issubdtype(seeds.dtype, np.integer):
            raise ValueError(f"seeds must be integers, got dtype {seeds.dtype}")
        if np.issubdtype(seeds.dtype, np.signedinteger) and (seeds < 0).any():
            raise ValueError(f"seeds must be >= 0, got {seeds[seeds < 0][0]}")
        return seeds.astype(np.uint64)
    values = list(seeds)  # Python ints: NumPy would turn a mix of small and > int64 values into floats
    if not values:
        raise ValueError("seeds must be a non-empty 1-D sequence of integers, got none")
    for value in values:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"seeds must be integers, got {value!r}")
        if not 0 <= int(value) < 2**64:
            raise ValueError(f"seeds must be >= 0 and < 2**64, got {value}")
    return np.array([int(value) for value in values], dtype=np.uint64)
