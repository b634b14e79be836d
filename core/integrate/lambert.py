"""Lambert's closed-form point-to-polygon form factor, vectorised over points.

Paper Section "Integration of the visible polygon": for a diffuse emitter and
a diffuse receiver the visible-domain polygon is integrated exactly with
Lambert's formula (Lambert 1760; in vector form Arvo 1995, "Applications of
irradiance tensors", SIGGRAPH '95):

    F = (1 / 2 pi) * sum_i Theta_i (n . u_i)

over the polygon's edges (x_i, x_{i+1}), with r_i = x_i - P, Theta_i the angle
between r_i and r_{i+1} and u_i the unit normal of the plane (r_i, r_{i+1}).
It is a contour integral, so non-convex polygons and polygons with zero-length
(padding) edges are fine, and orientation matters. The polygon must first be
clipped to P's upper hemisphere (the plane through P with normal n): the
formula integrates cos(theta_r), which would go negative below the horizon.

Polygons are passed in fixed-capacity arrays (N, K, 3) with a vertex count per
row (N,); slots at or beyond the count are ignored by ``form_factor`` and
are filled with the last real vertex by ``clip_to_hemisphere``.
"""
from __future__ import annotations

import numpy as np

from ..vec3 import all_last, count_last, norm, take_slots

_INV_2PI = 1.0 / (2.0 * np.pi)


def _check(points, normals, polygons, counts):
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    polygons = np.asarray(polygons, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {points.shape}")
    n = len(points)
    if normals.shape != (n, 3):
        raise ValueError(f"normals must have shape ({n}, 3) like points, got {normals.shape}")
    if polygons.ndim != 3 or polygons.shape[0] != n or polygons.shape[2] != 3:
        raise ValueError(f"polygons must be an ({n}, K, 3) array, got shape {polygons.shape}")
    counts_arr = np.asarray(counts)
    if counts_arr.shape != (n,) or not np.issubdtype(counts_arr.dtype, np.integer):
        raise ValueError(f"counts must be an integer array of shape ({n},), got {counts_arr.dtype} {counts_arr.shape}")
    counts_arr = counts_arr.astype(np.int64)
    k = polygons.shape[1]
    if np.any(counts_arr < 0) or np.any(counts_arr > k):
        raise ValueError(f"counts must lie in [0, {k}] (the polygon capacity)")
    if not np.all(np.isfinite(points)):
        raise ValueError("points contain NaN or infinite coordinates")
    if not np.all(np.isfinite(normals)):
        raise ValueError("normals contain NaN or infinite components")
    # Only the real vertices have to be finite: padding may hold anything.
    real = np.arange(k)[None, :] < counts_arr[:, None]
    if not np.isfinite(polygons).all() and not np.all(np.isfinite(polygons[real])):
        raise ValueError("polygons contain NaN or infinite coordinates")
    return points, normals, polygons, counts_arr


def _next_slots(z: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``z[n, next(j)]`` for per-slot values z (N, K), next(j) the slot of
    the vertex after slot j along polygon n: j + 1, wrapping to 0 at the
    row's own count; slots at or beyond the count get some other row
    entry (callers mask them). A shifted copy and one wrap per row, not a
    gather through an (N, K) index array."""
    out = np.empty_like(z)
    out[:, :-1] = z[:, 1:]
    out[:, -1] = z[:, 0]
    out[np.arange(len(z)), counts - 1] = z[:, 0]  # a row of count 0 writes its last slot: masked
    return out


def _pad_with_last(polygons: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Fill slots >= count with the last real vertex (zero-length edges)."""
    k = polygons.shape[1]
    src = np.minimum(np.arange(k)[None, :], np.maximum(counts - 1, 0)[:, None])
    return take_slots(polygons, src)


def clip_to_hemisphere(points, normals, polygons, counts):
    """Sutherland-Hodgman clip of each polygon against the half-space
    n . (x - P) >= 0 of its point (vectorised over N and over the slots).

    Returns ``(clipped (N, M, 3), counts (N,))`` with M = K + 1, enough for
    any convex input (M = K where no row is cut and K <=
    ``_UNPADDED_MAX``). A non-convex polygon can cross the plane more than
    twice; then M grows to the largest clipped count so nothing is lost.
    Unused slots repeat the row's last real vertex (rows with no vertex left
    repeat P), so padded edges have zero length and contribute nothing.
    The normals need not be unit length.
    """
    clipped, clipped_counts, _ = _clip(*_check(points, normals, polygons, counts))
    return clipped, clipped_counts


# Polygons of at most this many vertices, none of them cut, keep their K
# slots (no padding slot): a sum of at most 7 terms runs in order in numpy,
# so one trailing zero term more or less leaves every row's bits as they are
# and a batch's answer does not depend on whether another row was cut.
_UNPADDED_MAX = 6


def _clip(points, normals, polygons, counts):
    """``clip_to_hemisphere`` on checked arrays, plus the per-coordinate
    vectors P -> vertex of the result when it is ``polygons`` itself
    (else None), which ``_lambert_sum`` would compute again."""
    n_rows, k = polygons.shape[:2]
    slot = np.arange(k)[None, :]
    real = slot < counts[:, None]
    # Signed heights above the horizon, per coordinate (contiguous (N, K)
    # operands) in ``vec3.dot``'s order.
    r = [polygons[:, :, j] - points[:, j, None] for j in range(3)]
    d_cur = (r[0] * normals[:, 0, None] + r[2] * normals[:, 2, None]) + r[1] * normals[:, 1, None]
    in_cur = d_cur >= 0.0
    # Rows wholly above the horizon (most of them) come out as they went in,
    # padded with their last vertex: only the others are clipped.
    whole = all_last(in_cur | ~real) & (counts > 0)
    cut = np.flatnonzero(~whole)
    if cut.size:
        c_pts, c_cur, c_real, c_d = points[cut], polygons[cut], real[cut], d_cur[cut]
        c_nxt = np.where(slot + 1 < counts[cut][:, None], slot + 1, 0)
        nex = take_slots(c_cur, c_nxt)
        d_nex = take_slots(c_d, c_nxt)
        c_in = in_cur[cut]
        crossing = c_real & (c_in != (d_nex >= 0.0))
        # Intersection with the plane; the denominator is non-zero wherever the
        # edge actually crosses (the two signed distances differ in sign).
        denom = np.where(crossing, c_d - d_nex, 1.0)
        t = np.where(crossing, c_d / denom, 0.0)
        hit = c_cur + t[:, :, None] * (nex - c_cur)
        # Each edge emits its start vertex if inside, then the crossing point.
        emitted = np.stack([c_cur, hit], axis=2).reshape(cut.size, 2 * k, 3)
        mask = np.stack([c_real & c_in, crossing], axis=2).reshape(cut.size, 2 * k)
        cut_counts = count_last(mask)
    else:
        cut_counts = np.zeros(0, dtype=np.int64)
    new_counts = counts.copy()
    new_counts[cut] = cut_counts
    m = max(k + 1, int(cut_counts.max()) if cut.size else 0)
    if not cut.size:  # nothing to clip (the common case): no row gathers
        if k <= _UNPADDED_MAX:
            if np.all(counts == k):
                return polygons, new_counts, r
            m = k
        return take_slots(polygons, np.minimum(np.arange(m)[None, :], (counts - 1)[:, None])), new_counts, None
    out = np.empty((n_rows, m, 3))
    w = np.flatnonzero(whole)
    if w.size:
        src = np.minimum(np.arange(m)[None, :], (counts[w] - 1)[:, None])
        out[w] = take_slots(polygons[w], src)
    if cut.size:
        sub = np.empty((cut.size, m, 3))
        sub[:] = c_pts[:, None, :]
        rows, cols = np.nonzero(mask)
        pos = np.cumsum(mask, axis=1) - 1
        sub[rows, pos[rows, cols]] = emitted[rows, cols]
        has = cut_counts > 0
        sub[has] = _pad_with_last(sub[has], cut_counts[has])
        out[cut] = sub
    return out, new_counts, None


def _lambert_sum(points, normals_unit, polygons, counts, rel=None):
    """Unclipped signed Lambert sum (see ``form_factor`` for the sign).
    Worked on per coordinate ((N, K) arrays, contiguous: several times
    faster than strided (N, K, 3) views) with the operations, and their
    order, of ``vec3.cross``, ``norm`` and ``dot``."""
    k = polygons.shape[1]
    real = np.arange(k)[None, :] < counts[:, None]
    r0 = [polygons[:, :, j] - points[:, j, None] for j in range(3)] if rel is None else rel
    r1 = [_next_slots(z, counts) for z in r0]
    # r_{i+1} x r_i (not r_i x r_{i+1}): makes a polygon that is
    # counter-clockwise seen from P (Newell normal towards P) positive.
    c = [r1[1] * r0[2] - r1[2] * r0[1], r1[2] * r0[0] - r1[0] * r0[2], r1[0] * r0[1] - r1[1] * r0[0]]
    c_len = np.sqrt((c[0] * c[0] + c[1] * c[1]) + c[2] * c[2])
    # atan2 of |cross| and dot stays accurate for tiny and near-pi angles.
    theta = np.arctan2(c_len, (r0[0] * r1[0] + r0[2] * r1[2]) + r0[1] * r1[1])
    ok = real & (c_len > 0.0)
    n = normals_unit
    cos_u = ((c[0] * n[:, 0, None] + c[2] * n[:, 2, None]) + c[1] * n[:, 1, None]) / np.where(ok, c_len, 1.0)
    f = np.where(ok, theta * cos_u, 0.0).sum(axis=1) * _INV_2PI
    return np.where(counts >= 3, f, 0.0)


def form_factor(points, normals, polygons, counts) -> np.ndarray:
    """Signed point-to-polygon form factor, (N,).

    ``points`` (N, 3) receiver positions P, ``normals`` (N, 3) receiver
    normals n (any non-zero length; normalised here), ``polygons`` (N, K, 3)
    with ``counts`` (N,) real vertices per row. Each polygon is clipped to
    P's upper hemisphere, then F = (1/2pi) sum_i Theta_i (n . u_i).

    Sign convention: F > 0 when the polygon is counter-clockwise as seen
    from P, i.e. when its Newell normal points towards P (so a light face,
    counter-clockwise seen from its emitting side, is positive for the
    points it lights); the reversed polygon gives -F. For a polygon that
    fills the whole upper hemisphere |F| = 1. Rows with count < 3, and
    polygons wholly below the horizon, give 0.
    """
    points, normals, polygons, counts = _check(points, normals, polygons, counts)
    length = norm(normals)
    if np.any(length == 0.0):
        raise ValueError("normals contain zero-length vectors")
    if len(points) == 0:
        return np.zeros(0)
    clipped, clipped_counts, rel = _clip(points, normals, polygons, counts)
    return _lambert_sum(points, normals / length[:, None], clipped, clipped_counts, rel)


def polygon_form_factor(point, normal, polygon) -> float:
    """``form_factor`` for one point and one polygon (K, 3)."""
    polygon = np.asarray(polygon, dtype=np.float64)
    if polygon.ndim != 2 or polygon.shape[1] != 3:
        raise ValueError(f"polygon must be a (K, 3) array, got shape {polygon.shape}")
    point = np.asarray(point, dtype=np.float64).reshape(1, 3)
    normal = np.asarray(normal, dtype=np.float64).reshape(1, 3)
    return float(form_factor(point, normal, polygon[None], np.array([len(polygon)]))[0])
