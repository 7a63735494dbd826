"""Reproducible white noise indexed by sample number, cheap enough for a 250 Hz loop.

``IndexedNoise(seed, dim)(k)`` is a standard-normal vector ``n(k) ∈ Rᵈⁱᵐ`` that depends only on
``(seed, k)``: the same sample always gets the same noise, whatever was drawn before (so a run
resumed or re-simulated from any time is identical), and different ``k`` are independent.
Samples are drawn in blocks of ``block`` rows: block ``b = k // block`` comes from Philox with
key ``seed`` and counter ``(0, b, stream, 0)``, so blocks are disjoint streams (a counter in the
lowest word only would make neighbouring blocks overlap), and two users of one seed (the FT
sensor and the simulated partner) draw unrelated noise by passing different ``stream`` numbers.
"""

from __future__ import annotations

import numpy as np


class IndexedNoise:
    """Standard-normal vectors ``n(k)`` (``dim`` entries) as a pure function of ``(seed, k)``."""

    def __init__(self, seed: int, dim: int, stream: int = 0, block: int = 256):
        if int(seed) != seed or seed < 0:
            raise ValueError(f"IndexedNoise: seed must be an integer ≥ 0, got {seed!r}")
        self._seed = int(seed)
        self._stream = int(stream)
        self._dim = int(dim)
        self._block = int(block)
        self._b = -1
        self._rows = np.zeros((self._block, self._dim))

    def __call__(self, k: int) -> np.ndarray:
        if k < 0:
            raise ValueError(f"IndexedNoise: sample index must be ≥ 0, got {k}")
        b, i = divmod(int(k), self._block)
        if b != self._b:
            bit = np.random.Philox(key=self._seed, counter=[0, b, self._stream, 0])
            self._rows = np.random.Generator(bit).standard_normal((self._block, self._dim))
            self._b = b
        return self._rows[i]
