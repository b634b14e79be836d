"""Segment visibility on Intel Embree (the ``embreex`` binding).

The fast backend of the visibility interface (``core/visibility/interface.py``): one
Embree scene of the occluder triangles answers a whole batch of (already
trimmed) segments with ``EmbreeScene.run(..., query="OCCLUDED")`` in C.

Precision: Embree works in float32. ``embreex`` always sets ``tnear = 0``, so
the segment trim done by ``Visibility.occluded`` (relative epsilon at both
ends, in float64) is what keeps a segment that starts or ends on a surface
from hitting it. To keep float32 rounding small against that trim, the scene
is translated so its bounding-box centre is the origin (float64 subtraction
before the float32 cast), and each ray is given as origin + t * (target -
origin) with t in [0, 1] so both ends are represented directly.
"""
from __future__ import annotations

import numpy as np

from ..vec3 import LONG_ROWS
from .interface import SEGMENT_EPSILON, Visibility, check_mesh, no_hits


def _import_embree():
    try:
        from embreex import mesh_construction, rtcore_scene
    except Exception as exc:  # ImportError, or a broken binary (OSError)
        raise RuntimeError(f"embreex is not available: {exc}") from exc
    return rtcore_scene, mesh_construction


class EmbreeVisibility(Visibility):
    """Occlusion and first hits against a static triangle soup, via Embree."""

    def __init__(self, vertices, triangles, segment_epsilon: float = SEGMENT_EPSILON, robust: bool = True):
        super().__init__(segment_epsilon)
        verts, tris = check_mesh(vertices, triangles)
        rtcore_scene, mesh_construction = _import_embree()
        self.vertices = verts
        self.triangles = tris
        self.n_triangles = len(tris)
        if len(verts):
            self._shift = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
        else:
            self._shift = np.zeros(3)
        self._scene = None
        if len(tris):
            # robust=True: watertight traversal, so rays do not leak through
            # shared edges of the occluders.
            self._scene = rtcore_scene.EmbreeScene(robust=robust)
            self._mesh = mesh_construction.TriangleMesh(
                self._scene,
                np.ascontiguousarray(verts - self._shift, dtype=np.float32),
                np.ascontiguousarray(tris, dtype=np.int32),
            )

    def _blocked(self, origins, targets):
        n = len(origins)
        if self._scene is None:
            return np.zeros(n, dtype=bool)
        # Subtracted in float64, rounded once into float32 (no float64
        # temporaries); per coordinate on long arrays, where the (3,) shift's
        # broadcast would run an inner loop of 3 per row (~9x slower).
        o = np.empty((n, 3), dtype=np.float32)
        if n < LONG_ROWS:
            np.subtract(origins, self._shift, out=o, casting="unsafe")
        else:
            for j in range(3):
                np.subtract(origins[:, j], self._shift[j], out=o[:, j], casting="unsafe")
        d = np.empty((n, 3), dtype=np.float32)
        np.subtract(targets, origins, out=d, casting="unsafe")
        ok = (d[:, 0] != 0.0) | (d[:, 1] != 0.0) | (d[:, 2] != 0.0)  # np.any(axis=1) is ~7x slower on (n, 3)
        tfar = np.ones(n, dtype=np.float32)
        # OCCLUDED returns the geometry id of a blocker, -1 where none.
        res = self._scene.run(o, d, dists=tfar, query="OCCLUDED")
        return (np.asarray(res) != -1) & ok

    def _first_hit(self, origins, directions, max_distance):
        n = len(origins)
        hit, dist, normal, face = no_hits(n)
        if self._scene is None or n == 0:
            return hit, dist, normal, face
        u = directions  # unit length (Visibility.first_hit)
        o = np.ascontiguousarray(origins - self._shift, dtype=np.float32)
        tfar = np.full(n, min(max_distance, 3.0e38), dtype=np.float32)
        res = self._scene.run(o, np.ascontiguousarray(u, dtype=np.float32), dists=tfar, query="INTERSECT", output=1)
        prim = np.asarray(res["primID"])
        sel = np.flatnonzero(prim != -1)
        if len(sel):
            hit[sel] = True
            dist[sel] = res["tfar"][sel]
            face[sel] = prim[sel]
            # Embree's Ng is unnormalised; recompute it in float64 from the
            # triangle for accuracy, then face it towards the origin.
            t = self.triangles[face[sel]]
            p = self.vertices
            nrm = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
            flip = np.einsum("ij,ij->i", nrm, u[sel]) > 0.0
            nrm[flip] *= -1.0
            normal[sel] = nrm
        return hit, dist, normal, face
