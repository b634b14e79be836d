"""Test helper: occluders that live in the light's own plane (z = 0).

A target x on the light is occluded iff the line from the shading point
through x meets the plane z = 0 inside a given convex polygon or disc. The
exact visible part of the light is then "light minus occluder" in 2-D, which
shapely computes exactly: an independent truth for the visible-domain
polygons the algorithm builds (paper Sections 3-4).
"""
from __future__ import annotations

import numpy as np
from shapely.geometry import Point, Polygon

from penumbra.core.light import PolygonLight
from penumbra.core.shade import shade_light
from penumbra.core.visibility.interface import Visibility


class LightPlaneOccluder(Visibility):
    """Occluder masks in the plane z = 0: convex polygons (K, 2) (any
    orientation) and discs (cx, cy, r)."""

    def __init__(self, polygons=(), discs=(), height: float = 0.0, segment_epsilon: float = 1e-4):
        super().__init__(segment_epsilon)
        # height > 0: the mask lies in the plane z = height between the light
        # and the points (then only hits within the segment count).
        self.height = float(height)
        self.polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
        self.discs = [tuple(map(float, d)) for d in discs]

    def _blocked(self, origins, targets):
        d = targets - origins
        s = (self.height - origins[:, 2]) / np.where(d[:, 2] == 0.0, 1e-300, d[:, 2])
        hit = origins + s[:, None] * d
        between = np.ones(len(origins), dtype=bool) if self.height == 0.0 else (s > 0.0) & (s < 1.0)
        x, y = hit[:, 0], hit[:, 1]
        blocked = np.zeros(len(origins), dtype=bool)
        for poly in self.polygons:
            a, b = poly, np.roll(poly, -1, axis=0)
            cr = ((b[:, 0] - a[:, 0])[None] * (y[:, None] - a[:, 1][None])
                  - (b[:, 1] - a[:, 1])[None] * (x[:, None] - a[:, 0][None]))
            blocked |= np.all(cr > 0, axis=1) | np.all(cr < 0, axis=1)
        for cx, cy, r in self.discs:
            blocked |= (x - cx) ** 2 + (y - cy) ** 2 < r * r
        return blocked & between

    def shapes(self, eye=None, disc_resolution: int = 256):
        """The masks as seen on the light plane z = 0 from ``eye`` (3,):
        central projection of the plane z = height (identity for height 0)."""
        if self.height == 0.0 or eye is None:
            c, k = np.zeros(2), 1.0
        else:
            c, k = np.asarray(eye[:2], dtype=np.float64), eye[2] / (eye[2] - self.height)
        out = [Polygon(c + (p - c) * k) for p in self.polygons]
        out += [Point(*(c + (np.array([cx, cy]) - c) * k)).buffer(r * k, disc_resolution) for cx, cy, r in self.discs]
        return out


def plane_light(verts2d, faces=None, radiance=(1.0, 1.0, 1.0), one_sided=True, name="L"):
    v = np.asarray(verts2d, dtype=np.float64)
    v3 = np.column_stack([v, np.zeros(len(v))])
    if faces is None:
        faces = (np.arange(len(v)),)
    return PolygonLight(name, v3, faces, np.asarray(radiance, dtype=np.float64), one_sided)


def exact_visible(light2d, occluder: LightPlaneOccluder, eye=None):
    """shapely geometry of light polygon minus every occluder (seen from eye)."""
    g = Polygon(light2d)
    for s in occluder.shapes(eye):
        g = g.difference(s)
    return g


def above_points(xy, height):
    """Shading points at (x, y, height) facing down at the z = 0 light."""
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    pts = np.column_stack([xy, np.full(len(xy), float(height))])
    nrm = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    return pts, nrm


def visible_area_per_point(light, visibility, settings, points, normals, minimum_finding=True,
                           query_ids=None, prev=None):
    """Run shade_light and sum the visible-domain polygon areas per point.
    With the occluder in the light plane and points above the light, the
    polygon built in the light plane is directly comparable with shapely's."""
    n = len(points)
    q = np.arange(n, dtype=np.int64) if query_ids is None else query_ids
    pv = np.full(n, -1, dtype=np.int64) if prev is None else prev
    res = shade_light(points, normals, light, visibility, settings, q, pv,
                      minimum_finding=minimum_finding, keep_pieces=True)
    ld = res.pieces
    area = np.zeros(n)
    np.add.at(area, ld.pair_point, ld.domains.visible_area())
    return area, res


def rsb_area_bound(tri, occluded, eps):
    """First-order bound on the area error of the paper's polygon for an
    outline that is straight inside ``tri``: every vertex of the exact
    occluded region that lies on an edge e of the triangle (not a corner) is
    an RSB answer, off by less than eps |e| along e (RSB's final interval is
    below 2 eps, answer its midpoint: Section 2.1); moving it by delta
    along unit e changes the area by 0.5 delta |e x (next - prev)|. Plus the
    second-order term (two neighbours both moved) eps^2 |e|^2 per vertex."""
    tri = np.asarray(tri, float)
    geoms = [occluded] if occluded.geom_type == "Polygon" else list(getattr(occluded, "geoms", []))
    bound = 0.0
    for g in geoms:
        if g.is_empty or g.area == 0:
            continue
        ring = np.asarray(g.exterior.coords)[:-1]
        n = len(ring)
        for i, v in enumerate(ring):
            for k in range(3):
                a, b = tri[k], tri[(k + 1) % 3]
                e = b - a
                L = np.linalg.norm(e)
                u = e / L
                w = v - a
                on_edge = abs(u[0] * w[1] - u[1] * w[0]) < 1e-9 and 1e-9 < w @ u < L - 1e-9
                if on_edge:
                    d = ring[(i + 1) % n] - ring[i - 1]
                    bound += 0.5 * eps * L * abs(u[0] * d[1] - u[1] * d[0]) + (eps * L) ** 2
    assert Polygon(tri).area > 0
    return bound
