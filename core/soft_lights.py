"""Point, spot and sun lights as polygonal lights per shading point.

The paper's algorithm (Sections 3-4) is for polygonal sources. Every soft
Blender lamp is one, seen from a shading point p:

- a **sphere** of radius r (Cycles' point light with Soft Falloff off) seen
  from p subtends a circular cone of half-angle beta, sin(beta) = r / d: its
  visible outline is exactly the rim of the spherical cap, a circle in the
  plane perpendicular to p - c at distance r^2 / d from the centre c, of
  radius r cos(beta);
- Cycles' point light with **Soft Falloff** on (Blender's default) is a disk
  of radius r through c facing p (``kernel/light/point.h``: "point light with
  ad-hoc radius based on oriented disk"): a cone of tan(beta) = r / d;
- a **spot** is either of these with Cycles' cone attenuation
  (``SpotCone``) on the direction of each light sample to p;
- a **sun** of angular diameter 2 beta is a cone of directions: a disk at
  the far end of p's own segment towards the sun, with the same directions
  from every point (no parallax) and placed just beyond the scene's bounds,
  so its segments cross every occluder in that direction and no more (the
  segment trim is relative: a needlessly long segment would trim away
  occluders near p).

Each outline is replaced by a regular k-gon of the same area (circumradius
rho sqrt(2 pi / (k sin(2 pi / k)))) in a frame that turns with the minimal
rotation from the light's own axis to p's direction, so neighbouring points
see nearly the same polygon with the same vertex numbering and TDF's
coherence along a row carries over. The visible part of the k-gon comes
from the paper's algorithm (``polygon_source.light_domains`` with per-point
vertices); its ratio to the whole k-gon's Lambert form factor is applied to
the EXACT unshadowed form factor of the cone (``cap_form_factor``), so an
unoccluded point gets the exact answer whatever k, and the k-gon's shape
only shapes the penumbra. k follows RSB's tolerance: the k-gon's sagitta
rho pi^2 / (2 k^2) is kept below RSB's error on an edge, epsilon 2 pi rho / k,
i.e. k >= pi / (4 epsilon) (16 at the paper's epsilon = 0.05).

Beyond the paper (presets with ``max_depth`` > 0, the default): the
repair layer of ``sources/subdivision`` checks the per-point polygon's
visible domain (validation tests, the C000 blind spot, row neighbours'
failures) and a point that fails is shaded by stratified sampling of the
lamp's cone of directions instead (``shade_soft_light``).

A spot's attenuation varies over the light (within the cone of directions
the light subtends): it is integrated over the visible domain with the
cubature rule (``cubature.domain_emission_mean``, Section 4's path for
varying emission). Radius 0 (or a sun angle of 0) is a hard shadow: one
visibility test per point.

Units (as ``shade``): radiance x form factor per RGB channel. ``SphereLight``
takes ``intensity`` = L r^2 (the value at distance d on the axis is
intensity cos(theta) / d^2 in the far field, whatever r); ``SunLight`` takes
``irradiance`` (Cycles' strength x colour in W/m^2; the value at normal
incidence is irradiance / pi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import rng
from .integrate.cubature import domain_emission_mean, visible_domain_pieces
from .integrate.lambert import form_factor
from .sources import subdivision
from .sources.configurations import CONFIG_MASK, FALLBACK, FULLY_OCCLUDED, MF_USED, Config, dominant_config
from .sources.polygon_source import light_domains, light_layout

MIN_SIDES = 8
MAX_SIDES = 32
CUBATURE_DEGREE = 5
CUBATURE_LEVELS = 1  # midpoint splits of each fan triangle: the smoothstep has kinks at both ends


def polygon_sides(epsilon: float) -> int:
    """Sides of the per-point polygon for RSB tolerance ``epsilon`` (even,
    so the fixed fan of ``light_layout`` is all quads)."""
    k = math.ceil(math.pi / (4.0 * epsilon))
    k += k % 2
    return int(min(max(k, MIN_SIDES), MAX_SIDES))


def _vec3(name, owner, v, unit=False):
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"light {owner!r}: {name} must be 3 finite numbers, got {v!r}")
    if unit:
        n = float(np.linalg.norm(a))
        if not n > 0.0:
            raise ValueError(f"light {owner!r}: {name} must be a non-zero vector")
        # Idempotent: a unit vector stays bit for bit (a lamp sent to a worker process shades the same).
        if abs(n - 1.0) > 4e-16:
            a = a / n
    return a


def _rgb(name, owner, v):
    a = np.asarray(v, dtype=np.float64)
    if a.shape == ():
        a = np.full(3, float(a))
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"light {owner!r}: {name} must be finite and non-negative (RGB), got {v!r}")
    return a


@dataclass(frozen=True)
class SpotCone:
    """Cycles' spot attenuation (``kernel/light/spot.h``, ``scene/light.cpp``):
    smoothstep((cos a - cos(size / 2)) / ((1 - cos(size / 2)) blend)), a the
    angle between the spot's axis and the direction from the light sample
    to the receiver; blend 0 is a hard cut."""

    axis: np.ndarray  # (3,) unit: the direction the spot points (Blender's local -Z)
    size: float  # full cone angle (Blender's spot_size), radians in (0, pi]
    blend: float  # Blender's spot_blend, [0, 1]

    def __post_init__(self):
        object.__setattr__(self, "axis", _vec3("spot axis", "spot", self.axis, unit=True))
        if not (math.isfinite(self.size) and 0.0 < self.size <= math.pi + 1e-9):
            raise ValueError(f"spot size must be an angle in (0, 180] degrees, got {math.degrees(self.size)!r}")
        if not (math.isfinite(self.blend) and 0.0 <= self.blend <= 1.0):
            raise ValueError(f"spot blend must be in [0, 1], got {self.blend!r}")

    @property
    def cos_half(self) -> float:
        return math.cos(0.5 * self.size)

    def attenuation(self, directions) -> np.ndarray:
        """(...,) factor for unit ``directions`` (..., 3) from light to receiver."""
        c = np.asarray(directions, dtype=np.float64) @ self.axis
        if self.blend <= 0.0:
            return (c > self.cos_half).astype(np.float64)
        f = np.clip((c - self.cos_half) / ((1.0 - self.cos_half) * self.blend), 0.0, 1.0)
        return f * f * (3.0 - 2.0 * f)


@dataclass(frozen=True)
class SphereLight:
    """A point or spot lamp: ``center`` (3,), ``radius`` >= 0 (0 = a point:
    hard shadows), ``intensity`` (3,) = radiance x radius^2 (see the module
    docstring), ``soft_falloff`` (Cycles' disk facing the point, Blender's
    default) or a true sphere, ``spot`` (``SpotCone`` or None), ``axis``
    (3,) the lamp's pointing direction (its local -Z): the reference of the
    per-point polygon's frame, whose only singular direction is behind the
    lamp."""

    name: str
    center: np.ndarray
    radius: float
    intensity: np.ndarray
    soft_falloff: bool = True
    spot: SpotCone | None = None
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))

    def __post_init__(self):
        object.__setattr__(self, "center", _vec3("location", self.name, self.center))
        object.__setattr__(self, "axis", _vec3("axis", self.name, self.axis, unit=True))
        object.__setattr__(self, "intensity", _rgb("intensity", self.name, self.intensity))
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius >= 0.0):
            raise ValueError(f"light {self.name!r}: radius must be a finite number >= 0, got {self.radius!r}")
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def power_weight(self) -> np.ndarray:
        return np.array([self.intensity.mean()])


@dataclass(frozen=True)
class SunLight:
    """A sun lamp: ``direction`` (3,) the direction its light travels (the
    lamp's local -Z), ``angle`` its angular diameter (radians, 0 = hard
    shadows), ``irradiance`` (3,) W/m^2 at normal incidence, ``scene_bounds``
    ((3,), (3,)) a box holding every occluder (the far end of the segments)."""

    name: str
    direction: np.ndarray
    angle: float
    irradiance: np.ndarray
    scene_bounds: tuple

    def __post_init__(self):
        object.__setattr__(self, "direction", _vec3("direction", self.name, self.direction, unit=True))
        object.__setattr__(self, "irradiance", _rgb("strength", self.name, self.irradiance))
        if not (isinstance(self.angle, (int, float)) and math.isfinite(self.angle) and 0.0 <= self.angle < math.pi):
            raise ValueError(f"light {self.name!r}: sun angle must be in [0, 180) degrees, got {self.angle!r}")
        object.__setattr__(self, "angle", float(self.angle))
        lo, hi = (_vec3("scene bounds", self.name, b) for b in self.scene_bounds)
        if np.any(hi < lo):
            raise ValueError(f"light {self.name!r}: scene bounds must have lo <= hi")
        object.__setattr__(self, "scene_bounds", (lo, hi))

    @property
    def power_weight(self) -> np.ndarray:
        return np.array([self.irradiance.mean()])


SOFT_LIGHT_TYPES = (SphereLight, SunLight)


def cap_form_factor(sin_half, cos_theta) -> np.ndarray:
    """Exact form factor from a differential area to a circular cone of
    directions of half-angle beta (sin_half = sin beta) whose axis makes
    angle theta with the area's normal: sin^2(beta) cos(theta) while the cone
    is wholly above the horizon, the closed form for a sphere cut by the
    horizon (a differential area to a sphere, e.g. Howell's catalogue of
    configuration factors: H = 1 / sin beta) between, 0 below. Any cone of
    directions is a sphere's, so this serves the sphere, the disk facing the
    point (sin beta = r / sqrt(d^2 + r^2)) and the sun alike."""
    s = np.clip(np.asarray(sin_half, dtype=np.float64), 0.0, 1.0)
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), -1.0, 1.0)
    s, c = np.broadcast_arrays(s, c)
    out = np.where(c >= s, s * s * c, 0.0)
    mid = (np.abs(c) < s) & (s > 0.0)
    if np.any(mid):
        sm, cm = s[mid], c[mid]
        sin_t = np.sqrt(np.maximum(1.0 - cm * cm, 1e-300))
        cos_b = np.sqrt(np.maximum(1.0 - sm * sm, 0.0))  # sqrt(H^2 - 1) / H
        # sqrt(H^2-1)/(H sin t) = cos_b / sin_t; sqrt(H^2-1) cot t = (cos_b / sm) cm / sin_t;
        # sqrt(1 - H^2 cos^2 t) = sqrt(1 - cm^2 / sm^2).
        f = (0.5 - np.arcsin(np.clip(cos_b / sin_t, -1.0, 1.0)) / np.pi
             + sm * sm / np.pi * (cm * np.arccos(np.clip(-(cos_b / sm) * cm / sin_t, -1.0, 1.0))
                                  - (cos_b / sm) * np.sqrt(np.maximum(1.0 - (cm / sm) ** 2, 0.0))))
        out = out.copy()
        out[mid] = np.maximum(f, 0.0)
    return out


def _minimal_rotation_frame(reference, target):
    """(u, v) (N, 3) with u x v = ``target`` (N, 3) unit: a fixed frame about
    ``reference`` (3,) carried by the minimal rotation taking reference to
    target (Rodrigues), smooth in target except at -reference."""
    a = reference
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, a)
    e1 /= np.linalg.norm(e1)
    v = np.cross(a, target)
    c = target @ a
    k = 1.0 / np.maximum(1.0 + c, 1e-12)

    def rot(x):
        vx = np.cross(v, x)
        return x + vx + np.cross(v, vx) * k[:, None]

    u = rot(np.broadcast_to(e1, target.shape))
    u -= np.einsum("ij,ij->i", u, target)[:, None] * target
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
    return u, np.cross(target, u)


def _regular_polygon(centre, toward, radius, k, reference):
    """(N, k, 3): area-matched regular k-gons of disks (centre, unit normal
    ``toward`` the point, ``radius``), counter-clockwise seen from the point."""
    u, v = _minimal_rotation_frame(reference, toward)
    big = radius * math.sqrt(2.0 * math.pi / (k * math.sin(2.0 * math.pi / k)))
    a = 2.0 * math.pi * np.arange(k) / k
    return (centre[:, None, :] + big[:, None, None] * (np.cos(a)[None, :, None] * u[:, None, :]
                                                       + np.sin(a)[None, :, None] * v[:, None, :]))


@dataclass(frozen=True)
class _PointPolygons:
    """The per-point polygon as ``light_domains`` reads a light: vertices
    (N, k, 3), one face."""

    vertices: np.ndarray
    faces: tuple


@dataclass
class SoftShading:
    unshadowed: np.ndarray  # (N, 3)
    shadowed: np.ndarray  # (N, 3)
    tests: np.ndarray  # (N,)
    config: np.ndarray  # (N,) uint8
    counts: dict
    ld: object = None


def _geometry(points, normals, light):
    """Per point: direction to the light's centre s (N, 3), cone half-angle
    sine (N,), distance d (N,) (inf for the sun), and the value scale that
    turns the cone's form factor into radiance x form factor (N, 3)."""
    n = len(points)
    if isinstance(light, SunLight):
        s = np.broadcast_to(-light.direction, (n, 3)).copy()
        sin_half = np.full(n, math.sin(0.5 * light.angle))
        scale = light.irradiance / math.pi / max(sin_half[0] ** 2, 1e-300) if light.angle > 0 else None
        return s, sin_half, np.full(n, np.inf), scale
    to = light.center[None, :] - points
    d = np.linalg.norm(to, axis=1)
    s = to / np.maximum(d, 1e-300)[:, None]
    r = light.radius
    if light.soft_falloff:
        sin_half = r / np.sqrt(d * d + r * r)
    else:
        sin_half = np.minimum(r / np.maximum(d, 1e-300), 1.0)
    scale = light.intensity / (r * r) if r > 0 else None
    return s, sin_half, d, scale


def _far(points, light):
    """Distance along the sun direction from each point to just beyond the
    scene's bounds (every occluder lies nearer)."""
    lo, hi = light.scene_bounds
    s = -light.direction
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    reach = (corners @ s)[None, :].max(axis=1) - points @ s
    diag = float(np.linalg.norm(hi - lo))
    return np.maximum(reach, 0.0) + 0.01 * diag + 1e-3


def _attenuation(light, points, x):
    """Spot attenuation of light samples x (..., 3) seen from ``points``."""
    if not isinstance(light, SphereLight) or light.spot is None:
        return np.ones(x.shape[:-1])
    d = points - x
    d = d / np.maximum(np.linalg.norm(d, axis=-1), 1e-300)[..., None]
    return light.spot.attenuation(d)


UNSHADOWED_SIDES = 16  # the polygon of the unshadowed spot integral (independent of the settings)


@dataclass
class _Unshadowed:
    value: np.ndarray  # (N, 3)
    s: np.ndarray  # (N, 3) unit direction to the light's centre
    sin_half: np.ndarray
    d: np.ndarray
    cos_t: np.ndarray
    f_exact: np.ndarray
    inside: np.ndarray
    active: np.ndarray  # soft lights: points that need the per-point polygon
    scale: np.ndarray | None
    far: np.ndarray | None


def _polygons(light, points, u, idx, k):
    """(M, k, 3) per-point polygons of the points ``idx``."""
    sa = u.s[idx]
    if isinstance(light, SunLight):
        dist = u.far[idx]
        centre = points[idx] + dist[:, None] * sa
        rad = dist * math.tan(0.5 * light.angle)
        reference = light.direction  # the disk faces the point: the frame is the identity rotation
    elif light.soft_falloff:
        centre = np.broadcast_to(light.center, (idx.size, 3))
        rad = np.full(idx.size, light.radius)
        reference = light.axis
    else:
        da = u.d[idx]
        centre = light.center[None, :] - (light.radius ** 2 / da)[:, None] * sa
        rad = light.radius * np.sqrt(np.maximum(1.0 - (light.radius / da) ** 2, 0.0))
        reference = light.axis
    return _regular_polygon(centre, -sa, rad, k, reference)


def _spot_mean(light, points, normals, pieces):
    """Cubature mean of the spot attenuation over signed pieces (NaN -> 0)."""
    def emission(owner, x):
        return _attenuation(light, points[owner][:, None, :], x)
    m = domain_emission_mean(points, normals, pieces, emission, CUBATURE_DEGREE, CUBATURE_LEVELS)[:, 0]
    return np.where(np.isfinite(m), m, 0.0)


def _whole(polys):
    m, k = polys.shape[:2]
    return [(np.arange(m), polys, np.full(m, k), np.ones(m))]


def unshadowed_soft(points, normals, light) -> _Unshadowed:
    """Phase 0 for a soft light: the exact unshadowed value (N, 3) (no test)."""
    n = len(points)
    s, sin_half, d, scale = _geometry(points, normals, light)
    cos_t = np.einsum("ij,ij->i", normals, s)
    sun = isinstance(light, SunLight)
    far = _far(points, light) if sun else None
    spot = light.spot if isinstance(light, SphereLight) else None
    if spot is not None:
        # The light spans the cone of half-angle beta about -s; only points
        # whose cone meets the spot's can be lit.
        beta = np.arcsin(np.clip(sin_half, 0.0, 1.0))
        off = np.arccos(np.clip(-(s @ spot.axis), -1.0, 1.0))
        cone_ok = off < 0.5 * spot.size + beta + 1e-9
    else:
        cone_ok = np.ones(n, bool)
    if scale is None:  # radius / angle 0: a point or a direction
        if sun:
            value = (light.irradiance / math.pi)[None, :] * np.maximum(cos_t, 0.0)[:, None]
        else:
            value = light.intensity[None, :] * (np.maximum(cos_t, 0.0) / np.maximum(d * d, 1e-300))[:, None]
            value = value * _attenuation(light, points, np.broadcast_to(light.center, (n, 3)))[:, None]
        value = value * cone_ok[:, None]
        active = value.max(axis=1) > 0.0
        return _Unshadowed(value, s, sin_half, d, cos_t, None, np.zeros(n, bool), active, None, far)
    f_exact = cap_form_factor(sin_half, cos_t)
    inside = np.zeros(n, bool) if sun else (d <= light.radius) & (not light.soft_falloff)
    inside |= (~np.isfinite(f_exact)) | (d <= 1e-12 * (1.0 + np.abs(points).max(axis=1)))
    # Inside a sphere (Cycles: the whole hemisphere, no spot cone): all of it, no test.
    f_exact = np.where(inside, 1.0, f_exact)
    active = (f_exact > 0.0) & cone_ok & ~inside
    value = np.zeros((n, 3))
    value[inside] = scale[None, :]
    idx = np.flatnonzero(active)
    att = np.ones(idx.size)
    u = _Unshadowed(value, s, sin_half, d, cos_t, f_exact, inside, active, scale, far)
    if spot is not None and idx.size:
        att = _spot_mean(light, points[idx], normals[idx], _whole(_polygons(light, points, u, idx, UNSHADOWED_SIDES)))
    value[idx] = scale[None, :] * (f_exact[idx] * att)[:, None]
    return u


FALLBACK_BLOCK = 1 << 18  # fallback samples per batch (bounds their memory)
LAMP_FALLBACK_KEY = -2  # face key of the lamp fallback's random numbers (light-level edges use -1)


def _targets(light, points, u, idx, w):
    """Points on the lamp's emitting surface along unit directions ``w``
    (M, S, 3) from the points ``idx``: the disk facing the point (soft
    falloff), the sphere's near side, or the sun's far disk."""
    p = points[idx][:, None, :]
    c = np.einsum("msj,mj->ms", w, u.s[idx])
    if isinstance(light, SunLight):
        t = u.far[idx][:, None] / np.maximum(c, 1e-12)
    elif light.soft_falloff:
        t = u.d[idx][:, None] / np.maximum(c, 1e-12)
    else:
        d = u.d[idx][:, None]
        t = d * c - np.sqrt(np.maximum(light.radius ** 2 - d * d * np.maximum(1.0 - c * c, 0.0), 0.0))
    return p + t[..., None] * w


def _cone_fallback(light, points, normals, u, idx, visibility, query, seed, grid):
    """Jittered stratified visible fraction of the lamp's cone of directions
    at the points ``idx``: (ratio (M,), tests (M,)). grid x grid strata,
    uniform in solid angle ((1 - cos phi) x azimuth, what a light sampler
    draws for a sphere, a disk facing the point or the sun), each weighted
    by cos(theta) x the spot attenuation; the ratio of the visible weight to
    the whole is applied to the exact unshadowed value (a ratio estimator:
    an unblocked point gets exactly 1). Random numbers: ``Stream.STRATIFIED``
    keyed by the query id, so chunking changes nothing."""
    block = max(1, FALLBACK_BLOCK // (grid * grid))
    if idx.size > block:
        parts = [_cone_fallback(light, points, normals, u, idx[i:i + block], visibility, query[i:i + block], seed,
                                grid) for i in range(0, idx.size, block)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    s = u.s[idx]
    cos_b = np.sqrt(np.maximum(1.0 - u.sin_half[idx] ** 2, 0.0))
    helper = np.where(np.abs(s[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = np.cross(helper, s)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(s, e1)
    cell = np.arange(grid * grid)
    ci, cj = cell // grid, cell % grid
    q = query[:, None]
    ju = rng.uniform(seed, q, LAMP_FALLBACK_KEY, 0, int(rng.Stream.STRATIFIED), 2 * cell[None])
    jv = rng.uniform(seed, q, LAMP_FALLBACK_KEY, 0, int(rng.Stream.STRATIFIED), 2 * cell[None] + 1)
    c = 1.0 - (ci[None] + ju) / grid * (1.0 - cos_b)[:, None]  # cos phi, uniform in solid angle
    sp = np.sqrt(np.maximum(1.0 - c * c, 0.0))
    a = 2.0 * math.pi * (cj[None] + jv) / grid
    w = (c[..., None] * s[:, None] + (sp * np.cos(a))[..., None] * e1[:, None]
         + (sp * np.sin(a))[..., None] * e2[:, None])
    x = _targets(light, points, u, idx, w)
    weight = np.maximum(np.einsum("msj,mj->ms", w, normals[idx]), 0.0) * _attenuation(light, points[idx][:, None],
                                                                                          x)
    need = weight > 0
    seen = np.zeros(weight.shape, bool)
    rr, cc = np.nonzero(need)
    if rr.size:
        seen[rr, cc] = ~visibility.occluded(points[idx[rr]], x[rr, cc])
    den = weight.sum(axis=1)
    ratio = np.where(den > 0, (weight * seen).sum(axis=1) / np.where(den > 0, den, 1.0), 1.0)
    return ratio, need.sum(axis=1).astype(np.int64)


def _out_of_class(ld, points, normals, f_poly, visibility, query, prev, seed, bounds):
    """The repair layer's evidence on the per-point polygons
    (``subdivision``'s module docstring): (failed (M,) bool, tests (M,)).
    Validation tests at well-spread points of every triangle with
    discontinuities (``subdivision._validation_counts`` /
    ``_validate_pairs``: their number sized by the triangle's share of the
    point's light); the C000 blind spot: a point whose whole polygon was
    predicted lit although its frustum meets an occluder (the caller ran
    only such points) has its lit triangles whose own frustum meets one
    validated too; neighbour evidence: a failure at the previous or next
    point of the sweep row counts here as well."""
    m = len(points)
    dom = ld.domains
    pp = ld.pair_point
    base = dom.config & CONFIG_MASK
    lit = (base == Config.C000) & dom.base_visible
    all_lit = np.ones(m, bool)
    np.logical_and.at(all_lit, pp, lit)
    blind = np.zeros(pp.size, bool)
    if bounds is not None:
        cand = np.flatnonzero(lit & all_lit[pp])
        if cand.size:
            blind[cand] = bounds.frustum_maybe(points[pp[cand]], dom.triangles[cand])
    kp = subdivision._validation_counts(ld, points, normals, f_poly, None, blind)
    wrong, v_tests = subdivision._validate_pairs(ld, points, normals, visibility, query, seed, kp)
    tests = np.bincount(pp, weights=v_tests, minlength=m).astype(np.int64)
    own = np.bincount(pp, weights=wrong, minlength=m) > 0
    failed = own.copy()
    if subdivision.NEIGHBOUR_EVIDENCE:
        # Out-of-class clutter belongs to the occluders, which row
        # neighbours share; only their own failures count, so nothing
        # propagates along a row.
        failed |= subdivision._neighbour_any(prev, own[:, None])[:, 0] & (tests > 0)
    return failed, tests


def shade_soft_light(points, normals, light, visibility, settings, query, prev, *, occluder_bounds=None,
                     minimum_finding: bool = True) -> SoftShading:
    """Unshadowed and shadowed light of a ``SphereLight`` or ``SunLight`` at
    validated points (unit normals; see ``shade.shade_light``). With
    ``settings.max_depth`` > 0 the repair layer runs on the per-point
    polygon (``_out_of_class``: validation, the C000 blind spot, neighbour
    evidence); a point whose prediction fails falls back at once to
    stratified sampling of the lamp's cone of directions at the density
    ``subdivision`` reaches at its depth limit (``FALLBACK_GRID`` x
    2^max_depth strata a side). Subdividing the polygon first, as
    ``subdivision`` does for a fixed face, would need its vertices per
    point; the lamp's polygon is small, so the occluders that defeat the
    paper's configurations there (slats, a lattice, foliage) cover it with
    many edges at once and its children would fail too: the cluttered
    case, which ``subdivision`` also samples at once."""
    n = len(points)
    u = unshadowed_soft(points, normals, light)
    un = u.value
    counts = {"bounds_lit": 0, "hard": 0, "inside": int(np.count_nonzero(u.inside))}
    tests = np.zeros(n, np.int64)
    codes = np.zeros(n, np.uint8)
    sun = isinstance(light, SunLight)
    spot = light.spot if isinstance(light, SphereLight) else None
    if u.scale is None:  # one test per point, towards the centre or along the sun direction
        lit = np.flatnonzero(u.active)
        target = points[lit] + u.far[lit, None] * u.s[lit] if sun else np.broadcast_to(light.center, (lit.size, 3))
        vis = np.zeros(n, bool)
        vis[lit] = ~visibility.occluded(points[lit], target)
        tests[lit] = 1
        counts["hard"] = int(lit.size)
        codes[lit] = np.where(vis[lit], 0, FULLY_OCCLUDED).astype(np.uint8)
        return SoftShading(un, un * vis[:, None], tests, codes, counts)

    sh = np.where(u.inside[:, None], un, 0.0)
    idx = np.flatnonzero(u.active)
    if not idx.size:
        return SoftShading(un, sh, tests, codes, counts)
    k = polygon_sides(settings.epsilon)
    polys = _polygons(light, points, u, idx, k)
    # Occluder bounds: a point whose frustum towards its polygon meets no
    # occluder triangle (the exact test) is fully lit with no ray.
    run = np.ones(idx.size, bool)
    if occluder_bounds is not None:
        run = occluder_bounds.frustum_maybe(points[idx], polys)
        counts["bounds_lit"] = int(np.count_nonzero(~run))
    sh[idx[~run]] = un[idx[~run]]
    ri = np.flatnonzero(run)
    if not ri.size:
        return SoftShading(un, sh, tests, codes, counts)
    sel = idx[ri]
    polys = polys[ri]
    pr, nr = points[sel], normals[sel]
    pos = np.full(n, -1, np.int64)
    pos[sel] = np.arange(sel.size)
    pp = prev[sel]
    sub_prev = np.where(pp >= 0, pos[np.maximum(pp, 0)], -1)
    plight = _PointPolygons(polys, (np.arange(k),))
    layout = light_layout(plight)
    ld = light_domains(plight, layout, visibility, pr, np.ones((sel.size, 1), bool), query[sel], sub_prev,
                       settings, use_minimum_finding=minimum_finding)
    dom = ld.domains
    f_vis = np.zeros(sel.size)
    np.add.at(f_vis, ld.pair_point, dom.form_factor(pr[ld.pair_point], nr[ld.pair_point]))
    f_poly = form_factor(pr, nr, polys, np.full(sel.size, k))
    # The visible fraction of the k-gon applied to the cone's exact value.
    frac = np.clip(f_vis / np.where(f_poly > 0, f_poly, 1.0), 0.0, 1.0)
    if spot is not None:
        # Section 4's cubature path: the attenuation's mean over the visible
        # domain, relative to its mean over the same whole k-gon.
        att_vis = _spot_mean(light, pr, nr, visible_domain_pieces(dom, ld.pair_point))
        # The whole k-gon in the same triangles, so an unblocked point gets exactly 1.
        pp_all = ld.pair_point
        att_all = _spot_mean(light, pr, nr, [(pp_all, dom.triangles, np.full(pp_all.size, 3), np.ones(pp_all.size))])
        frac = frac * np.where(att_all > 0, att_vis / np.where(att_all > 0, att_all, 1.0), 0.0)
    tests[sel] = ld.tests
    counts["fallback"] = 0
    if settings.max_depth > 0:
        failed, v_tests = _out_of_class(ld, pr, nr, f_poly, visibility, query[sel], sub_prev, settings.seed,
                                        occluder_bounds)
        tests[sel] += v_tests
        fi = np.flatnonzero(failed)
        if fi.size:
            grid = subdivision.FALLBACK_GRID * 2 ** settings.max_depth
            ratio, f_tests = _cone_fallback(light, points, normals, u, sel[fi], visibility, query[sel[fi]],
                                            settings.seed, grid)
            frac[fi] = ratio
            tests[sel[fi]] += f_tests
            counts["fallback"] = int(fi.size)
    sh[sel] = np.clip(un[sel] * frac[:, None], 0.0, un[sel])
    table = np.zeros((sel.size, max(layout.n_triangle_slots, 1)), np.uint8)
    table[ld.pair_point, ld.pair_slot] = dom.config
    codes[sel] = dominant_config(table)
    if counts["fallback"]:
        codes[sel[fi]] |= np.uint8(FALLBACK)
    base = dom.config & CONFIG_MASK
    counts.update({c.name: int(np.count_nonzero(base == c.value)) for c in Config})
    counts["MF"] = int(np.count_nonzero(dom.config & MF_USED))
    counts["occluded"] = int(np.count_nonzero(dom.config & FULLY_OCCLUDED))
    return SoftShading(un, sh, tests, codes, counts, ld)
