"""The fast 3-vector helpers and the key hash against independent references.

``core/vec3.py`` replaces ``np.cross``, ``np.einsum`` dots and
``np.linalg.norm`` in the per-light pipeline on the promise of the same
bytes; ``core/rng.py`` folds scalar keys in Python integers and lets a
segment probe hash its fixed keys once. Both are checked bit for bit here:
the vector helpers against numpy's own functions, the hash against a
pure-Python splitmix64 fold written from the rng module's definition.
"""
import numpy as np
import pytest

from penumbra.core import rng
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


_M = (1 << 64) - 1


def _splitmix_fold(*keys):
    """rng's definition, in Python integers: h <- mix(h + G + mix(k + G)) over the keys."""
    def mix(x):
        x ^= x >> 30
        x = (x * 0xBF58476D1CE4E5B9) & _M
        x ^= x >> 27
        x = (x * 0x94D049BB133111EB) & _M
        return x ^ (x >> 31)

    h = 0
    for k in keys:
        h = mix((h + 0x9E3779B97F4A7C15 + mix((k + 0x9E3779B97F4A7C15) & _M)) & _M)
    return h


def test_hash_and_uniform_match_a_pure_python_fold():
    g = np.random.default_rng(9)
    query = g.integers(-2 ** 62, 2 ** 62, 40)
    face = g.integers(-1, 6, 40)
    for seed in (0, 7, -3, 2 ** 61, 2 ** 63 + 5, 2 ** 64 - 1):
        for stream, step in ((1, 0), (3, 17), (4, 2 ** 40)):
            got_h = rng.hash_keys(seed, query, face, stream, step)
            got_u = rng.uniform(seed, query, face, stream, step)
            for i in range(len(query)):
                h = _splitmix_fold(seed & _M, int(query[i]) & _M, int(face[i]) & _M, stream, step)
                assert int(got_h[i]) == h
                assert got_u[i] == (h >> 11) * (1.0 / 9007199254740992.0)
    # All-scalar keys give a scalar draw.
    assert float(rng.uniform(5, 6, 7)) == (_splitmix_fold(5, 6, 7) >> 11) / 9007199254740992.0


def test_uniform_after_a_prefix_is_the_same_draw():
    g = np.random.default_rng(11)
    q, f, e = g.integers(0, 10 ** 9, 300), g.integers(-1, 4, 300), g.integers(0, 2 ** 45, 300)
    prefix = rng.hash_keys(3, q, f, e)
    idx = g.integers(0, 300, (25, 1))
    assert np.array_equal(rng.uniform_after(prefix[idx], 3, 64, np.arange(6)),
                          rng.uniform(3, q[idx], f[idx], e[idx], 3, 64, np.arange(6)))
    assert np.array_equal(rng.uniform_after(prefix, 1, 0, 0), rng.uniform(3, q, f, e, 1, 0, 0))
    assert np.array_equal(rng.uniform_after(rng.hash_keys(3, 4), 2, q), rng.uniform(3, 4, 2, q))
