"""The visibility interface: the only way the algorithm looks at the scene.

The core asks whole arrays of segment queries at once, ``occluded(origins,
targets) -> bool (N,)``; a backend answers them in one batch (a BVH, Embree,
or an analytic scene in tests). Every query is counted: that count is the
paper's "visibility tests" figure. Each segment is trimmed by a relative
epsilon at both ends so the receiver and the light's own surface never
shadow themselves.
"""
from __future__ import annotations

import numpy as np

# Relative trim of both ends of every visibility segment (the default of
# ``Settings.segment_epsilon``, the backends and the occluder bounds).
SEGMENT_EPSILON = 1e-4


def as_points(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return a


def check_mesh(vertices, triangles):
    """An occluder mesh as float64 (V, 3) vertices and int64 (T, 3) indices,
    refused with a specific message when malformed (every backend's rule)."""
    verts = as_points("vertices", vertices)
    tris = np.asarray(triangles)
    if tris.size == 0:
        tris = tris.reshape(0, 3)
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise ValueError(f"triangles must be a (T, 3) index array, got shape {tris.shape}")
    if not np.issubdtype(tris.dtype, np.integer):
        raise ValueError(f"triangles must hold integer vertex indices, got dtype {tris.dtype}")
    tris = tris.astype(np.int64)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(verts)):
        raise ValueError(f"triangles index vertices outside [0, {len(verts)})")
    return verts, tris


class Visibility:
    """Base class of visibility backends.

    Subclasses implement ``_blocked(origins, targets)``: True where anything
    intersects the open segment (the segments handed over are already
    trimmed). They may also implement ``_first_hit`` for primary rays.
    """

    def __init__(self, segment_epsilon: float = SEGMENT_EPSILON):
        self.segment_epsilon = float(segment_epsilon)
        self.tests = 0  # segment queries answered so far
        self.calls = 0  # batches answered so far

    def occluded(self, origins, targets) -> np.ndarray:
        origins = np.asarray(origins, dtype=np.float64)
        targets = np.asarray(targets, dtype=np.float64)
        if origins.shape != targets.shape or origins.ndim != 2 or origins.shape[1] != 3:
            raise ValueError(f"origins and targets must both be (N, 3); got {origins.shape} and {targets.shape}")
        n = len(origins)
        self.tests += n
        self.calls += 1
        if n == 0:
            return np.zeros(0, dtype=bool)
        d = targets - origins
        d *= self.segment_epsilon  # the trim, e * d
        trimmed_origins = origins + d
        trimmed_targets = np.subtract(targets, d, out=d)  # d's buffer is ours: no new array
        return np.asarray(self._blocked(trimmed_origins, trimmed_targets), dtype=bool)

    def first_hit(self, origins, directions, max_distance: float = 1e30):
        """Primary rays: (hit bool (N,), distance (N,), unit normal facing the
        origin (N, 3), face index (N,), −1 where nothing is hit). Backends get
        unit directions."""
        origins = as_points("origins", origins)
        directions = as_points("directions", directions)
        if origins.shape != directions.shape:
            raise ValueError(f"origins and directions must both be (N, 3); got {origins.shape} and {directions.shape}")
        length = np.linalg.norm(directions, axis=1)
        if np.any(length == 0.0):
            raise ValueError("directions contain zero-length vectors")
        self.calls += 1
        return self._first_hit(origins, directions / length[:, None], float(max_distance))

    def _blocked(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _first_hit(self, origins, directions, max_distance):  # pragma: no cover
        raise NotImplementedError(f"{type(self).__name__} does not trace primary rays")


def no_hits(n: int):
    """The ``first_hit`` answer for n rays that hit nothing."""
    return np.zeros(n, bool), np.full(n, np.inf), np.zeros((n, 3)), np.full(n, -1, np.int64)


class Unoccluded(Visibility):
    """An empty scene: nothing blocks anything (for unshadowed references)."""

    def _blocked(self, origins, targets):
        return np.zeros(len(origins), dtype=bool)
