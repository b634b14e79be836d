"""Segment visibility on Blender's ``mathutils.bvhtree.BVHTree``.

The fallback backend of the visibility interface (``core/visibility/interface.py``)
used where Embree is unavailable: the occluder triangles go into one BVH and
every (already trimmed) segment is one ``ray_cast`` limited to the segment's
length. BVHTree has no batch query, so the per-ray Python loop is unavoidable;
it is kept as tight as possible (directions and lengths precomputed with
numpy, locals bound, one list comprehension over ``tolist()`` data).

Precision: mathutils stores the tree and the rays in float32, so far from
the origin the segment trim and the surface offsets fall below one ulp. As
in ``embree_visibility.py``, the scene is translated so its bounding-box
centre is the origin (a float64 subtraction, before mathutils rounds), and
every ray origin is moved by the same amount; lengths and directions do not
change, nor do hit distances and normals.

``mathutils`` is imported lazily: in the ``bpy`` wheel it exists only after
``import bpy``, and ``core`` itself never imports Blender.
"""
from __future__ import annotations

import contextlib
import gc

import numpy as np

from .interface import SEGMENT_EPSILON, Visibility, check_mesh, no_hits


@contextlib.contextmanager
def _gc_paused():
    """Pause the cyclic garbage collector: ``tolist()`` creates millions of
    small lists, and the collections they trigger cost more than the ray
    casts themselves (measured: 0.5 -> 1.2 M rays/s)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


# Rays per Python batch: bounds the memory of the temporary lists.
_CHUNK = 1 << 16


def _import_bvhtree():
    # core never imports bpy; inside Blender mathutils is always there, and
    # with the bpy wheel the caller (operators/, tests, benchmarks) has
    # imported bpy already, which is what makes mathutils importable.
    try:
        from mathutils.bvhtree import BVHTree
    except ImportError as exc:
        raise RuntimeError(
            "BVHTreeVisibility needs Blender's mathutils: run inside Blender, "
            "or 'import bpy' from the bpy wheel before using this backend"
        ) from exc
    return BVHTree


class BVHTreeVisibility(Visibility):
    """Occlusion and first hits against a static triangle soup, via BVHTree."""

    def __init__(self, vertices, triangles, segment_epsilon: float = SEGMENT_EPSILON):
        super().__init__(segment_epsilon)
        verts, tris = check_mesh(vertices, triangles)
        BVHTree = _import_bvhtree()
        self.vertices = verts
        self.triangles = tris
        self.n_triangles = len(tris)
        self._shift = 0.5 * (verts.min(axis=0) + verts.max(axis=0)) if len(verts) else np.zeros(3)
        # epsilon=0: no fattening of triangles; the segment trim is the only slack.
        self._tree = (
            BVHTree.FromPolygons((verts - self._shift).tolist(), tris.tolist(), all_triangles=True, epsilon=0.0)
            if len(tris)
            else None
        )

    def _blocked(self, origins, targets):
        n = len(origins)
        if self._tree is None:
            return np.zeros(n, dtype=bool)
        d = targets - origins
        origins = origins - self._shift  # float64, before mathutils' float32
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = length > 0.0
        u = np.zeros_like(d)
        u[ok] = d[ok] / length[ok, None]
        cast = self._tree.ray_cast
        out = np.zeros(n, dtype=bool)
        with _gc_paused():
            for s in range(0, n, _CHUNK):
                e = min(n, s + _CHUNK)
                # ray_cast returns (loc, normal, index, dist); index is None on a miss.
                hits = [
                    cast(o, v, l)[2] is not None
                    for o, v, l in zip(origins[s:e].tolist(), u[s:e].tolist(), length[s:e].tolist())
                ]
                out[s:e] = hits
        out &= ok  # a zero-length segment meets nothing
        return out

    def _first_hit(self, origins, directions, max_distance):
        n = len(origins)
        hit, dist, normal, face = no_hits(n)
        if self._tree is None or n == 0:
            return hit, dist, normal, face
        u = directions  # unit length (Visibility.first_hit)
        origins = origins - self._shift
        cast = self._tree.ray_cast
        with _gc_paused():
            res = [cast(o, v, max_distance) for o, v in zip(origins.tolist(), u.tolist())]
        idx = np.fromiter((r[2] is not None for r in res), dtype=bool, count=n)
        sel = np.flatnonzero(idx)
        if len(sel):
            hit[sel] = True
            dist[sel] = [res[i][3] for i in sel]
            face[sel] = [res[i][2] for i in sel]
            nrm = np.array([tuple(res[i][1]) for i in sel], dtype=np.float64)
            # Face the normal towards the ray origin (against the direction).
            flip = np.einsum("ij,ij->i", nrm, u[sel]) > 0.0
            nrm[flip] *= -1.0
            normal[sel] = nrm
        return hit, dist, normal, face
