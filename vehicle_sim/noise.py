"""Counter-based Gaussian noise: a pure function of (seed, observer, observed, slot, component).

Every random number a vehicle draws is keyed by who measures what and when, not by the order of
draws, so the batch simulator (all vehicles at once) and a vehicle process (one vehicle) get the
same numbers for the same seed.
"""

from __future__ import annotations

import numpy as np

GOAL = 0  # the "observed" key of a vehicle's own goal; vehicle ids start at 1
_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def _splitmix(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser: a bijective mix of 64-bit words (wrapping arithmetic)."""
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK
    x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK
    x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK
    return x ^ (x >> np.uint64(31))


def _uniform(words: np.ndarray) -> np.ndarray:
    """Uniform on (0, 1) from the top 53 bits."""
    return ((words >> np.uint64(11)).astype(np.float64) + 0.5) / 2.0**53


def gaussian(seed: int, observer, observed, slot: int, component: int) -> np.ndarray:
    """Standard normal numbers, one per broadcast element of observer x observed."""
    observer = np.asarray(observer, dtype=np.uint64)
    observed = np.asarray(observed, dtype=np.uint64)
    with np.errstate(over="ignore"):
        key = _splitmix(np.uint64(seed & 0xFFFFFFFFFFFFFFFF))
        key = _splitmix(key ^ np.uint64(slot))
        key = _splitmix(key ^ np.uint64(component))
        key = _splitmix(key ^ observer)
        key = _splitmix(key ^ (observed * np.uint64(0x9E3779B1)))
        first = _uniform(_splitmix(key))
        second = _uniform(_splitmix(key ^ np.uint64(0xD1B54A32D192ED03)))
    return np.sqrt(-2.0 * np.log(first)) * np.cos(2.0 * np.pi * second)
