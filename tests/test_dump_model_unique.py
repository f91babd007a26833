"""sorted_unique: the table path (dense integer ids) equals a sort and a mask."""

import numpy as np
import pytest

from granxr.io.dump.model import sorted_unique


def _oracle(values: np.ndarray) -> np.ndarray:
    ordered = np.sort(values, kind="stable")
    if len(ordered) < 2:
        return ordered
    return ordered[np.concatenate([[True], ordered[1:] != ordered[:-1]])]


@pytest.mark.parametrize("seed", range(4))
def test_sorted_unique_equals_sort_and_mask(seed):
    rng = np.random.default_rng(seed)
    cases = [
        rng.permutation(5000) + 1,  # LIGGGHTS' 1..N, shuffled: the table path
        rng.permutation(300).astype(np.int32) - 150,  # negative, int32
        rng.integers(0, 20, 50).astype(np.uint16),  # repeats, unsigned
        rng.integers(0, 2**40, 200),  # sparse: the sort path
        np.array([7], np.int64),
        np.zeros(0, np.int64),
        rng.random(20),  # floats: the sort path
    ]
    for values in cases:
        got, want = sorted_unique(values), _oracle(values)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
