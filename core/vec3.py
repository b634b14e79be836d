"""Cross and dot products of 3-vectors (..., 3) and per-row slot gathers, without numpy's per-call overhead.

The per-light pipeline calls these thousands of times on arrays of a few
hundred to a few thousand rows, where ``np.cross`` (which moves axes and
allocates several temporaries, ~35 us a call) and ``np.einsum`` cost more
than the arithmetic. The functions here do the same IEEE operations in the
same order as the calls they replace, so results are bit-identical:

- ``cross``: numpy's ``cross`` computes a1 b2 - a2 b1, a2 b0 - a0 b2,
  a0 b1 - a1 b0 (one multiply each, then one subtraction);
- ``norm``: ``np.linalg.norm(axis=-1)`` sums the squares in order;
- ``dot``: ``einsum("...i,...i->...")`` over a length-3 axis sums the
  products as (p0 + p2) + p1 (checked for the contiguous, strided and
  broadcast operands the pipeline uses); writing that order out keeps the
  bakes' bytes and makes it independent of einsum's SIMD kernels;
- ``gather``: rows ``a[idx]`` by ``np.take``, which copies whole rows where
  fancy indexing of an (N, ...) array goes element by element (3-7x slower
  on (N, 2) to (N, 7, 3) arrays);
- ``along``: a + t b for (N, 3) rows and (N,) factors; numpy runs a
  broadcast (N, 1) x (N, 3) product as N inner loops of 3, several times
  slower on long arrays than one loop per coordinate (the same operations);
- ``all_last``, ``any_last``, ``count_last``, ``max_last``, ``min_last``:
  numpy's reductions over a short axis (3 coordinates, a polygon's K slots)
  cost about ten times an elementwise operation per entry; these chain
  elementwise operations over the last axis's entries instead (exact
  operations: the reduction's answer, NaN propagating as in ``max`` and
  ``min``; always a new array).
"""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (broadcast), as ``np.cross`` computes it."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    shape = np.broadcast_shapes(a.shape, b.shape)
    out = np.empty(shape, dtype=np.result_type(a, b))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b over the last axis (broadcast), as ``einsum("...i,...i->...")`` sums it."""
    if a.shape == b.shape:
        p = a * b
        out = p[..., 0] + p[..., 2]
        out += p[..., 1]
        return out
    # One operand broadcast: products per coordinate, without the (..., 3)
    # temporary whose broadcast inner loop of 3 is slow (~3x on (N, 3) . (1, 3)).
    out = a[..., 0] * b[..., 0]
    out += a[..., 2] * b[..., 2]
    out += a[..., 1] * b[..., 1]
    return out


def gather(a: np.ndarray, idx) -> np.ndarray:
    """``a[idx]`` for an integer index array ``idx`` on the first axis."""
    return a.take(idx, axis=0)  # the method: np.take's Python wrapper costs as much on short arrays


def gather_slots(a: np.ndarray, rows, slots) -> np.ndarray:
    """``a[rows, slots]`` for a (N, K, ...) and index arrays ``rows``,
    ``slots``, by ``gather`` on the flattened slots."""
    n, k = a.shape[:2]
    return a.reshape((n * k,) + a.shape[2:]).take(np.asarray(rows) * k + slots, axis=0)


# Rows from which a per-coordinate loop beats numpy's broadcast one (three
# calls instead of one: slower on short arrays).
LONG_ROWS = 512


def along(a: np.ndarray, t, b: np.ndarray) -> np.ndarray:
    """``a + t[:, None] * b`` for (N, 3) a, b and (N,) t (or a scalar t)."""
    t = np.asarray(t, dtype=np.float64)
    if len(a) < LONG_ROWS:
        return a + (t[:, None] if t.ndim else t) * b
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for j in range(3):
        np.multiply(b[:, j], t, out=out[:, j])
        out[:, j] += a[:, j]  # a + x is x + a in IEEE arithmetic
    return out


def take_slots(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[n, idx[n, j]]`` for a (N, K, ...) and idx (N, J): what
    ``np.take_along_axis(a, idx[:, :, None...], axis=1)`` gives, by one
    ``np.take`` on flat indices (several times faster on polygon arrays)."""
    n, k = a.shape[:2]
    flat = idx + (np.arange(n, dtype=np.intp) * k)[:, None]
    return a.reshape((n * k,) + a.shape[2:]).take(flat, axis=0)


def kept_first(keep: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per row of ``keep`` (N, K) bool, the slots where it holds, in order,
    then the others, in order (``counts`` (N,): the row's True entries):
    what ``np.argsort(~keep, axis=1, kind="stable")`` gives, by one scatter
    of each slot to its place instead of a sort."""
    n, k = keep.shape
    kept_before = np.cumsum(keep, axis=1) - keep  # kept slots before each slot
    place = np.where(keep, kept_before, counts[:, None] + np.arange(k)[None, :] - kept_before)
    order = np.empty((n, k), dtype=np.intp)
    np.put_along_axis(order, place, np.broadcast_to(np.arange(k, dtype=np.intp), (n, k)), axis=1)
    return order


def norm(a: np.ndarray) -> np.ndarray:
    """|a| over the last axis, as ``np.linalg.norm(a, axis=-1)`` computes it
    for float64 (sqrt of the squares summed in order), ~10x faster on (..., 3)."""
    q = a * a
    return np.sqrt((q[..., 0] + q[..., 1]) + q[..., 2])


def _chain(op, a: np.ndarray) -> np.ndarray:
    """``op`` folded over the last axis's entries, left to right (a new
    array, never a view of ``a``, even for a lone entry)."""
    n = a.shape[-1]
    out = a[..., 0] if n > 1 else a[..., 0].copy()  # the first op makes a new array
    for i in range(1, n):
        out = op(out, a[..., i])
    return out


def all_last(b: np.ndarray) -> np.ndarray:
    """``np.all(b, axis=-1)`` for a short last axis."""
    return _chain(np.logical_and, b)


def any_last(b: np.ndarray) -> np.ndarray:
    """``np.any(b, axis=-1)`` for a short last axis."""
    return _chain(np.logical_or, b)


def count_last(b: np.ndarray) -> np.ndarray:
    """``np.count_nonzero(b, axis=-1)`` for a short last axis of bools (int64)."""
    return _chain(np.add, np.asarray(b).astype(np.int64))


def max_last(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=-1)`` for a short last axis."""
    return _chain(np.maximum, a)


def min_last(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=-1)`` for a short last axis."""
    return _chain(np.minimum, a)
