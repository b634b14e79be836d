"""The fast 3-vector helpers against numpy's own functions, bit for bit.

``core/vec3.py`` replaces ``np.cross``, ``np.einsum`` dots and
``np.linalg.norm`` in the per-light pipeline on the promise of the same
bytes.
"""
import numpy as np
import pytest

from penumbra.core.vec3 import (
    all_last,
    along,
    any_last,
    count_last,
    cross,
    dot,
    gather,
    gather_slots,
    kept_first,
    max_last,
    min_last,
    norm,
    take_slots,
)

SHAPES = [((1000, 3), (1000, 3)), ((50, 7, 3), (50, 1, 3)), ((40, 9, 3), (40, 9, 3)), ((5, 3), (3,)),
          ((30, 3, 3), (30, 3, 3)), ((0, 3), (0, 3))]


def _dot_in_order(a, b):
    """``dot``'s contract: (p0 + p2) + p1, the order this numpy's einsum sums
    a length-3 axis in (einsum's own order depends on its SIMD kernels)."""
    p = a * b
    return (p[..., 0] + p[..., 2]) + p[..., 1]


@pytest.mark.parametrize("sa,sb", SHAPES)
def test_cross_dot_norm_bit_identical_to_numpy(sa, sb):
    g = np.random.default_rng(len(sa) * 7 + sa[0])
    a = g.normal(size=sa) * 10.0 ** g.uniform(-4, 4, size=sa)
    b = g.normal(size=sb) * 10.0 ** g.uniform(-4, 4, size=sb)
    assert np.array_equal(cross(a, b), np.cross(a, b))
    assert np.array_equal(dot(a, b), _dot_in_order(a, b))
    assert np.array_equal(norm(a), np.linalg.norm(a, axis=-1))
    # Strided and broadcast operands, as the pipeline hands them over.
    if a.ndim == 3 and a.shape[1] > 2:
        bb = np.broadcast_to(b, a.shape)[:, ::2]
        assert np.array_equal(dot(a[:, ::2], bb), _dot_in_order(a[:, ::2], bb))
        assert np.array_equal(cross(a[:, ::2], bb), np.cross(a[:, ::2], bb))


def test_take_slots_is_take_along_axis():
    g = np.random.default_rng(4)
    for shape in ((20, 6, 3), (20, 6), (20, 3, 2, 3), (0, 4, 3)):
        a = g.normal(size=shape)
        idx = g.integers(0, shape[1], size=(shape[0], 5))
        ref = np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)
        assert np.array_equal(take_slots(a, idx), ref)


def test_short_axis_reductions_are_numpys():
    g = np.random.default_rng(8)
    for shape in ((500, 1), (500, 3), (40, 7, 9), (0, 4)):
        b = g.random(shape) < 0.6
        assert np.array_equal(all_last(b), np.all(b, axis=-1))
        assert np.array_equal(any_last(b), np.any(b, axis=-1))
        assert np.array_equal(count_last(b), np.count_nonzero(b, axis=-1))
        a = g.normal(size=shape)
        if a.size:
            a.reshape(-1)[::17] = np.nan  # NaN propagates as in max and min
            a.reshape(-1)[5::23] = -0.0
        assert np.array_equal(max_last(a), a.max(axis=-1), equal_nan=True)
        assert np.array_equal(min_last(a), a.min(axis=-1), equal_nan=True)


def test_short_axis_reductions_are_new_arrays_even_of_one_entry():
    """As numpy's reductions, never a view of the input: a caller may
    change the answer in place (``out |= ...``) without touching it."""
    for shape in ((6, 1), (6, 3)):
        b = np.zeros(shape, bool)
        a = np.zeros(shape)
        for out, src in ((all_last(b), b), (any_last(b), b), (max_last(a), a), (min_last(a), a)):
            assert not np.shares_memory(out, src)


def test_gathers_and_along_are_numpys_indexing_and_arithmetic():
    g = np.random.default_rng(6)
    for shape in ((300, 3), (300, 7, 3), (300, 2)):
        a = g.normal(size=shape)
        idx = g.integers(0, 300, 1000)
        assert np.array_equal(gather(a, idx), a[idx])
        slots = g.integers(0, shape[1], 1000)
        assert np.array_equal(gather_slots(a, idx, slots), a[idx, slots])
    for n in (10, 5000):  # both sides of the per-coordinate threshold
        a, b, t = g.normal(size=(n, 3)), g.normal(size=(n, 3)), g.normal(size=n)
        assert np.array_equal(along(a, t, b), a + t[:, None] * b)
        assert np.array_equal(along(a, 0.25, b), a + 0.25 * b)  # a scalar factor


def test_kept_first_is_a_stable_sort_of_the_kept_slots_first():
    g = np.random.default_rng(3)
    for n, k in ((300, 1), (300, 5), (300, 32), (0, 4)):
        keep = g.random((n, k)) < g.uniform(0, 1, (n, 1))
        assert np.array_equal(kept_first(keep, keep.sum(axis=1)), np.argsort(~keep, axis=1, kind="stable"))

