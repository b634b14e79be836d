"""Counter-based random numbers: every draw is a pure function of its key.

The paper's randomness (RSB's random seed, VS's first probe and tie breaks,
MF's random mid-point, the quad's random diagonal) must not depend on the
order or chunking of the work, or a bake would change with the chunk size.
So a draw is ``hash(seed, query, face, edge, stream, step)`` mapped to
[0, 1): splitmix64's finaliser applied key by key (Steele et al., "Fast
splittable pseudorandom number generators", OOPSLA 2014).
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


class Stream(IntEnum):
    """Which use of randomness a draw serves; keeps the uses independent."""

    RSB_SEED = 1
    VS_FIRST = 2
    VS_TIE = 3
    MF_MID = 4
    QUAD_DIAGONAL = 5
    STRATIFIED = 6
    SUBDIVISION = 7
    TEST = 15


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on a copy of ``x``."""
    return _mix_inplace(x ^ (x >> _S30), first_done=True)


def _mix_inplace(x: np.ndarray, first_done: bool = False) -> np.ndarray:
    """splitmix64's finaliser on an array this module made, in place (the
    shifts share one scratch array: no temporary per step)."""
    t = x >> _S30
    if not first_done:
        x ^= t
    x *= _M1
    np.right_shift(x, _S27, out=t)
    x ^= t
    x *= _M2
    np.right_shift(x, _S31, out=t)
    x ^= t
    return x


_MASK = (1 << 64) - 1
_GOLDEN_INT = int(_GOLDEN)


def _mix_int(x: int) -> int:
    """``_mix`` on a Python int (exact modulo 2**64, like uint64 arithmetic)."""
    x ^= x >> 30
    x = (x * int(_M1)) & _MASK
    x ^= x >> 27
    x = (x * int(_M2)) & _MASK
    return x ^ (x >> 31)


def hash_keys(*keys) -> np.ndarray:
    """Hash broadcastable integer keys into uint64 (wrapping arithmetic)."""
    return _fold(0, keys)


def _fold(h, keys):
    """Fold ``keys`` into the hash ``h`` (a Python int while every key so
    far was a scalar, else a uint64 array), one key after the other:
    h <- mix(h + golden + mix(key + golden)), modulo 2**64."""
    # Scalar keys (seed, stream, step, ...) are mixed in Python integers:
    # the same modulo-2**64 arithmetic, without numpy's per-operation cost.
    # Array steps work in place on arrays made here (``own``), never on a
    # caller's; the sums are regrouped, which modulo 2**64 changes nothing.
    # Only array operations touch uint64 (they wrap silently), so no
    # overflow warning can arise.
    own = False
    for k in keys:
        if np.ndim(k) == 0:
            mk = (_GOLDEN_INT + _mix_int((int(k) + _GOLDEN_INT) & _MASK)) & _MASK  # & wraps as int64 -> uint64 does
            if isinstance(h, int):
                h = _mix_int((h + mk) & _MASK)
                continue
            if own:
                h += np.uint64(mk)
            else:
                h = h + np.uint64(mk)
        else:
            m = _mix_inplace(np.asarray(k).astype(np.int64, copy=False).view(np.uint64) + _GOLDEN)
            if isinstance(h, int):
                m += np.uint64((h + _GOLDEN_INT) & _MASK)
                h = m
            else:
                m += _GOLDEN
                if m.shape == np.broadcast_shapes(m.shape, h.shape):
                    m += h
                    h = m
                else:
                    h = h + m
        own = True
        _mix_inplace(h)
    return np.uint64(h) if isinstance(h, int) else h


def _to_unit(h) -> np.ndarray:
    return (h >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


def uniform(*keys) -> np.ndarray:
    """Uniform float64 in [0, 1) from broadcastable integer keys.

    Convention for the algorithm: ``uniform(seed, query, face, edge, stream, step)``.
    """
    return _to_unit(hash_keys(*keys))


def uniform_after(prefix, *keys) -> np.ndarray:
    """``uniform(*first, *keys)`` where ``prefix = hash_keys(*first)``: the
    hash is a fold over the keys, so a caller that draws many times under
    the same leading keys (a segment's seed, query, face, edge) hashes them
    once."""
    prefix = np.asarray(prefix, dtype=np.uint64)
    return _to_unit(_fold(prefix if prefix.ndim else int(prefix), keys))
