"""Counter-based random numbers (Numba): every draw is a pure function of its coordinates.

A draw is addressed by (seed, stream, episode, counter, index), so what environment i does depends on its
own seed and counters only, never on the batch it sits in or on the order of calls. The mixer is the
SplitMix64 finaliser, chained over the coordinates.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)

STREAM_MAP = 1
"""Draws that lay out a random map at reset (counter = attempt, index = position in the shuffle)."""
STREAM_MOVERS = 2
"""Draws that pick the moving agents' directions (counter = step of the episode, index = agent)."""


@njit(cache=True, nogil=True, inline="always")
def _mix(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


mix = _mix
"""The mixer, callable from Python on uint64 scalars or arrays (the noisy demonstrator draws with it)."""
GOLDEN = _GOLDEN


@njit(cache=True, nogil=True, inline="always")
def draw_key(seed: np.uint64, stream: int, episode: int, counter: int) -> np.uint64:
    """The key of one (seed, stream, episode, counter): draws for several indices share it."""
    h = _mix(seed + _GOLDEN)
    h = _mix(h ^ np.uint64(stream))
    h = _mix(h ^ np.uint64(episode))
    return _mix(h ^ np.uint64(counter))


@njit(cache=True, nogil=True, inline="always")
def key_below(key: np.uint64, index: int, n: int) -> int:
    """A uniform integer in [0, n) for draw `index` under `key` (multiply-shift for n < 2**32, else modulo)."""
    bits = _mix(key ^ np.uint64(index))
    if n < 4294967296:
        return int(((bits >> _S32) * np.uint64(n)) >> _S32)
    return int(bits % np.uint64(n))


@njit(cache=True, nogil=True, inline="always")
def draw_below(seed: np.uint64, stream: int, episode: int, counter: int, index: int, n: int) -> int:
    """A uniform integer in [0, n) for these coordinates: `key_below(draw_key(...), index, n)`."""
    return key_below(draw_key(seed, stream, episode, counter), index, n)
