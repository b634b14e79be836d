"""Exact analytic visibility backends for tests and references.

Subclasses of ``core.visibility.interface.Visibility`` that answer segment queries
exactly (closed-form sphere, slab-clipping convex polytope and Moller-Trumbore
triangle tests), fully vectorised with numpy: the independent truth the
paper's algorithm (which only ever asks "is this segment blocked?") is
checked against.

Semantics, the same for every backend and the same as a ray tracer's: a
segment is blocked when it meets an occluder's *surface* strictly inside the
(already trimmed) segment, 0 < t < 1. Tangent (grazing) contacts do not
block. ``_first_hit`` returns the nearest surface hit at Euclidean distance
0 < d <= max_distance along the normalised direction, the geometric normal
flipped to face the ray origin, and a face index (sphere index, global plane
index, triangle index; offset per member in ``Union``).
"""
from __future__ import annotations

import numpy as np

from ..core.visibility.interface import Visibility, as_points, no_hits

# Work arrays are (rays chunk, primitives); this bounds their element count.
_CHUNK_ELEMENTS = 1 << 21


def _chunks(n_rays: int, n_prims: int):
    step = max(1, _CHUNK_ELEMENTS // max(1, n_prims))
    for lo in range(0, n_rays, step):
        yield slice(lo, min(n_rays, lo + step))


def _facing(normals, directions):
    """Factor (N, 1) flipping each normal to face the ray origin."""
    return np.where(np.einsum("nj,nj->n", normals, directions) > 0.0, -1.0, 1.0)[:, None]



class SphereOccluders(Visibility):
    """Spheres ``centers`` (S, 3), ``radii`` (S,); a segment is blocked
    where it crosses a sphere's surface (see the module docstring)."""

    def __init__(self, centers, radii, segment_epsilon: float = 1e-4):
        super().__init__(segment_epsilon)
        self.centers = as_points("centers", centers)
        self.radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        if self.radii.shape != (len(self.centers),) or not np.all(np.isfinite(self.radii)) or np.any(self.radii <= 0):
            raise ValueError(f"radii must be {len(self.centers)} finite positive numbers")
        self.n_faces = len(self.centers)

    def _roots(self, o, d):
        """Parameters (N, S) of the entry and exit points of o + t d, and
        whether the line crosses each sphere (not merely touches it)."""
        oc = o[:, None, :] - self.centers[None]
        a = np.einsum("nj,nj->n", d, d)[:, None]
        b = np.einsum("nsj,nj->ns", oc, d)
        c = np.einsum("nsj,nsj->ns", oc, oc) - self.radii[None] ** 2
        disc = b * b - a * c
        crosses = disc > 0.0
        sq = np.sqrt(np.where(crosses, disc, 0.0))
        return (-b - sq) / a, (-b + sq) / a, crosses

    def _blocked(self, origins, targets):
        out = np.zeros(len(origins), bool)
        d = targets - origins
        for s in _chunks(len(origins), self.n_faces):
            t0, t1, crosses = self._roots(origins[s], d[s])
            surf = ((t0 > 0.0) & (t0 < 1.0)) | ((t1 > 0.0) & (t1 < 1.0))
            out[s] = np.any(crosses & surf, axis=1)
        return out

    def _first_hit(self, origins, directions, max_distance):
        d = directions  # unit length (Visibility.first_hit)
        hit, dist, normal, face = no_hits(len(origins))
        for s in _chunks(len(origins), self.n_faces):
            t0, t1, crosses = self._roots(origins[s], d[s])
            t = np.where(t0 > 0.0, t0, t1)  # from inside a sphere: its exit
            t = np.where(crosses & (t > 0.0) & (t <= max_distance), t, np.inf)
            best = np.argmin(t, axis=1)
            tb = t[np.arange(len(t)), best]
            ok = np.isfinite(tb)
            hit[s], dist[s], face[s] = ok, tb, np.where(ok, best, -1)
            p = origins[s] + d[s] * np.where(ok, tb, 0.0)[:, None]
            nrm = (p - self.centers[best]) / self.radii[best][:, None]
            nrm *= _facing(nrm, d[s])
            normal[s] = np.where(ok[:, None], nrm, 0.0)
        dist[~hit] = np.inf
        return hit, dist, normal, face


def _hull_planes(vertices, tol=1e-9):
    """Facet planes (normals (k, 3), offsets (k,)) of the convex hull of a
    small point set, by brute force over point triples: a triple spans a
    facet when every point lies on one side of its plane. O(M^4) work, so
    meant for test shapes of up to 128 vertices."""
    v = as_points("vertices", vertices)
    m = len(v)
    if m < 4:
        raise ValueError("a polytope needs at least 4 vertices")
    if m > 128:
        raise ValueError(f"from_vertices is brute force; {m} vertices is too many (at most 128)")
    scale = np.ptp(v, axis=0).max()
    eps = tol * scale
    triples = np.array([(a, b, c) for a in range(m) for b in range(a + 1, m) for c in range(b + 1, m)])
    normals, offsets = [], []
    for lo in range(0, len(triples), 1 << 15):
        i, j, k = triples[lo:lo + (1 << 15)].T
        n = np.cross(v[j] - v[i], v[k] - v[i])
        length = np.linalg.norm(n, axis=1)
        keep = length > 1e-12 * scale * scale
        n, i = n[keep] / length[keep, None], i[keep]
        off = np.einsum("tj,tj->t", n, v[i])
        side = v @ n.T - off[None]  # (M, triples)
        below, above = np.all(side <= eps, axis=0), np.all(side >= -eps, axis=0)
        normals += [n[below], -n[above]]
        offsets += [off[below], -off[above]]
    normals, offsets = np.vstack(normals), np.concatenate(offsets)
    if len(normals) == 0 or np.all(np.abs(v @ normals[0] - offsets[0]) <= eps):
        raise ValueError("vertices are coplanar: no solid convex hull")
    # Coplanar points give the same facet many times: keep one of each.
    key = np.round(np.hstack([normals, offsets[:, None] / scale]) / 1e-7).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return normals[first], offsets[first]


class ConvexPolytopes(Visibility):
    """Convex polytopes, each ``(normals (k, 3), offsets (k,))``: x is inside
    iff n . x <= d for all its planes (outward normals; rescaled to unit
    length here). Segments are clipped against each polytope's planes
    (Cyrus-Beck); blocked where one crosses the boundary. Face indices
    number the planes in order, polytope after polytope."""

    def __init__(self, polytopes, segment_epsilon: float = 1e-4):
        super().__init__(segment_epsilon)
        polytopes = list(polytopes)
        if not polytopes:
            raise ValueError("ConvexPolytopes needs at least one polytope")
        k_max = max(len(np.asarray(p[1]).reshape(-1)) for p in polytopes)
        # Padded planes (0 . x <= 1) are always satisfied, so they change nothing.
        self.normals = np.zeros((len(polytopes), k_max, 3))
        self.offsets = np.ones((len(polytopes), k_max))
        self.plane_index = np.full((len(polytopes), k_max), -1, np.int64)
        start = 0
        for p, (nrm, off) in enumerate(polytopes):
            nrm = np.asarray(nrm, dtype=np.float64)
            off = np.asarray(off, dtype=np.float64).reshape(-1)
            if nrm.ndim != 2 or nrm.shape[1] != 3 or off.shape != (len(nrm),) or len(nrm) < 4:
                raise ValueError(f"polytope {p}: needs normals (k>=4, 3) and offsets (k,), "
                                 f"got {nrm.shape} and {off.shape}")
            length = np.linalg.norm(nrm, axis=1)
            if not (np.all(np.isfinite(nrm)) and np.all(np.isfinite(off)) and np.all(length > 0)):
                raise ValueError(f"polytope {p}: plane normals must be finite and non-zero, offsets finite")
            k = len(nrm)
            self.normals[p, :k] = nrm / length[:, None]
            self.offsets[p, :k] = off / length
            self.plane_index[p, :k] = np.arange(start, start + k)
            start += k
        self.n_faces = start

    @classmethod
    def box(cls, lo, hi, segment_epsilon: float = 1e-4) -> "ConvexPolytopes":
        return cls([box_planes(lo, hi)], segment_epsilon)

    @classmethod
    def from_vertices(cls, *vertex_sets, segment_epsilon: float = 1e-4) -> "ConvexPolytopes":
        """One polytope per vertex array: the convex hull of its points."""
        return cls([_hull_planes(v) for v in vertex_sets], segment_epsilon)

    def _interval(self, o, d):
        """Entry/exit parameters (N, P) of o + t d in each polytope, and the
        (N, P) plane slots achieving them (Liang-Barsky/Cyrus-Beck clip)."""
        num = self.offsets[None] - np.einsum("pkj,nj->npk", self.normals, o)
        den = np.einsum("pkj,nj->npk", self.normals, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        parallel = den == 0.0
        t_in = np.where(den < 0.0, t, -np.inf)
        t_out = np.where(den > 0.0, t, np.inf)
        # A ray parallel to a plane and outside it misses the polytope.
        t_out = np.where(parallel & (num < 0.0), -np.inf, t_out)
        k_in, k_out = np.argmax(t_in, axis=2), np.argmin(t_out, axis=2)
        t0 = np.take_along_axis(t_in, k_in[..., None], axis=2)[..., 0]
        t1 = np.take_along_axis(t_out, k_out[..., None], axis=2)[..., 0]
        return t0, t1, k_in, k_out

    def _blocked(self, origins, targets):
        out = np.zeros(len(origins), bool)
        d = targets - origins
        for s in _chunks(len(origins), self.normals.shape[0] * self.normals.shape[1]):
            t0, t1, _, _ = self._interval(origins[s], d[s])
            surf = ((t0 > 0.0) & (t0 < 1.0)) | ((t1 > 0.0) & (t1 < 1.0))
            out[s] = np.any((t0 < t1) & surf, axis=1)
        return out

    def _first_hit(self, origins, directions, max_distance):
        d = directions  # unit length (Visibility.first_hit)
        hit, dist, normal, face = no_hits(len(origins))
        for s in _chunks(len(origins), self.normals.shape[0] * self.normals.shape[1]):
            t0, t1, k_in, k_out = self._interval(origins[s], d[s])
            entering = t0 > 0.0
            t = np.where(entering, t0, t1)  # from inside: where it leaves
            k = np.where(entering, k_in, k_out)
            t = np.where((t0 < t1) & (t > 0.0) & (t <= max_distance), t, np.inf)
            best = np.argmin(t, axis=1)
            rows = np.arange(len(t))
            tb, kb = t[rows, best], k[rows, best]
            ok = np.isfinite(tb)
            nrm = self.normals[best, kb]
            nrm = nrm * _facing(nrm, d[s])
            hit[s], dist[s] = ok, tb
            normal[s] = np.where(ok[:, None], nrm, 0.0)
            face[s] = np.where(ok, self.plane_index[best, kb], -1)
        return hit, dist, normal, face


def box_planes(lo, hi):
    """Planes of the axis-aligned box [lo, hi]."""
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    hi = np.asarray(hi, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(f"box needs finite lo < hi, got {lo} and {hi}")
    eye = np.eye(3)
    return np.vstack([eye, -eye]), np.concatenate([hi, -lo])


def _frame(axis):
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def pyramid_vertices(apex, base_center, radius, sides: int) -> np.ndarray:
    """Vertices (sides + 1, 3) of a right pyramid (a cone for many sides):
    the apex, then the base polygon inscribed in the circle of ``radius``."""
    apex = np.asarray(apex, dtype=np.float64).reshape(3)
    base_center = np.asarray(base_center, dtype=np.float64).reshape(3)
    axis = apex - base_center
    if not (sides >= 3 and radius > 0 and np.linalg.norm(axis) > 0):
        raise ValueError("pyramid needs sides >= 3, radius > 0 and apex != base centre")
    u, v = _frame(axis)
    a = 2.0 * np.pi * np.arange(sides) / sides
    ring = base_center + radius * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
    return np.vstack([apex[None], ring])


def pyramid_planes(apex, base_center, radius, sides: int):
    """Planes (normals (sides + 1, 3), offsets) of ``pyramid_vertices``."""
    verts = pyramid_vertices(apex, base_center, radius, sides)
    apex, ring = verts[0], verts[1:]
    n = np.cross(ring - apex, np.roll(ring, -1, axis=0) - apex)
    centroid = verts.mean(axis=0)
    # Outward: the centroid (inside) must be on the negative side.
    n *= np.where(n @ (centroid - apex) > 0.0, -1.0, 1.0)[:, None]
    axis = apex - np.asarray(base_center, dtype=np.float64)
    normals = np.vstack([n / np.linalg.norm(n, axis=1)[:, None], -axis / np.linalg.norm(axis)])
    offsets = np.concatenate([normals[:-1] @ apex, [normals[-1] @ ring[0]]])
    return normals, offsets


class TriangleSoup(Visibility):
    """Triangles ``vertices`` (V, 3), ``triangles`` (T, 3) indices; brute-force
    Moller-Trumbore ("Fast, minimum storage ray-triangle intersection",
    1997) over every triangle, chunked over rays. Non-convex scenes."""

    def __init__(self, vertices, triangles, segment_epsilon: float = 1e-4):
        super().__init__(segment_epsilon)
        v = as_points("vertices", vertices)
        tri = np.asarray(triangles)
        if tri.ndim != 2 or tri.shape[1] != 3 or not np.issubdtype(tri.dtype, np.integer):
            raise ValueError(f"triangles must be an integer (T, 3) array, got {tri.dtype} {tri.shape}")
        if len(tri) == 0 or tri.min() < 0 or tri.max() >= len(v):
            raise ValueError("triangles must be non-empty and index existing vertices")
        self.v0 = v[tri[:, 0]]
        self.e1 = v[tri[:, 1]] - self.v0
        self.e2 = v[tri[:, 2]] - self.v0
        self.n_faces = len(tri)
        ng = np.cross(self.e1, self.e2)
        self.geometric_normals = ng / np.maximum(np.linalg.norm(ng, axis=1), 1e-300)[:, None]

    def _intersect(self, o, d):
        """Ray parameters (N, T) of the hits of o + t d (inf where none)."""
        p = np.cross(d[:, None, :], self.e2[None])
        det = np.einsum("tj,ntj->nt", self.e1, p)
        ok = det != 0.0
        inv = 1.0 / np.where(ok, det, 1.0)
        tv = o[:, None, :] - self.v0[None]
        u = np.einsum("ntj,ntj->nt", tv, p) * inv
        q = np.cross(tv, self.e1[None])
        v = np.einsum("nj,ntj->nt", d, q) * inv
        t = np.einsum("tj,ntj->nt", self.e2, q) * inv
        ok &= (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0)
        return np.where(ok, t, np.inf)

    def _blocked(self, origins, targets):
        out = np.zeros(len(origins), bool)
        d = targets - origins
        for s in _chunks(len(origins), 8 * self.n_faces):
            t = self._intersect(origins[s], d[s])
            out[s] = np.any((t > 0.0) & (t < 1.0), axis=1)
        return out

    def _first_hit(self, origins, directions, max_distance):
        d = directions  # unit length (Visibility.first_hit)
        hit, dist, normal, face = no_hits(len(origins))
        for s in _chunks(len(origins), 8 * self.n_faces):
            t = self._intersect(origins[s], d[s])
            t = np.where((t > 0.0) & (t <= max_distance), t, np.inf)
            best = np.argmin(t, axis=1)
            tb = t[np.arange(len(t)), best]
            ok = np.isfinite(tb)
            nrm = self.geometric_normals[best]
            nrm = nrm * _facing(nrm, d[s])
            hit[s], dist[s] = ok, tb
            normal[s] = np.where(ok[:, None], nrm, 0.0)
            face[s] = np.where(ok, best, -1)
        return hit, dist, normal, face


def torus_mesh(center, major: float, minor: float, n_major: int = 32, n_minor: int = 16):
    """(vertices, triangles) of a torus around the z axis through ``center``:
    a non-convex test occluder for ``TriangleSoup``."""
    if not (major > minor > 0 and n_major >= 3 and n_minor >= 3):
        raise ValueError("torus needs major > minor > 0 and at least 3 segments each way")
    a = 2.0 * np.pi * np.arange(n_major) / n_major
    b = 2.0 * np.pi * np.arange(n_minor) / n_minor
    A, B = np.meshgrid(a, b, indexing="ij")
    rho = major + minor * np.cos(B)
    verts = np.stack([rho * np.cos(A), rho * np.sin(A), minor * np.sin(B)], axis=-1).reshape(-1, 3)
    verts = verts + np.asarray(center, dtype=np.float64).reshape(3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    i1, j1 = (i + 1) % n_major, (j + 1) % n_minor
    idx = lambda ii, jj: (ii * n_minor + jj).reshape(-1)
    tris = np.concatenate([np.stack([idx(i, j), idx(i1, j), idx(i1, j1)], 1),
                           np.stack([idx(i, j), idx(i1, j1), idx(i, j1)], 1)])
    return verts, tris


class Union(Visibility):
    """Several backends as one scene: blocked if any member blocks; first
    hit is the nearest over members, face indices offset member by member."""

    def __init__(self, *backends, segment_epsilon: float = 1e-4):
        super().__init__(segment_epsilon)
        if not backends or not all(isinstance(b, Visibility) for b in backends):
            raise ValueError("Union needs one or more Visibility backends")
        self.backends = backends
        self.n_faces = sum(getattr(b, "n_faces", 0) for b in backends)

    def _blocked(self, origins, targets):
        # Members' _blocked directly: trimmed once here, counted once here.
        out = np.zeros(len(origins), bool)
        for b in self.backends:
            out |= np.asarray(b._blocked(origins, targets), dtype=bool)
        return out

    def _first_hit(self, origins, directions, max_distance):
        hit, dist, normal, face = no_hits(len(origins))
        offset = 0
        for b in self.backends:
            h, t, n, f = b._first_hit(origins, directions, max_distance)
            better = h & (t < dist)
            hit |= better
            dist = np.where(better, t, dist)
            normal = np.where(better[:, None], n, normal)
            face = np.where(better, f + offset, face)
            offset += getattr(b, "n_faces", 0)
        return hit, dist, normal, face
