"""Scenes built in code: the paper's Fig. 7 set-up and simple meshes.

One definition of each test scene, used by the tests, the benchmarks and the
demo (which turns the same meshes into Blender objects), so every figure we
report refers to the same geometry. Meshes are (vertices (V, 3), triangles
(T, 3)) world-space numpy arrays; the occluders here are convex, so the exact
reference (``reference.py``) applies to them.

Fig. 7 (Section 5): "a triangular source parallel to the floor, above and
slightly behind three objects (a sphere, a cone and a box-like object)".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.light import PolygonLight


def uv_sphere(center, radius, segments=32, rings=16):
    th = np.linspace(0, np.pi, rings + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack(
        [np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph), np.cos(th)[:, None] * np.ones_like(ph)],
        axis=-1,
    ).reshape(-1, 3)
    verts = np.vstack([[0, 0, 1], ring, [0, 0, -1]]) * radius + np.asarray(center, float)
    tris = []
    s = segments
    for j in range(s):  # caps
        tris.append([0, 1 + j, 1 + (j + 1) % s])
        last = 1 + (rings - 2) * s
        tris.append([len(verts) - 1, last + (j + 1) % s, last + j])
    for i in range(rings - 2):
        for j in range(s):
            a, b = 1 + i * s + j, 1 + i * s + (j + 1) % s
            c, d = a + s, b + s
            tris += [[a, c, b], [b, c, d]]
    return verts, np.array(tris, dtype=np.int64)


def cone(base_center, radius, height, sides=32):
    base_center = np.asarray(base_center, float)
    ph = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = base_center + np.stack([radius * np.cos(ph), radius * np.sin(ph), np.zeros(sides)], axis=1)
    verts = np.vstack([ring, base_center + [0, 0, height], base_center])
    apex, bottom = sides, sides + 1
    tris = [[j, (j + 1) % sides, apex] for j in range(sides)] + [[bottom, (j + 1) % sides, j] for j in range(sides)]
    return verts, np.array(tris, dtype=np.int64)


def box(center, size, angle_z=0.0):
    c, s = np.cos(angle_z), np.sin(angle_z)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    corners = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
    verts = (corners * np.asarray(size, float)) @ rot.T + np.asarray(center, float)
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    tris = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return verts, np.array(tris, dtype=np.int64)


def merge(meshes):
    """Concatenate meshes into one triangle soup."""
    verts, tris, base = [], [], 0
    for v, t in meshes:
        verts.append(v)
        tris.append(t + base)
        base += len(v)
    return np.vstack(verts), np.vstack(tris)


@dataclass(frozen=True)
class Fig7Scene:
    light: PolygonLight
    occluders: tuple  # ((vertices, triangles), ...) convex meshes
    floor_half_size: float  # the floor is the square |x|, |y| <= this, z = 0
    # The triangle light is a glowing mesh; Blender leaves its Visibility >
    # Shadow on, so it is an occluder like any other mesh (an area lamp is not).
    light_is_mesh: bool = False

    @property
    def occluder_vertices(self):
        return [v for v, _ in self.occluders]

    def occluder_mesh(self):
        """Every shadow-casting triangle, as the Blender scene has them."""
        meshes = list(self.occluders)
        if self.light_is_mesh:
            lamp = self.light
            meshes.append((lamp.vertices, np.array([f for f in lamp.faces], dtype=np.int64)))
        return merge(meshes)

    def floor_grid(self, n: int):
        """n×n texel centres of the floor in lightmap order (rows of constant y,
        bottom-up, left to right), with normals, query ids and ``prev``."""
        h = self.floor_half_size
        c = (np.arange(n) + 0.5) / n * 2 * h - h
        x, y = np.meshgrid(c, c)
        points = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
        normals = np.tile([0.0, 0.0, 1.0], (n * n, 1))
        prev = np.arange(n * n) - 1
        prev[::n] = -1
        return points, normals, np.arange(n * n, dtype=np.int64), prev


def fig7_scene(light: str = "triangle", radiance: float = 10.0, resting: bool = False) -> Fig7Scene:
    """The Fig. 7 set-up: floor 4 m × 4 m at z = 0; sphere, cone and box in a
    row; the light 2.4 m up, parallel to the floor and 0.9 m behind (+y) the
    objects, so their penumbrae fall on the floor in front of them (−y).
    The cone and the box stand on the floor; the sphere floats 2 cm above it,
    unless ``resting`` (it then touches the floor, as a user would place it)."""
    occluders = (
        uv_sphere((-1.0, 0.25, 0.45 if resting else 0.47), 0.45, segments=48, rings=24),
        cone((0.05, 0.25, 0.0), 0.4, 1.1, sides=48),
        box((1.05, 0.25, 0.35), (0.6, 0.6, 0.7), angle_z=np.radians(25)),
    )
    z, cy = 2.4, 1.15
    if light == "triangle":
        r = 0.75
        ang = np.radians([90, 210, 330])
        verts = np.stack([r * np.cos(ang), cy + r * np.sin(ang), np.full(3, z)], axis=1)
        faces = ([0, 2, 1],)  # clockwise from above: the normal faces the floor
    elif light == "square":
        s = 0.6
        verts = np.array([[-s, cy - s, z], [s, cy - s, z], [s, cy + s, z], [-s, cy + s, z]])
        faces = ([0, 3, 2, 1],)
    else:
        raise ValueError(f"unknown Fig. 7 light {light!r}; choose 'triangle' or 'square'")
    lamp = PolygonLight(f"Fig7 {light} light", verts, faces, np.full(3, radiance), one_sided=light == "square")
    return Fig7Scene(lamp, occluders, floor_half_size=2.0, light_is_mesh=light == "triangle")
