"""The light model the core works on: planar convex polygons of one emitter.

A Blender area light is one polygon (square/rectangle: a quad; disk/ellipse:
an n-gon); an emissive mesh is one light whose faces are its polygons. Faces
share vertex indices so visibility at a shared vertex, and along a shared
edge, is computed once (paper Section 3.1: "the edges share these vertices").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .emission_texture import EmissionTexture


@dataclass(frozen=True)
class PolygonLight:
    """One light: ``vertices`` (V, 3) in world space, ``faces`` a tuple of
    vertex-index arrays (each a planar convex polygon, counter-clockwise seen
    from the emitting side; a non-convex or self-intersecting face is
    refused with a ValueError), ``radiance`` (F, 3) per face in Cycles' units
    (emission colour × strength). ``one_sided`` lights emit only towards the
    side their face normals point to (Blender area lights); emissive meshes
    emit from both sides, as Cycles' mesh lights do."""

    name: str
    vertices: np.ndarray
    faces: tuple
    radiance: np.ndarray
    one_sided: bool = False
    # Emission that varies over a face (a texture, a gradient): per face the
    # gradient (F, 3 channels, 3 world axes) of an affine radiance field
    # L(x) = radiance[f] + gradient[f] @ (x - centroid[f]); ``radiance`` is
    # then the face's mean (its value at the area centroid). None (or all
    # zero): uniform faces, integrated with Lambert's exact formula alone.
    # Non-zero: Section 4's cubature weights the visible domain (``shade``).
    radiance_gradient: np.ndarray | None = None
    # Blender area lights' Spread (radians, (0, pi]): below pi, Cycles' soft-box
    # grid attenuates each light sample by max((tan(spread/2) - tan a) k, 0),
    # a the angle between the sample's direction to the receiver and the
    # face normal (``kernel/light/area.h``, k from ``scene/light.cpp``); this
    # too goes through the cubature path.
    spread: float = math.pi
    # An image feeding the emission (Cycles' Image Texture node): ``emission_image``
    # (H, W, 3) linear radiance (colour x strength; but see ``emission_srgb``), ``emission_uv`` (F, 2, 4) per
    # face the affine map world (x, y, z, 1) -> UV (all NaN where the image does
    # not cover the face), Cycles' extension and interpolation names. Plain
    # fields so the light travels to worker processes as data; the lookup
    # structure is ``texture`` (``emission_texture.EmissionTexture``). For the
    # faces it covers, ``radiance`` becomes the image's mean over the face.
    emission_image: np.ndarray | None = None
    emission_uv: np.ndarray | None = None
    emission_extension: str = "REPEAT"
    emission_interpolation: str = "Linear"
    # A byte sRGB image: ``emission_image`` holds the encoded texels (0..1),
    # decoded as Cycles does (after interpolating), times ``emission_strength``.
    emission_srgb: bool = False
    emission_strength: float = 1.0
    # Filled in by __post_init__: per-face unit normals (F, 3), areas (F,)
    # and area centroids (F, 3).
    normals: np.ndarray = field(init=False, repr=False)
    areas: np.ndarray = field(init=False, repr=False)
    centroids: np.ndarray = field(init=False, repr=False)
    # With an emission image: the lookup, and per face (F,) the midpoint
    # splits its cubature needs for the picture's detail (0 for others).
    texture: EmissionTexture | None = field(init=False, repr=False)
    texture_levels: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self):
        verts = np.asarray(self.vertices, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) < 3:
            raise ValueError(f"light {self.name!r}: vertices must be an (V>=3, 3) array, got shape {verts.shape}")
        if not np.all(np.isfinite(verts)):
            raise ValueError(f"light {self.name!r}: vertices contain NaN or infinite coordinates")
        faces = tuple(np.asarray(f, dtype=np.int64) for f in self.faces)
        if not faces:
            raise ValueError(f"light {self.name!r}: has no faces")
        rad = np.asarray(self.radiance, dtype=np.float64)
        if rad.shape == (3,):
            rad = np.broadcast_to(rad, (len(faces), 3)).copy()
        if rad.shape != (len(faces), 3) or not np.all(np.isfinite(rad)) or np.any(rad < 0):
            raise ValueError(f"light {self.name!r}: radiance must be finite, non-negative, shape (F, 3)")
        normals, areas, centroids = [], [], []
        for i, f in enumerate(faces):
            if len(f) < 3 or f.min() < 0 or f.max() >= len(verts) or len(set(f.tolist())) != len(f):
                raise ValueError(f"light {self.name!r}: face {i} has invalid vertex indices {f.tolist()}")
            p = verts[f]
            # Newell's normal: robust for any planar polygon.
            n = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0) * 0.5
            area = float(np.linalg.norm(n))
            scale = max(np.ptp(p, axis=0).max(), 1e-300)
            if not area > 1e-12 * scale * scale:
                raise ValueError(f"light {self.name!r}: face {i} is degenerate (zero area)")
            n = n / area
            if np.abs((p - p.mean(axis=0)) @ n).max() > 1e-6 * scale:
                raise ValueError(f"light {self.name!r}: face {i} is not planar")
            # Convex (Section 4 splits a quad along a diagonal and case (d)
            # tests the diagonals' crossing, which lies outside a non-convex
            # quad; the fixed fan of an n-gon likewise needs a convex face):
            # every turn has the sign of the normal, and the turns add up
            # to one revolution (a star polygon turns twice).
            e = np.roll(p, -1, axis=0) - p
            e_next = np.roll(e, -1, axis=0)
            turn = np.cross(e, e_next) @ n
            if turn.min() < -1e-9 * scale * scale:
                raise ValueError(f"light {self.name!r}: face {i} is not convex (split it into convex "
                                 f"polygons or triangles; emissive meshes are split by the gatherer)")
            ang = np.arctan2(turn, np.einsum("ij,ij->i", e, e_next))
            if abs(ang.sum() - 2.0 * np.pi) > 1e-6:
                raise ValueError(f"light {self.name!r}: face {i} is self-intersecting (not a convex polygon)")
            normals.append(n)
            areas.append(area)
            # Area centroid: the fan triangles' centroids weighted by their areas.
            w = np.cross(p[1:-1] - p[0], p[2:] - p[0]) @ n
            centroids.append(((p[0] + p[1:-1] + p[2:]) / 3.0 * w[:, None]).sum(axis=0) / w.sum())
        grad = self.radiance_gradient
        if grad is not None:
            grad = np.asarray(grad, dtype=np.float64)
            if grad.shape != (len(faces), 3, 3) or not np.all(np.isfinite(grad)):
                raise ValueError(f"light {self.name!r}: radiance_gradient must be finite, shape (F, 3, 3)")
            for i, f in enumerate(faces):
                at_corners = rad[i][None, :] + (verts[f] - centroids[i]) @ grad[i].T
                if at_corners.min() < -1e-9 * max(rad[i].max(), 1e-300):
                    raise ValueError(f"light {self.name!r}: face {i}'s emission gradient makes its radiance "
                                     f"negative at a corner")
            if not np.any(grad):
                grad = None
        object.__setattr__(self, "radiance_gradient", grad)
        if not (isinstance(self.spread, (int, float)) and 0.0 < self.spread <= math.pi + 1e-9):
            raise ValueError(f"light {self.name!r}: spread must be an angle in (0, 180] degrees, got {self.spread!r}")
        object.__setattr__(self, "spread", min(float(self.spread), math.pi))
        object.__setattr__(self, "centroids", np.array(centroids))
        texture, levels = None, None
        if (self.emission_image is None) != (self.emission_uv is None):
            raise ValueError(f"light {self.name!r}: emission_image and emission_uv come together")
        if self.emission_image is not None:
            try:
                texture = EmissionTexture(self.emission_image, self.emission_uv, self.emission_extension,
                                          self.emission_interpolation, self.emission_srgb,
                                          self.emission_strength)
            except ValueError as exc:
                raise ValueError(f"light {self.name!r}: {exc}") from None
            if len(texture.uv_maps) != len(faces):
                raise ValueError(f"light {self.name!r}: emission_uv must have one map per face "
                                 f"({len(faces)}), got {len(texture.uv_maps)}")
            covered = np.flatnonzero(texture.covered)
            # The faces' fan triangles carry the detail measure; a face's
            # level is its fan triangles' largest.
            tri, owner = [], []
            for i in covered:
                p = verts[faces[i]]
                tri.append(np.stack([np.broadcast_to(p[0], (len(p) - 2, 3)), p[1:-1], p[2:]], axis=1))
                owner.append(np.full(len(p) - 2, i))
            levels = np.zeros(len(faces), dtype=np.int64)
            if covered.size:
                tri, owner = np.concatenate(tri), np.concatenate(owner)
                lv, mean = texture.face_detail(tri, owner)
                np.maximum.at(levels, owner, lv)
                w = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
                face_mean = np.zeros((len(faces), 3))
                np.add.at(face_mean, owner, mean * w[:, None])
                rad = rad.copy()
                rad[covered] = face_mean[covered] / np.array(areas)[covered, None]
        object.__setattr__(self, "texture", texture)
        object.__setattr__(self, "texture_levels", levels)
        object.__setattr__(self, "vertices", verts)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "radiance", rad)
        object.__setattr__(self, "normals", np.array(normals))
        object.__setattr__(self, "areas", np.array(areas))

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    @property
    def textured(self) -> bool:
        """Whether the emission varies over the light (a radiance field over
        some face, or a spread below 180 degrees): the cubature path."""
        return self.radiance_gradient is not None or self.spread < math.pi or self.texture is not None

    def spread_factor(self, face, points, x) -> np.ndarray:
        """Cycles' spread attenuation (...,) of light samples x (..., 3) of
        faces ``face`` (...) seen from ``points`` (..., 3) (1 at 180 degrees)."""
        if self.spread >= math.pi:
            return np.ones(np.shape(x)[:-1])
        half = 0.5 * self.spread
        tan_h = math.tan(half)
        k = 1.0 / (tan_h - half) if half > 0.05 else 3.0 / half ** 3  # Cycles' normalize_spread
        d = np.asarray(points) - np.asarray(x)
        n = self.normals[np.asarray(face)]
        cos_a = np.einsum("...j,...j->...", d, n) / np.maximum(np.linalg.norm(d, axis=-1), 1e-300)
        if not self.one_sided:
            cos_a = np.abs(cos_a)
        tan_a = np.sqrt(np.maximum(1.0 - cos_a * cos_a, 0.0)) / np.maximum(cos_a, 1e-300)
        return np.where(cos_a > 0.0, np.maximum((tan_h - tan_a) * k, 0.0), 0.0)

    def radiance_at(self, face, x, patches=None, weights=None) -> np.ndarray:
        """Radiance (..., 3) at points x (..., 3) of faces ``face`` (...) (same
        leading shape). ``patches`` (R, 3, 3) and ``weights`` (Q,), with face
        and x of shape (R, Q[, 3]): the cubature sub-triangle each row of
        points lies in and the rule's weights, so an emission image is read
        prefiltered to the rule's scale with its exact mean over each
        sub-triangle (``EmissionTexture.radiance``; None: point samples)."""
        face = np.asarray(face)
        r = self.radiance[face]
        if self.radiance_gradient is not None:
            dx = np.asarray(x) - self.centroids[face]
            r = np.maximum(r + np.einsum("...cj,...j->...c", self.radiance_gradient[face], dx), 0.0)
        if self.texture is not None:
            on = self.texture.covered[face]
            if np.any(on):
                r = np.array(np.broadcast_to(r, np.shape(x)[:-1] + (3,)))
                if patches is None:
                    r[on] = self.texture.radiance(face[on][:, None], np.asarray(x)[on][:, None])[:, 0]
                else:
                    rows = np.flatnonzero(on.any(axis=1))
                    tex = self.texture.radiance(face[rows], np.asarray(x)[rows], np.asarray(patches)[rows], weights)
                    r[rows] = np.where(on[rows][..., None], tex, r[rows])
        return r

    @property
    def power_weight(self) -> np.ndarray:
        """Per-face scalar radiance (mean of RGB), for shadow-factor weighting."""
        return self.radiance.mean(axis=1)
