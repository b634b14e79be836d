"""The robustness suite's scenes (issue 7), built in code; shared by
tests/test_robustness.py and bench/robustness.py.

Each scene: one light, an occluder mesh (the visibility backend), the
receiver points in sweep order, and its reference: exact
(``reference.exact_shadow_factor``) when the occluders are convex pieces,
else jittered stratified sampling with ``REF_SAMPLES`` samples per texel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from penumbra.dev.analytic_visibility import torus_mesh
from penumbra.core.light import PolygonLight
from penumbra.dev.procedural_scenes import box, merge
from penumbra.dev.reference import exact_shadow_factor, stratified_estimate

REF_SAMPLES = 4096
OFFSET = 1e-4


@dataclass
class Scene:
    name: str
    light: PolygonLight
    vertices: np.ndarray
    triangles: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    query_ids: np.ndarray
    prev: np.ndarray
    convex: list | None  # convex occluder vertex arrays for the exact reference (None: stratified)
    note: str = ""

    def reference(self, visibility):
        if self.convex is not None:
            return exact_shadow_factor(self.points, self.normals, self.light, self.convex)
        return stratified_estimate(self.points, self.normals, self.light, visibility, REF_SAMPLES, seed=12345)[1]


def _rows(points, normals, keep, row):
    """Points kept, with prev = the previous kept point of the same row."""
    idx = np.flatnonzero(keep)
    pts, nrm, r = points[idx], normals[idx], row[idx]
    prev = np.arange(len(idx)) - 1
    prev[0] = -1
    prev[1:][r[1:] != r[:-1]] = -1
    return pts, nrm, idx.astype(np.int64), prev.astype(np.int64)


def plane_grid(origin, du, dv, n, keep_fn=None):
    """n x n texel centres of the parallelogram origin + [0,1] du + [0,1] dv,
    rows along du, normal du x dv, offset OFFSET off the surface."""
    origin, du, dv = (np.asarray(a, float) for a in (origin, du, dv))
    c = (np.arange(n) + 0.5) / n
    s, t = np.meshgrid(c, c)  # rows of constant t
    nrm = np.cross(du, dv)
    nrm /= np.linalg.norm(nrm)
    pts = origin + s.reshape(-1, 1) * du + t.reshape(-1, 1) * dv + OFFSET * nrm
    row = np.repeat(np.arange(n), n)
    keep = np.ones(len(pts), bool) if keep_fn is None else keep_fn(pts)
    return _rows(pts, np.tile(nrm, (len(pts), 1)), keep, row)


def quad_light(name, corners, radiance=10.0, one_sided=True):
    return PolygonLight(name, np.asarray(corners, float), ([0, 1, 2, 3],), np.full(3, radiance), one_sided)


def down_quad(cx, cy, z, sx, sy, **kw):
    # Clockwise from above: the normal faces down.
    c = [[cx - sx, cy - sy, z], [cx - sx, cy + sy, z], [cx + sx, cy + sy, z], [cx + sx, cy - sy, z]]
    return quad_light("quad", c, **kw)


def _floor(n, half=1.5, cx=0.0, cy=0.0, keep_fn=None):
    return plane_grid([cx - half, cy - half, 0.0], [2 * half, 0, 0], [0, 2 * half, 0], n, keep_fn)


def multi_convex(n=28):
    boxes = [box((-0.35, 0.0, 0.7), (0.5, 0.5, 0.5)), box((0.3, 0.15, 1.1), (0.45, 0.3, 0.2), 0.4),
             box((0.0, -0.4, 0.4), (0.3, 0.6, 0.3), -0.3)]
    v, t = merge(boxes)
    light = down_quad(0.0, 0.3, 2.0, 0.45, 0.45)
    return Scene("several convex occluders", light, v, t, *_floor(n), convex=[b[0] for b in boxes])


def torus(n=28):
    v, t = torus_mesh((0.0, 0.0, 0.8), 0.5, 0.15, 32, 16)
    ang = np.radians([90, 210, 330])
    r = 0.7
    verts = np.stack([r * np.cos(ang), 0.3 + r * np.sin(ang), np.full(3, 2.0)], axis=1)
    light = PolygonLight("triangle", verts, ([0, 2, 1],), np.full(3, 10.0), one_sided=False)
    return Scene("torus", light, v, t, *_floor(n, 1.3), convex=None)


def table(n=28):
    top = box((0.0, 0.0, 0.75), (1.2, 0.8, 0.06))
    legs = [box((sx * 0.55, sy * 0.35, 0.36), (0.06, 0.06, 0.72)) for sx in (-1, 1) for sy in (-1, 1)]
    parts = [top] + legs
    v, t = merge(parts)

    def outside_legs(p):
        ok = np.ones(len(p), bool)
        for sx in (-1, 1):
            for sy in (-1, 1):
                ok &= ~((np.abs(p[:, 0] - sx * 0.55) <= 0.031) & (np.abs(p[:, 1] - sy * 0.35) <= 0.031))
        return ok

    light = down_quad(0.4, 0.5, 2.2, 0.35, 0.35)
    return Scene("table, four legs on the floor", light, v, t, *_floor(n, 1.2, keep_fn=outside_legs),
                 convex=[p[0] for p in parts])


def suzanne_mesh():
    """Blender's built-in monkey (``bmesh.ops.create_monkey``, what Add >
    Mesh > Monkey makes), triangulated: (vertices (V, 3), triangles (T, 3))."""
    import bpy  # noqa: F401  (bmesh comes with the bpy module)
    import bmesh

    bm = bmesh.new()
    try:
        bmesh.ops.create_monkey(bm)
        bmesh.ops.triangulate(bm, faces=bm.faces[:])
        bm.verts.index_update()
        v = np.array([x.co[:] for x in bm.verts], dtype=np.float64)
        t = np.array([[x.index for x in f.verts] for f in bm.faces], dtype=np.int64)
    finally:
        bm.free()
    return v, t


def suzanne(n=28):
    # Non-convex character: eyes, ears and brow overhangs; facing the floor
    # sideways so the ears and the brow both cut the light.
    v, t = suzanne_mesh()
    v = v * 0.45
    v = v @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]).T  # face looks up (-y -> +z)
    v = v + np.array([0.0, 0.0, 0.75])
    light = down_quad(0.2, 0.3, 2.0, 0.4, 0.3)
    return Scene("Suzanne (non-convex character)", light, v, t, *_floor(n, 1.2), convex=None)


def fence(n=28):
    slats = [box((-0.6 + 0.11 * k, 0.0, 0.5), (0.03, 0.03, 1.0)) for k in range(12)]
    v, t = merge(slats)
    light = down_quad(0.0, 0.9, 1.8, 0.5, 0.3)
    return Scene("slatted fence (thin occluders)", light, v, t, *_floor(n, 1.0, cy=-0.6), convex=[s[0] for s in slats],
                 note="out of class: many changes per edge")


def blind_spot(n=24):
    b = box((0.0, 0.0, 1.0), (0.3, 0.3, 0.3))
    ang = np.radians([90, 210, 330])
    r = 1.2
    verts = np.stack([r * np.cos(ang), r * np.sin(ang), np.full(3, 2.0)], axis=1)
    light = PolygonLight("triangle", verts, ([0, 2, 1],), np.full(3, 10.0), one_sided=True)
    return Scene("small occluder inside the frustum (C000 blind spot)", light, b[0], b[1],
                 *_floor(n, 0.4), convex=[b[0]])


def room_corner(n=24):
    # Walls x = 0 and y = 0 and the floor z = 0 (thin slabs: occluders AND receivers), a box in the room.
    wall_x = box((-0.01, 1.0, 1.0), (0.02, 2.0, 2.0))
    wall_y = box((1.0, -0.01, 1.0), (2.0, 0.02, 2.0))
    floor = box((1.0, 1.0, -0.01), (2.0, 2.0, 0.02))
    obj = box((0.8, 0.7, 0.3), (0.4, 0.3, 0.6), 0.3)
    v, t = merge([wall_x, wall_y, floor, obj])
    light = down_quad(0.6, 0.6, 1.9, 0.3, 0.3)
    p1 = plane_grid([0, 0, 0], [2, 0, 0], [0, 2, 0], n)  # floor
    p2 = plane_grid([0, 0, 0], [0, 2, 0], [0, 0, 2], n)  # wall x = 0 (normal +x)
    pts = np.vstack([p1[0], p2[0]])
    nrm = np.vstack([p1[1], p2[1]])
    prev = np.concatenate([p1[3], np.where(p2[3] >= 0, p2[3] + len(p1[0]), -1)])
    return Scene("room corner, quad light near the ceiling", light, v, t, pts, nrm,
                 np.arange(len(pts), dtype=np.int64), prev, convex=[obj[0]],
                 note="walls are occluders and receivers")


def horizon(n=28):
    # A vertical light at x = 1.2 reaching below the floor plane, facing -x.
    c = [[1.2, -0.5, -0.3], [1.2, 0.5, -0.3], [1.2, 0.5, 0.9], [1.2, -0.5, 0.9]]
    light = quad_light("vertical", c)
    if light.normals[0][0] > 0:
        light = quad_light("vertical", c[::-1])
    b = box((0.6, 0.0, 0.25), (0.2, 0.4, 0.5), 0.2)
    return Scene("light crossing the receiver's horizon", light, b[0], b[1],
                 *plane_grid([-1.0, -1.0, 0.0], [2.0, 0, 0], [0, 2.0, 0], n), convex=[b[0]])


SCENES = (multi_convex, torus, table, suzanne, fence, blind_spot, room_corner, horizon)
