"""An explicit, per-run random number generator that compiled code can carry around.

numba's ``np.random`` is one hidden state per thread; a run that owns its generator state
(a 4-word xoshiro256** array) gives the same bits in any worker, whatever ran before it.
"""

import numpy as np

from .jit import small_inlined

_MASK64 = (1 << 64) - 1
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53: 53 random bits -> [0, 1)


def make_rng(seed: int) -> np.ndarray:
    """xoshiro256** state seeded from ``seed`` through splitmix64 (the generator's own recipe)."""
    x = int(seed) & _MASK64
    words = []
    for _ in range(4):
        x = (x + 0x9E3779B97F4A7C15) & _MASK64
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
        words.append(z ^ (z >> 31))
    return np.array(words, dtype=np.uint64)


@small_inlined
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@small_inlined
def next_u64(state):
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3
    return result


@small_inlined
def uniform(state):
    """A float in [0, 1)."""
    return np.float64(next_u64(state) >> np.uint64(11)) * _TO_UNIT


@small_inlined
def randint(state, n):
    """An int in [0, n)."""
    return np.int64(uniform(state) * n)
