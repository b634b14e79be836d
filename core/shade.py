"""Direct light from one polygonal light at N shading points (paper Sections 3-4 end to end).

``shade_light`` runs the per-light pipeline for all points at once:

0. cull (point, face) pairs where the face lies wholly below the point's
   horizon, or (one-sided lights) the point is behind the face: they get 0
   and spend no visibility tests;
1. visibility at each unique light vertex (shared by edges and faces);
2. per-quad diagonal choice (Section 4, ``polygon_source``);
3. discontinuities on every needed (point, edge) segment in one probe and one
   ``sweep_edges`` call (RSB/TDF with pixel-to-pixel coherence along ``prev``);
4. per (point, triangle): configuration, C002 split, Minimum Finding and the
   minority polygon (Section 3, ``triangle_source``);
5. Lambert integration of the visible domain (triangle minus or plus the
   minority pieces; exact because Lambert's formula is a contour integral).

Units: ``unshadowed``/``shadowed`` are radiance x form factor per RGB channel
(Cycles' diffuse direct bake with colour off). A one-sided light lights only
its emitting side; a two-sided one (emissive mesh) lights both, with |F|.
A face's shadowed value is clipped to [0, unshadowed]: the algorithm's
polygon lies inside the face, so this only removes round-off.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .configurations import FULLY_OCCLUDED, MF_USED, CONFIG_MASK, Config, dominant_config
from .lambert import form_factor
from .polygon_source import LightDomains, light_layout, light_domains
from .visibility import as_points

CONFIG_COUNT_KEYS = ("C000", "C002", "C022", "C222", "C011", "C112", "MF", "occluded")


@dataclass
class LightResult:
    unshadowed: np.ndarray  # (N, 3)
    shadowed: np.ndarray  # (N, 3)
    tests: np.ndarray  # (N,) int64 visibility tests spent on this light
    config: np.ndarray  # (N,) uint8 dominant configuration code with flags
    config_counts: dict = field(default_factory=dict)  # over (point, triangle) pairs
    pieces: LightDomains | None = None  # debugging: the per-pair visible domains


def _empty_result() -> LightResult:
    return LightResult(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64),
                       np.zeros(0, dtype=np.uint8), {k: 0 for k in CONFIG_COUNT_KEYS}, None)


def _validate(points, normals, query_ids, prev):
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {points.shape}")
    n = len(points)
    if normals.shape != (n, 3):
        raise ValueError(f"normals must have shape ({n}, 3) like points, got {normals.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("points contain NaN or infinite coordinates")
    if not np.all(np.isfinite(normals)):
        raise ValueError("normals contain NaN or infinite components")
    length = np.linalg.norm(normals, axis=1)
    if np.any(length == 0.0):
        raise ValueError("normals contain zero-length vectors")
    query_ids = np.asarray(query_ids)
    prev = np.asarray(prev)
    if query_ids.shape != (n,) or not (np.issubdtype(query_ids.dtype, np.integer) or n == 0):
        raise ValueError(f"query_ids must be an integer array of shape ({n},), got {query_ids.dtype} {query_ids.shape}")
    if prev.shape != (n,) or not (np.issubdtype(prev.dtype, np.integer) or n == 0):
        raise ValueError(f"prev must be an integer array of shape ({n},), got {prev.dtype} {prev.shape}")
    prev = prev.astype(np.int64)
    if np.any(prev < -1) or np.any(prev >= np.arange(n)):
        raise ValueError("prev must be -1 or the index of an EARLIER point (prev[i] < i) for every point")
    return points, normals / np.where(length > 0, length, 1.0)[:, None], query_ids.astype(np.int64), prev


def shade_light(points, normals, light, visibility, settings, query_ids, prev, *,
                minimum_finding: bool = True, keep_pieces: bool = False) -> LightResult:
    """Unshadowed and shadowed light of ``light`` at N points.

    ``query_ids`` (N,) key the random numbers (stable ids of the shading
    points, independent of chunking); ``prev`` (N,) is the previous adjacent
    point in sweep order (-1 for none), for TDF's coherence. With
    ``minimum_finding=False`` the ill-conditioned configurations are joined
    without Section 3.3's MF point (for comparisons; the paper's Fig. 2).
    """
    points, normals, query_ids, prev = _validate(points, normals, query_ids, prev)
    n = len(points)
    if n == 0:
        return _empty_result()
    layout = light_layout(light)
    X = light.vertices
    n_faces = len(light.faces)

    # --- Phase 0: cull (point, face) pairs that cannot receive light.
    side = np.stack([(points - X[f[0]]) @ light.normals[fi] for fi, f in enumerate(light.faces)], axis=1)
    above = np.stack([((X[f] @ normals.T).T - np.einsum("ij,ij->i", points, normals)[:, None] > 0.0).any(axis=1)
                      for f in light.faces], axis=1)
    facing = side > 0.0 if light.one_sided else side != 0.0
    face_active = above & facing
    sign = np.where(side > 0.0, 1.0, -1.0)  # |F| for a two-sided face seen from behind

    # Unshadowed: the whole face polygon per active (point, face).
    f_unshadowed = np.zeros((n, n_faces))
    for fi, f in enumerate(light.faces):
        r = np.flatnonzero(face_active[:, fi])
        if r.size:
            poly = np.broadcast_to(X[f], (r.size, len(f), 3))
            f_unshadowed[r, fi] = sign[r, fi] * form_factor(points[r], normals[r], poly, np.full(r.size, len(f)))

    # --- Phases 1-4.
    ld = light_domains(light, layout, visibility, points, face_active, query_ids, prev, settings,
                       use_minimum_finding=minimum_finding)
    dom = ld.domains
    # --- Phase 5: integrate the visible domains.
    f_pair = dom.form_factor(points[ld.pair_point], normals[ld.pair_point]) * sign[ld.pair_point, ld.pair_face]
    f_shadowed = np.zeros((n, n_faces))
    np.add.at(f_shadowed, (ld.pair_point, ld.pair_face), f_pair)
    f_shadowed = np.clip(f_shadowed, 0.0, np.maximum(f_unshadowed, 0.0))
    f_unshadowed = np.maximum(f_unshadowed, 0.0)

    table = np.zeros((n, max(layout.n_triangle_slots, 1)), dtype=np.uint8)
    table[ld.pair_point, ld.pair_slot] = dom.config
    base = dom.config & CONFIG_MASK
    counts = {c.name: int(np.count_nonzero(base == c.value)) for c in Config}
    counts["MF"] = int(np.count_nonzero(dom.config & MF_USED))
    counts["occluded"] = int(np.count_nonzero(dom.config & FULLY_OCCLUDED))
    return LightResult(
        unshadowed=f_unshadowed @ light.radiance,
        shadowed=f_shadowed @ light.radiance,
        tests=ld.tests,
        config=dominant_config(table),
        config_counts=counts,
        pieces=ld if keep_pieces else None,
    )
