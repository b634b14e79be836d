"""The counter-based key hash against its definition, in Python integers.

``core/rng.py`` defines a draw as splitmix64's finaliser folded over the
keys, h <- mix(h + G + mix(k + G)) modulo 2**64, and computes it three
ways for speed: leading scalar keys in Python integers, array keys in
place in uint64, and a prefix hashed once (``uniform_after``). Each way,
and each mix of scalar and array keys, must give the definition's bits, or
a bake would change with how a caller passes its keys.
"""
import numpy as np

from penumbra.core import rng

_M = (1 << 64) - 1
_G, _M1, _M2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def _mix(x):
    x ^= x >> 30
    x = (x * _M1) & _M
    x ^= x >> 27
    x = (x * _M2) & _M
    return x ^ (x >> 31)


def _splitmix_fold(*keys):
    """The documented hash: h <- mix(h + G + mix(k + G)) per key (negative keys as int64 bits)."""
    h = 0
    for k in keys:
        h = _mix((h + _G + _mix((int(k) + _G) & _M)) & _M)
    return h


def _unit(h):
    return (h >> 11) * (1.0 / 9007199254740992.0)


def test_hash_and_uniform_match_a_pure_python_fold():
    g = np.random.default_rng(9)
    query = g.integers(-2 ** 62, 2 ** 62, 40)
    face = g.integers(-1, 6, 40)
    for seed in (0, 7, -3, 2 ** 61, 2 ** 63 + 5, 2 ** 64 - 1):
        for stream, step in ((1, 0), (3, 17), (4, 2 ** 40)):
            got_h = rng.hash_keys(seed, query, face, stream, step)
            got_u = rng.uniform(seed, query, face, stream, step)
            for i in range(len(query)):
                h = _splitmix_fold(seed & _M, query[i], face[i], stream, step)
                assert int(got_h[i]) == h
                assert got_u[i] == _unit(h)
    # All-scalar keys give a scalar draw.
    assert float(rng.uniform(5, 6, 7)) == _unit(_splitmix_fold(5, 6, 7))


def test_leading_scalar_keys_fold_as_the_definition_says():
    # Several scalar keys before the first array (seed, stream, step ...) are
    # folded in Python integers; the same keys as arrays take the uint64 path.
    keys = (3, 41, -2, 2 ** 40 + 7)
    want = _splitmix_fold(*keys)
    assert int(rng.hash_keys(*keys)) == want
    assert int(rng.hash_keys(*(np.array([k]) for k in keys))[0]) == want
    for split in range(1, len(keys)):
        mixed = (*keys[:split], *(np.array([k]) for k in keys[split:]))
        assert int(rng.hash_keys(*mixed)[0]) == want
        assert rng.uniform_after(rng.hash_keys(*keys[:split]), *keys[split:]) == _unit(want)


def test_hash_keys_is_splitmix_folded_over_broadcast_keys():
    r = np.random.default_rng(5)
    q = r.integers(-(1 << 40), 1 << 40, (6, 1))
    f = r.integers(0, 9, (6, 1))
    step = 2 * np.arange(5)[None]
    h = rng.hash_keys(7, q, f, 0, int(rng.Stream.STRATIFIED), step)
    assert h.shape == (6, 5) and h.dtype == np.uint64
    for i in range(6):
        for j in range(5):
            assert int(h[i, j]) == _splitmix_fold(7, q[i, 0], f[i, 0], 0, int(rng.Stream.STRATIFIED), step[0, j])
    # Scalar keys after array ones, and arrays broadcast against a smaller hash.
    h2 = rng.hash_keys(q[:, 0], 3, np.arange(4)[:, None], -1)
    assert h2.shape == (4, 6)
    assert int(h2[2, 1]) == _splitmix_fold(q[1, 0], 3, 2, -1)


def test_uniform_after_a_prefix_is_the_same_draw():
    g = np.random.default_rng(11)
    q, f, e = g.integers(0, 10 ** 9, 300), g.integers(-1, 4, 300), g.integers(0, 2 ** 45, 300)
    prefix = rng.hash_keys(3, q, f, e)
    idx = g.integers(0, 300, (25, 1))
    assert np.array_equal(rng.uniform_after(prefix[idx], 3, 64, np.arange(6)),
                          rng.uniform(3, q[idx], f[idx], e[idx], 3, 64, np.arange(6)))
    assert np.array_equal(rng.uniform_after(prefix, 1, 0, 0), rng.uniform(3, q, f, e, 1, 0, 0))
    assert np.array_equal(rng.uniform_after(rng.hash_keys(3, 4), 2, q), rng.uniform(3, 4, 2, q))


def test_uniform_after_leaves_the_callers_prefix_alone():
    prefix = rng.hash_keys(3, np.arange(10))
    before = prefix.copy()
    u = rng.uniform_after(prefix, 5, np.arange(10), 2)
    assert np.array_equal(prefix, before)
    assert np.array_equal(u, rng.uniform(3, np.arange(10), 5, np.arange(10), 2))
    assert np.all((u >= 0) & (u < 1))
