"""The robustness suite's scenes, built in code; shared by
tests/test_robustness.py and bench/robustness.py.

Each scene: one light, an occluder mesh (the visibility backend), the
receiver points in sweep order, and its reference: exact
(``reference.exact_shadow_factor``) when the occluders are convex pieces,
else jittered stratified sampling with ``REF_SAMPLES`` samples per texel.

The light is always in the occluder mesh too: a glowing mesh keeps
Blender's default *Visibility > Shadow* (``visible_shadow``), so the bake
traces against its faces, and only the trimmed segment ends
(``core/visibility/interface.py``) keep a light from shadowing itself. For
the exact reference a planar light needs no place among the occluders (a
segment from a point to a planar polygon meets the polygon's plane only at
its end); a light mesh that is not planar must be convex and is given to
the reference as one more convex occluder, so its faces shadow each other
there as they do in the bake.

``SCENES``: the suite built while the repairs were designed. ``HELD_OUT``:
scenes built afterwards, outside the paper's occluder class and not tuned
against (louvres at several spacings and angles, a grid of many small
boxes, objects in contact with the receiver, a thin sheet nearly edge-on to
the light, one mesh instanced several times), each lit by a glowing mesh
at Blender's defaults (two-sided emission, casting shadows).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from penumbra.core.light import PolygonLight
from penumbra.dev.analytic_visibility import torus_mesh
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

    def __post_init__(self):
        # The light's own faces join the occluders (module docstring).
        self.vertices, self.triangles = merge([(self.vertices, self.triangles), light_mesh(self.light)])
        if self.convex is not None and not light_is_planar(self.light):
            self.convex = list(self.convex) + [self.light.vertices]

    def reference(self, visibility):
        if self.convex is not None:
            return culled_exact_shadow_factor(self.points, self.normals, self.light, self.convex)
        return stratified_estimate(self.points, self.normals, self.light, visibility, REF_SAMPLES, seed=12345)[1]


CULL_TILES = 8  # tiles per side of the receiver's extent for the culled exact reference
CULL_MIN = 32  # fewer occluders than this: one uncut call is quicker


def culled_exact_shadow_factor(points, normals, light, convex):
    """``exact_shadow_factor`` with each tile of receiver points given only
    the occluders that can meet one of its points' light frusta (144 boxes
    cost minutes otherwise). The cull is conservative and independent of
    the code under test: for a planar light, an occluder lying strictly
    between a point's side and the light's plane meets the frustum only if
    the box around its vertices projected from the point onto that plane
    meets the box around the light (central projection keeps convex sets
    convex, and the shadow of the occluder on the plane is the hull of the
    projected vertices); any other occluder is kept."""
    if not light_is_planar(light) or len(convex) < CULL_MIN:
        return exact_shadow_factor(points, normals, light, convex)
    n0 = light.normals[0]
    d0 = float(light.vertices[0] @ n0)
    lo, hi = light.vertices.min(axis=0), light.vertices.max(axis=0)
    pad = 1e-6 * max(np.ptp(light.vertices, axis=0).max(), 1.0)
    sp = points @ n0 - d0  # (N,)
    keep = np.ones((len(points), len(convex)), bool)
    for j, v in enumerate(convex):
        sv = np.asarray(v, float) @ n0 - d0  # (M,)
        ratio = sv[None, :] / np.where(sp == 0, np.inf, sp)[:, None]  # (N, M): 1 at the point's plane, 0 on the light's
        between = np.all((ratio > 1e-9) & (ratio < 1 - 1e-9), axis=1)
        t = sp[:, None] / np.where(between[:, None], sp[:, None] - sv[None, :], 1.0)  # ray parameter at the plane
        q = points[:, None, :] + (np.asarray(v, float)[None] - points[:, None, :]) * t[..., None]
        misses = np.any((q.max(axis=1) < lo - pad) | (q.min(axis=1) > hi + pad), axis=1)
        keep[:, j] = ~(between & misses)
    span = np.ptp(points, axis=0)
    cell = np.floor((points - points.min(axis=0)) / np.where(span > 0, span, 1.0) * (CULL_TILES - 1e-9))
    _, tile = np.unique(cell.astype(np.int64), axis=0, return_inverse=True)
    tile = tile.reshape(-1)
    out = np.ones(len(points))
    for k in np.unique(tile):
        rows = np.flatnonzero(tile == k)
        occ = [convex[j] for j in np.flatnonzero(keep[rows].any(axis=0))]
        out[rows] = exact_shadow_factor(points[rows], normals[rows], light, occ) if occ else 1.0
    return out


def light_mesh(light):
    """The light's faces as triangles (fans): what the bake's occluder set
    holds of a glowing mesh."""
    tris = [[f[0], f[i], f[i + 1]] for f in light.faces for i in range(1, len(f) - 1)]
    return np.asarray(light.vertices, float), np.array(tris, dtype=np.int64)


def light_is_planar(light):
    n0 = light.normals[0]
    off = light.vertices @ n0
    scale = np.ptp(light.vertices, axis=0).max()
    return bool(np.all(np.abs(light.normals @ n0) > 1 - 1e-12) and np.ptp(off) <= 1e-9 * scale)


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


# --- Held-out scenes (module docstring): glowing meshes at Blender's defaults.

def emissive_plane(cx, cy, z, sx, sy, tilt_x=0.0, radiance=10.0):
    """Blender's Add > Mesh > Plane with an emission material: one quad,
    two-sided emission, half-sizes sx, sy, tilted by ``tilt_x`` radians
    about the x axis through its centre."""
    c = np.array([[-sx, -sy, 0.0], [sx, -sy, 0.0], [sx, sy, 0.0], [-sx, sy, 0.0]])
    c = c @ _rot_x(tilt_x).T + [cx, cy, z]
    return PolygonLight("emissive plane", c, ([0, 1, 2, 3],), np.full(3, radiance), one_sided=False)


def emissive_cube(center, half, radiance=10.0):
    """Blender's default cube with an emission material: six quads, all
    emitting from both sides; its faces shadow one another."""
    v, _ = box(center, (2 * half,) * 3)
    # box()'s quads, counter-clockwise seen from outside.
    quads = ([0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5])
    return PolygonLight("emissive cube", v, quads, np.full(3, radiance), one_sided=False)


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotated_box(center, size, rot):
    """box() of ``size`` turned by the rotation matrix ``rot`` about its centre."""
    v, t = box((0.0, 0.0, 0.0), size)
    return v @ np.asarray(rot).T + np.asarray(center, float), t


def _louvre(spacing, angle_deg, n=24):
    # A louvre (a Venetian blind hung flat): slats 0.1 wide and 4 mm thick
    # along x, their centres `spacing` apart along y, each turned about its
    # long axis; a glowing plane above, the floor below.
    k = int(np.floor(1.2 / spacing))
    ys = (np.arange(k) - (k - 1) / 2) * spacing
    slats = [rotated_box((0.0, y, 0.9), (1.4, 0.1, 0.004), _rot_x(np.radians(angle_deg))) for y in ys]
    v, t = merge(slats)
    light = emissive_plane(0.1, 0.2, 1.9, 0.35, 0.3)
    return Scene(f"louvre, slats {spacing:g} apart at {angle_deg:g} deg", light, v, t, *_floor(n, 0.9),
                 convex=[s[0] for s in slats], note="held out: thin periodic occluders")


def louvre_close_flat(n=24):
    return _louvre(0.12, 15.0, n)


def louvre_open_tilted(n=24):
    return _louvre(0.2, 50.0, n)


def louvre_dense_steep(n=24):
    return _louvre(0.08, 75.0, n)


def box_grid(n=28):
    # 12 x 12 = 144 small boxes at pseudo-random heights, sizes and turns
    # (fixed seed): many small convex pieces, several in each frustum.
    rs = np.random.default_rng(7)
    parts = []
    for i in range(12):
        for j in range(12):
            c = (-0.55 + 0.1 * i, -0.55 + 0.1 * j, rs.uniform(0.3, 0.9))
            parts.append(box(c, rs.uniform(0.03, 0.07, 3), rs.uniform(0, np.pi)))
    v, t = merge(parts)
    light = emissive_plane(0.0, 0.0, 1.8, 0.4, 0.4)
    return Scene("grid of 144 small boxes", light, v, t, *_floor(n, 1.0), convex=[p[0] for p in parts],
                 note="held out: many small convex pieces")


def _outside(parts):
    """keep_fn: receiver points outside every part's footprint (inside a
    solid resting on the floor there is no surface to bake)."""
    from penumbra.dev.analytic_visibility import _hull_planes

    planes = [_hull_planes(p[0]) for p in parts]

    def keep(p):
        ok = np.ones(len(p), bool)
        for nrm, off in planes:
            ok &= ~np.all(p @ nrm.T <= off[None] + 1e-9, axis=1)
        return ok

    return keep


def contact(n=28):
    # Objects resting on the receiver with no gap: a cube on its face, a
    # slab leaning on its long edge (its lowest edge at z = 0 exactly) and a
    # thin plank lying flat; the light is Blender's default cube, glowing.
    cube = box((-0.35, -0.2, 0.2), (0.4, 0.4, 0.4), 0.35)
    a = np.radians(35.0)
    slab_size = np.array([0.7, 0.3, 0.06])
    # Lowest point of the turned slab: its half-extent along z after the turn.
    low = 0.5 * (abs(np.sin(a)) * slab_size[1] + abs(np.cos(a)) * slab_size[2])
    slab = rotated_box((0.3, 0.25, low), slab_size, _rot_z(0.4) @ _rot_x(a))
    plank = box((0.25, -0.45, 0.01), (0.6, 0.12, 0.02), -0.2)
    parts = [cube, slab, plank]
    v, t = merge(parts)
    light = emissive_cube((0.1, 0.2, 1.5), 0.25)
    return Scene("contact: objects resting on the floor", light, v, t, *_floor(n, 1.0, keep_fn=_outside(parts)),
                 convex=[p[0] for p in parts], note="held out: zero gap to the receiver; light a glowing cube")


def thin_sheet(n=28):
    # A 1 mm sheet standing almost edge-on to the light: its plane (normal
    # along x, turned 4 deg) passes 2 cm from the light's centre, so from
    # the floor it is a sliver in front of the light across the whole
    # penumbra; a second sheet 20 deg off edge-on beside it.
    s1 = rotated_box((0.02, 0.0, 0.9), (0.001, 0.9, 0.8), _rot_z(np.radians(4.0)))
    s2 = rotated_box((-0.5, 0.2, 0.7), (0.001, 0.5, 0.5), _rot_z(np.radians(20.0)))
    v, t = merge([s1, s2])
    light = emissive_plane(0.0, 0.0, 1.9, 0.3, 0.3)
    return Scene("thin sheets nearly edge-on to the light", light, v, t, *_floor(n, 1.0),
                 convex=[s1[0], s2[0]], note="held out: near-degenerate silhouettes")


def instances(n=28):
    # One mesh (a coarse UV sphere, convex) placed five times, scaled and
    # turned as linked duplicates are; a tilted glowing plane.
    from penumbra.dev.procedural_scenes import uv_sphere

    base_v, base_t = uv_sphere((0.0, 0.0, 0.0), 1.0, 10, 6)
    placements = [((-0.4, -0.3, 0.6), 0.18, 0.0), ((0.3, -0.35, 0.8), 0.12, 0.5), ((0.0, 0.3, 0.5), 0.22, 1.0),
                  ((0.45, 0.35, 1.0), 0.1, 1.5), ((-0.45, 0.4, 1.1), 0.15, 2.0)]
    parts = [(base_v * s @ _rot_z(a).T @ _rot_x(0.3 * a).T + c, base_t) for c, s, a in placements]
    v, t = merge(parts)
    light = emissive_plane(0.1, 0.1, 1.8, 0.35, 0.25, tilt_x=np.radians(25.0))
    return Scene("one mesh instanced five times", light, v, t, *_floor(n, 1.1), convex=[p[0] for p in parts],
                 note="held out: instances of one mesh")


HELD_OUT = (louvre_close_flat, louvre_open_tilted, louvre_dense_steep, box_grid, contact, thin_sheet, instances)
