"""Choosing a visibility backend: Embree when it loads, else Blender's BVHTree.

``make_visibility`` is the one place that picks the ray tracer behind the
visibility interface (``core/visibility/interface.py``); the algorithm never knows
which one answers its segment queries.
"""
from __future__ import annotations

from .interface import SEGMENT_EPSILON, Visibility

BACKENDS = ("auto", "embree", "bvh")


def make_visibility(vertices, triangles, backend: str = "auto", segment_epsilon: float = SEGMENT_EPSILON):
    """Build a visibility backend over world-space triangles.

    Returns ``(visibility, notice)``: ``notice`` is a one-line message when
    "auto" had to fall back from Embree to BVHTree, else None. "embree" and
    "bvh" force a backend and raise RuntimeError if it cannot load.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown visibility backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    notice = None
    if backend in ("auto", "embree"):
        from .embree import EmbreeVisibility

        try:
            return EmbreeVisibility(vertices, triangles, segment_epsilon), None
        except RuntimeError as exc:
            if backend == "embree":
                raise
            notice = f"Embree unavailable ({exc}); using Blender's BVHTree (about 10x slower)"
    from .bvh import BVHTreeVisibility

    vis: Visibility = BVHTreeVisibility(vertices, triangles, segment_epsilon)
    return vis, notice
