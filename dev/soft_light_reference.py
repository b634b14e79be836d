"""Reference light of point, spot and sun lamps by dense quadrature over their cone of directions.

Independent of the per-point polygons of ``core/soft_lights``: each lamp is
what Cycles samples, a cone of directions from the shading point (a sphere,
a disk facing the point, or the sun's disk), integrated on a midpoint grid
in (1 - cos phi, azimuth) (uniform in solid angle) with the visibility of
every direction's segment to the lamp's true surface:

    value = scale / pi * sum_j  cos+(theta_j) V_j att_j  dOmega_j

(scale = radiance of the emitter, att = the spot's attenuation on the
direction from the light sample to the point).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.soft_lights import SphereLight, SunLight, _far, _geometry


def cone_reference(points, normals, light, visibility, rings: int = 48, sectors: int = 96):
    """(unshadowed (N, 3), shadowed (N, 3)) of ``light`` at the points by the
    midpoint rule with rings x sectors directions per point."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    normals = normals / np.linalg.norm(normals, axis=1)[:, None]
    n = len(points)
    s, sin_half, d, scale = _geometry(points, normals, light)
    if scale is None:
        raise ValueError("cone_reference is for lamps with a radius or angle (a hard light needs no quadrature)")
    cos_b = np.sqrt(1.0 - sin_half ** 2)
    un = np.zeros(n)
    sh = np.zeros(n)
    helper = np.where(np.abs(s[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(helper, s)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(s, e1)
    far = _far(points, light) if isinstance(light, SunLight) else None
    d_omega = 2.0 * math.pi * (1.0 - cos_b) / (rings * sectors)
    for i in range(rings):
        c = 1.0 - (i + 0.5) / rings * (1.0 - cos_b)  # cos phi, uniform in solid angle
        sp = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        for j in range(sectors):
            a = 2.0 * math.pi * (j + 0.5) / sectors
            w = (c[:, None] * s + (sp * math.cos(a))[:, None] * e1 + (sp * math.sin(a))[:, None] * e2)
            if isinstance(light, SunLight):
                t = far / c
            elif light.soft_falloff:
                t = d / c  # the plane through the centre facing the point
            else:
                t = d * c - np.sqrt(np.maximum(light.radius ** 2 - (d * sp) ** 2, 0.0))
            x = points + t[:, None] * w
            cos_r = np.maximum(np.einsum("ij,ij->i", w, normals), 0.0)
            att = np.ones(n)
            if isinstance(light, SphereLight) and light.spot is not None:
                att = light.spot.attenuation(-w)
            f = cos_r * att * d_omega
            un += f
            live = np.flatnonzero(f > 0)
            if live.size:
                sh[live] += f[live] * ~visibility.occluded(points[live], x[live])
    return scale[None, :] * un[:, None] / math.pi, scale[None, :] * sh[:, None] / math.pi
