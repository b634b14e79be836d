"""Blender point, spot and sun lamps as the core's soft lights (``core/soft_lights``).

Units follow Cycles (``scene/light.cpp``, ``kernel/light/{point,spot,distant}.h``),
checked against Cycles bakes in tests/test_cycles_lamp_units.py. With P =
colour x power x 2^exposure (W):

- POINT / SPOT: a sphere of radius ``shadow_soft_size`` (with "Soft
  Falloff", Blender's default, the disk of that radius facing the shading
  point). "Normalize" on (the default): radiance P / (pi x 4 pi r^2), so the
  core's intensity = radiance x r^2 = P / (4 pi^2) for every radius,
  radius 0 included (Cycles then takes the sphere area as 4). "Normalize"
  off: radiance P / pi (r > 0), intensity P / pi^2 at radius 0.
- SPOT adds the cone: ``spot_size`` (full angle), ``spot_blend``, about
  the lamp's local -Z.
- SUN: strength S in W/m^2 is the irradiance at normal incidence with
  "Normalize" on (radiance S / (pi sin^2(angle / 2))); off, the radiance is S
  (irradiance pi S sin^2(angle / 2), or S at angle 0).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.soft_lights import SphereLight, SpotCone, SunLight
from . import blender_compat

LAMP_TYPES = ("POINT", "SPOT", "SUN")


def scene_bounds(points) -> tuple:
    """(lo, hi) of finite points (M, 3), padded, for the sun's far end."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if not len(p):
        return (np.full(3, -1.0), np.full(3, 1.0))
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = 1e-3 * max(float(np.linalg.norm(hi - lo)), 1e-3)
    return (lo - pad, hi + pad)


def light_kind(light, emission_baked: bool = False) -> str:
    """How the core treats ``light``, for the stats: e.g. "spot, soft falloff,
    radius 0.15 m", "sun, 4 deg", "polygon, cubature (varying emission)";
    ``emission_baked``: its emission is a picture Cycles baked of a node
    graph Penumbra cannot read (``emission_bake``)."""
    if isinstance(light, SunLight):
        return f"sun, {math.degrees(light.angle):g} deg" + (" (hard)" if light.angle == 0 else "")
    if isinstance(light, SphereLight):
        kind = "spot" if light.spot is not None else "point"
        if light.radius == 0:
            return f"{kind}, hard"
        return f"{kind}, {'soft falloff' if light.soft_falloff else 'sphere'}, radius {light.radius:g} m"
    base = f"polygon, {len(light.faces)} face{'s' if len(light.faces) != 1 else ''}"
    if emission_baked:
        return base + ", cubature (emission baked by Cycles)"
    return base + (", cubature (varying emission)" if light.textured else ", Lambert (uniform emission)")


def lamp_light(obj, mat, name, bounds, warnings):
    """The core light of a POINT, SPOT or SUN lamp ``obj`` with world matrix
    ``mat`` (4, 4), or None (reported in ``warnings``) when it emits nothing.
    ``bounds``: ``scene_bounds`` of every occluder and receiver (suns only).
    Raises ValueError with the lamp's name for a non-finite transform."""
    lamp = obj.data
    if not np.all(np.isfinite(mat)):
        raise ValueError(f"light {name!r}: its transform has NaN or infinite values")
    colour = blender_compat.light_colour(lamp)
    power = colour * float(lamp.energy) * blender_compat.light_power_scale(lamp)
    if not np.all(np.isfinite(power)):
        raise ValueError(f"light {name!r}: its power or colour is not finite")
    if not np.any(power > 0.0):
        warnings.append(f"light {name!r}: zero emission (power or colour is 0); skipped")
        return None
    axis = -mat[:3, 2]
    if not np.linalg.norm(axis) > 0.0:
        raise ValueError(f"light {name!r}: its transform has zero scale (no direction)")
    axis = axis / np.linalg.norm(axis)
    normalize = blender_compat.light_normalized(lamp)
    if lamp.type == "SUN":
        angle = float(lamp.angle)
        if normalize or angle == 0.0:
            irradiance = power
        else:
            irradiance = power * math.pi * math.sin(0.5 * angle) ** 2
        if axis[2] > 0.0:
            warnings.append(f"light {name!r}: the sun is below the horizon (it shines upwards); "
                            f"it lights only surfaces facing down")
        return SunLight(name, axis, angle, irradiance, bounds)
    r = float(lamp.shadow_soft_size)
    if normalize:
        intensity = power / (4.0 * math.pi ** 2)
    else:
        intensity = power / math.pi * (r * r if r > 0.0 else 1.0 / math.pi)
    spot = None
    if lamp.type == "SPOT":
        scale = np.linalg.norm(mat[:3, :3], axis=0)
        if np.ptp(scale) > 1e-6 * scale.max():
            warnings.append(f"light {name!r}: non-uniform scale (Cycles stretches the cone); the cone is taken round")
        spot = SpotCone(axis, float(lamp.spot_size), float(lamp.spot_blend))
    soft = bool(getattr(lamp, "use_soft_falloff", True))
    return SphereLight(name, mat[:3, 3].copy(), r, intensity, soft_falloff=soft, spot=spot, axis=axis)
