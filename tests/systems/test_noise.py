"""IndexedNoise: a pure function of (seed, k), white across k, separate streams per user."""

import numpy as np
import pytest

from cowlift_drake.systems._noise import IndexedNoise


def test_same_sample_same_noise_whatever_was_drawn_before():
    a = IndexedNoise(5, 6)
    forward = np.array([a(k) for k in range(600)])
    b = IndexedNoise(5, 6)
    for k in (599, 3, 256, 255, 0, 511, 512):
        np.testing.assert_array_equal(b(k), forward[k])


def test_neighbouring_samples_do_not_share_numbers():
    # The former scheme (Philox counter = k) gave sample k+1 the tail of sample k's numbers.
    x = np.array([IndexedNoise(0, 6)(k) for k in range(2000)])
    for k in range(len(x) - 1):
        assert not np.isin(x[k + 1], x[k]).any()
    lag1 = np.corrcoef(x[:-1].ravel(), x[1:].ravel())[0, 1]
    assert abs(lag1) < 0.03
    assert abs(x.mean()) < 0.05 and abs(x.std() - 1.0) < 0.03


def test_streams_and_seeds_differ():
    k = 1234
    assert not np.allclose(IndexedNoise(0, 3, stream=1)(k), IndexedNoise(0, 3, stream=2)(k))
    assert not np.allclose(IndexedNoise(0, 3)(k), IndexedNoise(1, 3)(k))


def test_bad_seed_or_index_is_refused():
    with pytest.raises(ValueError, match="seed"):
        IndexedNoise(-1, 3)
    with pytest.raises(ValueError, match="index"):
        IndexedNoise(0, 3)(-1)
