"""Edge configurations of a triangular source and the minority polygon (paper Section 3.1).

A (shading point, light triangle) pair is classified by the number of
discontinuities found on each of its three edges ("edge configuration"):

- all vertices alike: C000, C002, C022, C222 (each edge 0 or 2);
- one odd vertex:     C011, C112 (two edges with 1, the third 0 or 2).

The visible part of the triangle is then the triangle minus (or equal to) a
*minority polygon*: the odd vertex (if any) plus every edge discontinuity,
taken in cyclic boundary order v0 -> d's on e01 -> v1 -> d's on e12 -> v2 ->
d's on e20, with the Minimum Finding point (Section 3.3) inserted between the
d's of e01 and those of e20 when the triangle has been relabelled so that its
apex is v0 and its empty edge is v1v2. Its visibility is the opposite of the
majority vertices'. Joining consecutive boundary crossings this way is the
paper's "non-intersecting lines" of C112/C222: each crossing pairs with its
neighbour along the occluder's outline.

Codes are small integers (uint8) so a whole bake's configuration map is one
array; flags are OR-ed into the code.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np

from ..vec3 import count_last, kept_first, take_slots


class Config(IntEnum):
    C000 = 0
    C002 = 1
    C022 = 2
    C222 = 3
    C011 = 4
    C112 = 5


MF_USED = 8  # Minimum Finding inserted a point (Section 3.3)
FULLY_OCCLUDED = 16  # C000 with occluded vertices
SUBDIVIDED = 32  # reserved: adaptive source subdivision
FALLBACK = 64  # reserved: outside the paper's occluder class
CONFIG_MASK = 7

CONFIG_NAMES = {c.value: c.name for c in Config}

# Priority for a point's dominant configuration (most informative first).
_PRIORITY = np.array([0, 1, 3, 5, 2, 4], dtype=np.int64)  # rank of code 0..5
_BY_RANK = np.argsort(_PRIORITY)  # rank -> code

# Largest minority polygon: C222 has 6 discontinuities; C022 + MF has 5;
# C112 has 5 (odd vertex + 4). One spare slot.
MINORITY_CAPACITY = 7


def dominant_config(codes) -> np.ndarray:
    """(N, T) per-triangle codes -> (N,) uint8: the highest-priority base
    configuration (C222 > C112 > C022 > C011 > C002 > C000) with all flags
    of the row OR-ed in."""
    codes = np.asarray(codes)
    if codes.ndim == 1:
        codes = codes[:, None]
    if codes.ndim != 2:
        raise ValueError(f"codes must be an (N, T) array, got shape {codes.shape}")
    n = codes.shape[0]
    if codes.shape[1] == 0:
        return np.zeros(n, dtype=np.uint8)
    c = codes.astype(np.int64)
    base = c & CONFIG_MASK
    if np.any(base > 5):
        raise ValueError("codes contain an unknown base configuration")
    rank = _PRIORITY[base].max(axis=1)
    flags = np.bitwise_or.reduce(c & ~CONFIG_MASK, axis=1)
    return (_BY_RANK[rank] | flags).astype(np.uint8)


def classify(vis, counts):
    """Classify pairs from vertex visibilities and edge counts.

    ``vis`` (P, 3) bool at v0, v1, v2; ``counts`` (P, 3) discontinuities on
    edges e01, e12, e20. Returns ``(config (P,) int64, shift (P,) int64)``:
    ``shift`` is the rotation that relabels the triangle so that its apex is
    v0 (odd vertex of C011/C112; the vertex between the two 2-edges of C022;
    for C002 the 2-edge becomes e01). Counts must agree with the vertex
    visibilities (odd exactly where an edge's ends differ), as RSB/TDF
    guarantee; ``triangle_source.triangle_domains`` checks this.
    """
    vis = np.asarray(vis, dtype=bool)
    counts = np.asarray(counts, dtype=np.int64)
    n_vis = count_last(vis)
    odd = (n_vis == 1) | (n_vis == 2)
    # Odd vertex: the one whose visibility differs from the two others.
    minority_value = n_vis == 1  # the odd vertex is visible iff only one is
    odd_vertex = np.argmax(vis == minority_value[:, None], axis=1)
    twos = count_last(counts == 2)
    config = np.where(
        odd,
        np.where(twos > 0, Config.C112, Config.C011),
        np.choose(np.minimum(twos, 3), [Config.C000, Config.C002, Config.C022, Config.C222]),
    ).astype(np.int64)
    shift = np.zeros(len(vis), dtype=np.int64)
    shift = np.where(odd, odd_vertex, shift)
    empty_edge = np.argmax(counts == 0, axis=1)
    two_edge = np.argmax(counts == 2, axis=1)
    shift = np.where(config == Config.C022, (empty_edge + 2) % 3, shift)
    shift = np.where(config == Config.C002, two_edge, shift)
    return config, shift


def assemble_minority(verts, odd_apex, edge_counts, edge_points, mf_point, mf_valid,
                      capacity: int = MINORITY_CAPACITY):
    """Minority polygons of relabelled triangles (apex v0), vectorised.

    ``verts`` (U, 3, 3); ``odd_apex`` (U,) whether v0 is an odd vertex (a
    polygon corner); ``edge_counts`` (U, 3) and ``edge_points`` (U, 3, 2, 3)
    the discontinuities of e01, e12, e20 ordered along each edge;
    ``mf_point`` (U, 3), ``mf_valid`` (U,): the Minimum Finding point that
    goes between the d's of e01 and those of e20 (empty edge e12).
    Returns ``(polygons (U, capacity, 3), counts (U,))``, padded with the
    last vertex, in the triangle's own orientation.
    """
    ec = np.asarray(edge_counts)
    cand = np.concatenate(
        [
            verts[:, 0:1],
            edge_points[:, 0],
            mf_point[:, None],
            edge_points[:, 1],
            edge_points[:, 2],
        ],
        axis=1,
    )  # (U, 8, 3) in boundary order
    slot = np.arange(2)[None, :]
    valid = np.concatenate(
        [
            np.asarray(odd_apex, dtype=bool)[:, None],
            slot < ec[:, 0:1],
            np.asarray(mf_valid, dtype=bool)[:, None],
            slot < ec[:, 1:2],
            slot < ec[:, 2:3],
        ],
        axis=1,
    )
    counts = count_last(valid)
    if np.any(counts > capacity):
        raise ValueError("minority polygon exceeds its capacity")
    order = kept_first(valid, counts)[:, :capacity]
    last = np.maximum(counts - 1, 0)
    order = np.where(np.arange(capacity)[None, :] < counts[:, None], order, order[np.arange(len(order)), last][:, None])
    polys = take_slots(cand, order)
    return polys, counts
