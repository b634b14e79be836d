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
   minority pieces; exact because Lambert's formula is a contour integral);
6. (beyond the paper, ``settings.max_depth`` > 0) source subdivision of the
   (point, face) pairs that need it, out-of-class repair and the C000
   blind spot (``subdivision.shade_faces``); with ``occluder_bounds``,
   pairs whose frustum meets no occluder box are lit with zero tests.

Units: ``unshadowed``/``shadowed`` are radiance x form factor per RGB channel
(Cycles' diffuse direct bake with colour off). A one-sided light lights only
its emitting side; a two-sided one (emissive mesh) lights both, with |F|.
A face's shadowed value is clipped to [0, unshadowed]: the algorithm's
polygon lies inside the face, so this only removes round-off.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .integrate.cubature import domain_emission_mean, visible_domain_pieces
from .soft_lights import SOFT_LIGHT_TYPES, shade_soft_light, unshadowed_soft
from .sources.configurations import CONFIG_MASK, FULLY_OCCLUDED, MF_USED, Config, dominant_config
from .sources.polygon_source import LightDomains, light_layout
from .sources.subdivision import face_geometry, shade_faces
from .visibility.interface import as_points

TEXTURE_DEGREE = 5  # cubature rule of textured faces (Dunavant's 7 points) ...
TEXTURE_LEVELS = 1  # ... on each fan triangle split once at its midpoints (at least: an emission
# image's faces are split as often as the picture's detail on them asks, ``PolygonLight.texture_levels``)

CONFIG_COUNT_KEYS = ("C000", "C002", "C022", "C222", "C011", "C112", "MF", "occluded",
                     "subdivided", "fallback", "bounds_lit")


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


def _face_means(points, normals, light, pair_point, pair_face, pieces):
    """Cubature mean radiance (M, 3) per (point, face) pair ``pair_point``,
    ``pair_face`` (M,) over ``pieces`` owned by pair indices (NaN where
    nothing counts)."""
    def emission(owner, x, patches=None, weights=None):
        face = np.broadcast_to(pair_face[owner][:, None], x.shape[:2])
        e = light.radiance_at(face, x, patches, weights)
        if light.spread < np.pi:
            e = e * light.spread_factor(face, points[pair_point[owner]][:, None, :], x)[..., None]
        return e

    if light.texture is None:
        return domain_emission_mean(points[pair_point], normals[pair_point], pieces, emission,
                                    TEXTURE_DEGREE, TEXTURE_LEVELS)
    # An emission image: each pair's face split by the picture's detail on it,
    # and each rule point reading the picture's exact mean over its sub-triangle.
    # A piece smaller than its face is split less, to sub-triangles of the
    # face's own (its level's) size.
    levels = np.maximum(light.texture_levels[pair_face], TEXTURE_LEVELS)
    target = light.areas[pair_face] / 4.0 ** levels
    return domain_emission_mean(points[pair_point], normals[pair_point], pieces, emission,
                                TEXTURE_DEGREE, int(levels.max(initial=0)), footprint=True, target_area=target)


def _whole_faces(light, pair_point, pair_face):
    """The pairs' whole faces as signed pieces (owners = pair indices)."""
    pieces = []
    for fi, f in enumerate(light.faces):
        r = np.flatnonzero(pair_face == fi)
        pieces.append((r, np.broadcast_to(light.vertices[f], (r.size, len(f), 3)), np.full(r.size, len(f)),
                       np.ones(r.size)))
    return pieces


def _textured_means(points, normals, light, un):
    """(N, F, 3) cubature mean radiance over each whole face that lights a point."""
    n, n_faces = un.shape
    mean = np.broadcast_to(light.radiance[None], (n, n_faces, 3)).copy()
    pp, pf = np.nonzero(un > 0)
    if pp.size:
        m = _face_means(points, normals, light, pp, pf, _whole_faces(light, pp, pf))
        mean[pp, pf] = np.where(np.isfinite(m), m, light.radiance[pf])
    return mean


def _textured(points, normals, light, fs):
    """Section 4's cubature path for a light whose radiance varies over its
    faces: per (point, face), Lambert's exact form factor of the visible
    domain times the form-factor-weighted mean radiance over that domain
    by the cubature rule (a ratio, so a uniform face gets its radiance back
    exactly and the rule's error in the geometry term cancels to first
    order). Subdivided pairs are weighted over their top-level domain."""
    mean_un = _textured_means(points, normals, light, fs.unshadowed)
    mean_sh = mean_un.copy()
    ld = fs.ld
    if ld is not None:
        # Every (point, face) pair with a domain, and each (point, triangle) pair's pieces owned by it.
        n_faces = len(light.faces)
        key = ld.pair_point * n_faces + ld.pair_face
        keys, owner = np.unique(key, return_inverse=True)
        kp, kf = keys // n_faces, keys % n_faces
        m = _face_means(points, normals, light, kp, kf, visible_domain_pieces(ld.domains, owner.reshape(-1)))
        mean_sh[kp, kf] = np.where(np.isfinite(m), m, mean_un[kp, kf])
    unshadowed = np.einsum("nf,nfc->nc", fs.unshadowed, mean_un)
    shadowed = np.minimum(np.einsum("nf,nfc->nc", fs.shadowed, mean_sh), unshadowed)
    return unshadowed, shadowed


def unshadowed_light(points, normals, light) -> np.ndarray:
    """(N, 3) unshadowed light of ``light`` (Phase 0 only, no visibility
    test): for deciding which lights matter at a point (``bake``)."""
    points = as_points("points", points)
    normals = as_points("normals", normals)
    if len(points) == 0:
        return np.zeros((0, 3))
    normals = normals / np.linalg.norm(normals, axis=1)[:, None]
    if isinstance(light, SOFT_LIGHT_TYPES):
        return unshadowed_soft(points, normals, light).value
    _, _, un = face_geometry(points, normals, light)
    if light.textured:
        return np.einsum("nf,nfc->nc", un, _textured_means(points, normals, light, un))
    return un @ light.radiance


def shade_light(points, normals, light, visibility, settings, query_ids, prev, *,
                minimum_finding: bool = True, keep_pieces: bool = False,
                occluder_bounds=None) -> LightResult:
    """Unshadowed and shadowed light of ``light`` at N points.

    ``query_ids`` (N,) key the random numbers (stable ids of the shading
    points, independent of chunking); ``prev`` (N,) is the previous adjacent
    point in sweep order (-1 for none), for TDF's coherence. With
    ``minimum_finding=False`` the ill-conditioned configurations are joined
    without Section 3.3's MF point (for comparisons; the paper's Fig. 2).
    ``occluder_bounds`` (``occluder_bounds.OccluderBounds`` over the same
    occluders as ``visibility``, optional): (point, face) pairs whose frustum
    meets no occluder box are lit with zero tests, and C000-lit triangles
    whose frustum meets one are subdivided (``subdivision``, needs
    ``settings.max_depth`` > 0). Subdivision and the out-of-class repairs
    run when ``settings.max_depth`` > 0 (``subdivision.shade_faces``).
    """
    points, normals, query_ids, prev = _validate(points, normals, query_ids, prev)
    n = len(points)
    if n == 0:
        return _empty_result()
    if isinstance(light, SOFT_LIGHT_TYPES):
        # Point, spot and sun lamps: a polygonal light per point (soft_lights).
        soft = shade_soft_light(points, normals, light, visibility, settings, query_ids, prev,
                                occluder_bounds=occluder_bounds, minimum_finding=minimum_finding)
        counts = {k: 0 for k in CONFIG_COUNT_KEYS}
        counts.update(soft.counts)
        return LightResult(soft.unshadowed, soft.shadowed, soft.tests, soft.config, counts,
                           soft.ld if keep_pieces else None)
    layout = light_layout(light)
    fs = shade_faces(points, normals, light, visibility, settings, query_ids, prev,
                     bounds=occluder_bounds, minimum_finding=minimum_finding)
    ld = fs.ld
    table = np.zeros((n, max(layout.n_triangle_slots, 1) + 1), dtype=np.uint8)
    table[:, -1] = fs.flags  # flags only (base C000 has the lowest priority)
    counts = {k: 0 for k in CONFIG_COUNT_KEYS}
    counts.update(fs.counts)
    if ld is not None:
        dom = ld.domains
        table[ld.pair_point, ld.pair_slot] = dom.config
        base = dom.config & CONFIG_MASK
        counts.update({c.name: int(np.count_nonzero(base == c.value)) for c in Config})
        counts["MF"] = int(np.count_nonzero(dom.config & MF_USED))
        counts["occluded"] = int(np.count_nonzero(dom.config & FULLY_OCCLUDED))
    if light.textured:
        unshadowed, shadowed = _textured(points, normals, light, fs)
    else:
        unshadowed, shadowed = fs.unshadowed @ light.radiance, fs.shadowed @ light.radiance
    return LightResult(
        unshadowed=unshadowed,
        shadowed=shadowed,
        tests=fs.tests,
        config=dominant_config(table),
        config_counts=counts,
        pieces=ld if keep_pieces else None,
    )
