"""UV seams: make the texels on the two sides of a seam agree.

A seam is an edge shared in 3D by two triangles whose UVs are split there:
the two sides are baked independently, at texel centres that lie on
different sides of the 3D edge, so a bilinear lookup on each side of the
same 3D point returns different values and a line shows. As in seam
erasure (Liu, Ferguson, Jacobson, Gingold, "Seamless", 2017) and the seam
fixers of The Lightmapper, Bakery and Godot, we sample each seam edge at
points spaced finer than a texel, and make the bilinear lookups of the two
sides agree there, changing the texels as little as possible: each sample
asks bilinear(A) = bilinear(B), a row of a sparse system A v = 0 over the
texels the seams read, and the least change to the baked values v0 that
satisfies it is v = v0 - Aᵀ y with (A Aᵀ) y = A v0, solved by conjugate
gradients (Jacobi-preconditioned) with matrix-free products. Everything is vectorised over
samples (no Python loop per texel or sample).

Which edges: shared by exactly two triangles in 3D (positions equal to
``weld`` × the mesh size), with UVs that differ by more than ``uv_tol`` at
an endpoint, and, with ``max_normal_angle``, whose corner normals on the
two sides agree within that angle (a crease is a real discontinuity of
irradiance; the shadow factor may be blended across creases too).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SeamSamples:
    """Matching points on the two sides of every seam, in texel coordinates
    of an image ``resolution`` = (h, w) (x right, y up from the bottom row,
    texel centres at integer + 0.5)."""

    a: np.ndarray  # (S, 2) side A, (x, y)
    b: np.ndarray  # (S, 2) side B
    edge: np.ndarray  # (S,) seam edge index of each sample
    resolution: tuple

    def __len__(self) -> int:
        return len(self.a)


def find_seams(positions, uv, normals=None, weld: float = 1e-6, uv_tol: float = 1e-6,
               max_normal_angle: float = 180.0):
    """Seam edges of a triangle soup: (E, 2, 2) UVs of each edge's two
    endpoints on side A, the same on side B (endpoint k of A and of B are the
    same 3D point). ``positions`` (T,3,3), ``uv`` (T,3,2), ``normals``
    (T,3,3) optional (needed for ``max_normal_angle`` < 180)."""
    p = np.asarray(positions, dtype=np.float64)
    t = np.asarray(uv, dtype=np.float64)
    T = len(p)
    if T == 0:
        return np.zeros((0, 2, 2)), np.zeros((0, 2, 2))
    flat = p.reshape(-1, 3)
    size = max(float(np.linalg.norm(flat.max(axis=0) - flat.min(axis=0))), 1e-12)
    q = np.round(flat / (weld * size)).astype(np.int64)
    # Vertex ids: equal quantised positions are one 3D vertex.
    _, vid = np.unique(q, axis=0, return_inverse=True)
    vid = vid.reshape(T, 3)
    i0 = np.array([0, 1, 2])
    i1 = np.array([1, 2, 0])
    ea, eb = vid[:, i0].ravel(), vid[:, i1].ravel()  # (3T,)
    tri = np.repeat(np.arange(T), 3)
    c0, c1 = np.tile(i0, T), np.tile(i1, T)
    lo, hi = np.minimum(ea, eb), np.maximum(ea, eb)
    keep = lo != hi
    key = lo.astype(np.int64) * (int(vid.max()) + 1) + hi
    order = np.lexsort((np.arange(len(key)), key))
    order = order[keep[order]]
    k = key[order]
    # Edges used by exactly two triangles.
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    counts = np.diff(np.r_[starts, len(k)])
    pair = starts[counts == 2]
    e1, e2 = order[pair], order[pair + 1]
    # Orient both sides from the lower vertex id to the higher.
    def ends(e):
        flip = ea[e] > eb[e]
        first = np.where(flip, c1[e], c0[e])
        second = np.where(flip, c0[e], c1[e])
        return tri[e], first, second

    ta, fa, sa = ends(e1)
    tb, fb, sb = ends(e2)
    uva = np.stack([t[ta, fa], t[ta, sa]], axis=1)
    uvb = np.stack([t[tb, fb], t[tb, sb]], axis=1)
    split = np.any(np.abs(uva - uvb) > uv_tol, axis=(1, 2))
    if normals is not None and max_normal_angle < 180.0:
        n = np.asarray(normals, dtype=np.float64)
        cos = math.cos(math.radians(max_normal_angle))
        d0 = np.einsum("ij,ij->i", n[ta, fa], n[tb, fb])
        d1 = np.einsum("ij,ij->i", n[ta, sa], n[tb, sb])
        split &= (d0 >= cos) & (d1 >= cos)
    return uva[split], uvb[split]


def sample_seams(uva, uvb, resolution, per_texel: float = 3.0) -> SeamSamples:
    """Points along each seam edge, ``per_texel`` per texel of its longer
    side, at matching parameters on both sides."""
    h, w = resolution
    scale = np.array([w, h], dtype=np.float64)
    a = np.asarray(uva, dtype=np.float64) * scale
    b = np.asarray(uvb, dtype=np.float64) * scale
    if len(a) == 0:
        z = np.zeros((0, 2))
        return SeamSamples(z, z, np.zeros(0, dtype=np.int64), (h, w))
    la = np.linalg.norm(a[:, 1] - a[:, 0], axis=1)
    lb = np.linalg.norm(b[:, 1] - b[:, 0], axis=1)
    n = np.maximum(1, np.ceil(per_texel * np.maximum(la, lb))).astype(np.int64)
    edge = np.repeat(np.arange(len(a)), n)
    first = np.cumsum(n) - n
    k = np.arange(int(n.sum())) - np.repeat(first, n)
    s = ((k + 0.5) / np.repeat(n, n))[:, None]
    pa = a[edge, 0] * (1 - s) + a[edge, 1] * s
    pb = b[edge, 0] * (1 - s) + b[edge, 1] * s
    return SeamSamples(pa, pb, edge, (h, w))


def _footprint(pts, h, w):
    """The four texels (S,4) (flat indices) and bilinear weights (S,4) of
    points in texel coordinates (clamped at the image's edges)."""
    f = pts - 0.5
    x0 = np.floor(f[:, 0])
    y0 = np.floor(f[:, 1])
    fx, fy = f[:, 0] - x0, f[:, 1] - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xs = np.clip(np.stack([x0, x0 + 1, x0, x0 + 1], axis=1), 0, w - 1)
    ys = np.clip(np.stack([y0, y0, y0 + 1, y0 + 1], axis=1), 0, h - 1)
    wts = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return ys * w + xs, wts


def bilinear(image, pts):
    """Bilinear lookups (S, C) of ``image`` (h, w, C) at texel coordinates."""
    h, w = image.shape[:2]
    idx, wts = _footprint(pts, h, w)
    flat = image.reshape(h * w, -1)
    return np.einsum("sk,skc->sc", wts, flat[idx])


def seam_jumps(image, samples: SeamSamples) -> np.ndarray:
    """|A - B| (S,) of the bilinear lookups on the two sides (max over channels)."""
    if len(samples) == 0:
        return np.zeros(0)
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[:, :, None]
    return np.abs(bilinear(img, samples.a) - bilinear(img, samples.b)).max(axis=1)


def blend_seams(image, samples: SeamSamples, iterations: int = 400, tolerance: float = 1e-6) -> np.ndarray:
    """``image`` (h, w, C) with the texels around every seam changed so the
    two sides' bilinear lookups agree, by the least change (see the module
    note); other texels are untouched. Returns a new float32 array."""
    img = np.asarray(image)
    squeeze = img.ndim == 2
    x = (img[:, :, None] if squeeze else img).astype(np.float64).copy()
    h, w, c = x.shape
    if len(samples) == 0:
        return x.astype(np.float32)[:, :, 0] if squeeze else x.astype(np.float32)
    ia, wa = _footprint(samples.a, h, w)
    ib, wb = _footprint(samples.b, h, w)
    idx = np.concatenate([ia, ib], axis=1)  # (S, 8)
    wts = np.concatenate([wa, -wb], axis=1)  # the constraint's row: A - B = 0
    touched, local = np.unique(idx, return_inverse=True)
    local = local.reshape(idx.shape)
    v0 = x.reshape(h * w, c)[touched]  # (U, C) the texels the seams read
    n_u = len(touched)

    def a_mul(v):  # (U, C) -> (S, C): the constraints' residuals
        return np.einsum("sk,skc->sc", wts, v[local])

    def at_mul(r):  # (S, C) -> (U, C)
        out = np.zeros((n_u, c))
        np.add.at(out, local.ravel(), (wts[:, :, None] * r[:, None, :]).reshape(-1, c))
        return out

    # The least change: v = v0 - Aᵀ y with (A Aᵀ) y = A v0, by conjugate
    # gradients (A Aᵀ is positive semi-definite and A v0 lies in its range),
    # preconditioned by its diagonal (each row's squared weights).
    diag = np.einsum("sk,sk->s", wts, wts)[:, None]
    inv = np.where(diag > 1e-12, 1.0 / np.maximum(diag, 1e-12), 0.0)
    b = a_mul(v0)
    y = np.zeros_like(b)
    r = b.copy()
    z = inv * r
    p = z.copy()
    rz = np.einsum("sc,sc->c", r, z)
    stop = (tolerance ** 2) * max(float(np.einsum("sc,sc->", b, b)), 1e-300)
    for _ in range(iterations):
        if float(np.einsum("sc,sc->", r, r)) <= stop:
            break
        q = a_mul(at_mul(p))
        pq = np.einsum("sc,sc->c", p, q)
        alpha = np.where(pq > 0, rz / np.where(pq > 0, pq, 1.0), 0.0)
        y += alpha * p
        r -= alpha * q
        z = inv * r
        rz_new = np.einsum("sc,sc->c", r, z)
        p = z + np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1.0), 0.0) * p
        rz = rz_new
    v = v0 - at_mul(y)
    out = x.reshape(h * w, c)
    out[touched] = v
    out = out.reshape(h, w, c).astype(np.float32)
    return out[:, :, 0] if squeeze else out


def texel_jumps(image, mask, away_from=None, radius: int = 2) -> np.ndarray:
    """|difference| (N,) between horizontally and vertically adjacent texels
    that are both covered (``mask``), leaving out those within ``radius``
    texels of the points ``away_from`` (S, 2) (the seams): the image's own
    texel-to-texel variation, the yardstick a seam's jump is held to."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[:, :, None]
    m = np.asarray(mask, dtype=bool).copy()
    h, w = m.shape
    if away_from is not None and len(away_from):
        near = np.zeros_like(m)
        cx = np.floor(away_from[:, 0]).astype(np.int64)
        cy = np.floor(away_from[:, 1]).astype(np.int64)
        for dy in range(-radius, radius + 1):
            for dx in range(-radius, radius + 1):
                near[np.clip(cy + dy, 0, h - 1), np.clip(cx + dx, 0, w - 1)] = True
        m &= ~near
    dx = np.abs(img[:, 1:] - img[:, :-1]).max(axis=2)[m[:, 1:] & m[:, :-1]]
    dy = np.abs(img[1:] - img[:-1]).max(axis=2)[m[1:] & m[:-1]]
    return np.concatenate([dx, dy])
